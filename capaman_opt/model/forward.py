"""Forward dynamics of CaPaMan from the model's own inverse-dynamics Function (MODEL.md section 11).

The paper's inverse dynamics is linear in the crank accelerations, so the model's
torque Function ``tau(alpha, alpha_dot, alpha_ddot)`` gives the forward dynamics
without a second model written by hand:

    M(alpha) = d tau / d alpha_ddot            (the 3x3 mass matrix, by AD)
    h(alpha, alpha_dot) = tau(alpha, alpha_dot, 0)   (gravity, Coriolis, load)
    (M + diag(J_refl)) alpha_ddot = u - h - tau_friction

with ``J_refl = n^2 J_r`` the drive rotors' inertia reflected to the cranks (gear
ratio n, rotor inertia J_r) and the joint friction

    tau_friction = c_v alpha_dot + c_c tanh(alpha_dot / omega_eps)

(viscous c_v in N m s/rad, Coulomb c_c in N m). The tanh regularises the Coulomb
sign so that the right-hand side stays smooth for RK4; ``omega_eps`` (rad/s) is the
speed at which 76 % of the Coulomb torque is reached. Its slope c_c / omega_eps is a
damping that explicit RK4 must resolve: ``stable_substeps`` gives the substep count.

Everything is a CasADi Function built once per (model, reflected inertia) and
cached beside the model (``forward_dynamics(model, ...)``): ``accel`` (one state),
``rk4`` (one step with the torque at the start, middle and end of the step, so
that a smooth torque history is integrated to fourth order) and ``hold`` (one
zero-order-hold interval of k RK4 substeps, the plant's part of a servo period).
The state is x = (alpha, alpha_dot), (6,), SI.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from capaman_opt.caching import LRU, PerModel
from capaman_opt.errors import InputError
from capaman_opt.model.model import Model

# RK4's stability limit on the negative real axis is h |lambda| < 2.785; stay well inside it.
_RK4_SAFE = 1.0


@dataclass(frozen=True)
class OpenLoopResult:
    """A forward integration of a torque history.

    Attributes
    ----------
    t : (N,) times (s).
    alpha, alpha_dot : (N, 3) crank angles (rad) and rates (rad/s) at those times.
    """

    t: np.ndarray
    alpha: np.ndarray
    alpha_dot: np.ndarray


class ForwardDynamics:
    """Forward dynamics Functions of one model plus drive inertia, built once.

    Parameters
    ----------
    model : the model whose ``tau_fun`` defines the mechanism (the *plant*).
    reflected_inertia : (3,) n^2 J_r per crank (kg m^2), added to the diagonal of M.

    Attributes
    ----------
    mass : Function alpha (3) -> M (3x3) including the reflected inertia.
    bias : Function (alpha, alpha_dot) -> h (3).
    accel : Function (alpha, alpha_dot, u, c_v, c_c, omega_eps) -> alpha_ddot (3).
    rk4 : Function (x, u0, um, u1, h, c_v, c_c, omega_eps) -> x after one RK4 step of length h,
        with the torque u0 at the start, um at the middle and u1 at the end.
    """

    def __init__(self, model: Model, reflected_inertia: np.ndarray | None = None) -> None:
        j_refl = np.zeros(3) if reflected_inertia is None else np.asarray(reflected_inertia, float).reshape(3)
        if not np.all(np.isfinite(j_refl)) or np.any(j_refl < 0):
            raise InputError(f"reflected inertia: expected three values >= 0 kg m^2, got {j_refl.tolist()}")
        self.model = model
        self.reflected_inertia = j_refl
        alpha = ca.SX.sym("alpha", 3)
        ad = ca.SX.sym("alpha_dot", 3)
        add = ca.SX.sym("alpha_ddot", 3)
        u = ca.SX.sym("u", 3)
        cv, cc = ca.SX.sym("c_v", 3), ca.SX.sym("c_c", 3)
        eps = ca.SX.sym("omega_eps")
        tau = model.tau_fun(alpha, ad, add)
        # tau is linear in alpha_ddot (MODEL.md section 7): its Jacobian is the exact mass matrix.
        m_mat = ca.jacobian(tau, add) + ca.diag(ca.DM(j_refl))
        h = ca.substitute(tau, add, ca.DM.zeros(3))
        self.mass = ca.Function("mass_matrix", [alpha], [m_mat], ["alpha"], ["M"])
        self.bias = ca.Function("bias", [alpha, ad], [h], ["alpha", "alpha_dot"], ["h"])
        fric = cv * ad + cc * ca.tanh(ad / eps)
        acc = ca.solve(m_mat, u - h - fric)
        fric_names = ["c_v", "c_c", "omega_eps"]
        self.accel = ca.Function(
            "forward_dynamics", [alpha, ad, u, cv, cc, eps], [acc], ["alpha", "alpha_dot", "u", *fric_names],
            ["alpha_ddot"],
        )  # fmt: skip
        x = ca.SX.sym("x", 6)
        u0, um, u1 = ca.SX.sym("u0", 3), ca.SX.sym("um", 3), ca.SX.sym("u1", 3)
        hs = ca.SX.sym("h")
        self.rk4 = ca.Function(
            "rk4", [x, u0, um, u1, hs, cv, cc, eps], [self._rk4(x, u0, um, u1, hs, (cv, cc, eps))],
            ["x", "u0", "um", "u1", "h", *fric_names], ["x_next"],
        )  # fmt: skip
        self._hold = LRU(8)  # by substep count: a few controller periods and frictions a session
        self._open = LRU(8)  # by interval count: every record length is a new one

    def _f(self, x: ca.SX, u: ca.SX, fric: tuple) -> ca.SX:
        return ca.vertcat(x[3:6], self.accel(x[0:3], x[3:6], u, *fric))

    def _rk4(self, x: ca.SX, u0: ca.SX, um: ca.SX, u1: ca.SX, h: ca.SX, fric: tuple) -> ca.SX:
        k1 = self._f(x, u0, fric)
        k2 = self._f(x + h / 2 * k1, um, fric)
        k3 = self._f(x + h / 2 * k2, um, fric)
        k4 = self._f(x + h * k3, u1, fric)
        return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    def hold(self, substeps: int) -> ca.Function:
        """One zero-order-hold interval: (x, u, T, c_v, c_c, omega_eps) -> x(T), by ``substeps`` RK4 steps.

        The substeps are inlined in one SX Function (cached by ``substeps``).
        """
        k = int(substeps)
        if k < 1:
            raise InputError(f"substeps: expected a whole number >= 1, got {substeps}")
        return self._hold.get(k, lambda: self._build_hold(k))

    def _build_hold(self, k: int) -> ca.Function:
        x, u = ca.SX.sym("x", 6), ca.SX.sym("u", 3)
        T = ca.SX.sym("T")
        fric = (ca.SX.sym("c_v", 3), ca.SX.sym("c_c", 3), ca.SX.sym("omega_eps"))
        y = x
        for _ in range(k):
            y = self._rk4(y, u, u, u, T / k, fric)
        return ca.Function(f"hold_{k}", [x, u, T, *fric], [y], ["x", "u", "T", "c_v", "c_c", "omega_eps"], ["x_next"])

    def open_loop(
        self,
        t: np.ndarray,
        tau: np.ndarray,
        tau_mid: np.ndarray,
        x0: np.ndarray,
        friction: tuple[np.ndarray, np.ndarray, float] | None = None,
    ) -> OpenLoopResult:
        """Integrate a torque history open loop, one RK4 step per interval (one CasADi call).

        Parameters
        ----------
        t : (N,) increasing times (s).
        tau : (N, 3) torques at those times (N m).
        tau_mid : (N - 1, 3) torques at the interval midpoints (N m): with them RK4 is
            fourth-order accurate for a smooth torque history.
        x0 : (6,) initial (alpha, alpha_dot) (rad, rad/s).
        friction : optional (c_v (3,), c_c (3,), omega_eps).

        Returns
        -------
        OpenLoopResult on the times t. The mechanism is open-loop unstable (MODEL.md
        section 10): keep the horizon short.
        """
        t = np.asarray(t, float)
        n = t.size
        if n < 2 or np.any(np.diff(t) <= 0):
            raise InputError("open_loop: t must hold at least two increasing times")
        tau = np.asarray(tau, float)
        tau_mid = np.asarray(tau_mid, float)
        if tau.shape != (n, 3) or tau_mid.shape != (n - 1, 3):
            raise InputError(
                f"open_loop: expected tau ({n}, 3) and tau_mid ({n - 1}, 3), got {tau.shape}, {tau_mid.shape}"
            )
        cv, cc, eps = friction if friction is not None else (np.zeros(3), np.zeros(3), 1.0)
        xs = self._open.get(n - 1, lambda: self._build_open(n - 1))(
            np.asarray(x0, float).reshape(6), tau[:-1].T, tau_mid.T, tau[1:].T, np.diff(t)[None, :],
            np.asarray(cv, float), np.asarray(cc, float), float(eps),
        )  # fmt: skip
        xs = np.hstack([np.asarray(x0, float).reshape(6, 1), np.array(xs)]).T
        return OpenLoopResult(t, xs[:, 0:3], xs[:, 3:6])

    def _build_open(self, intervals: int) -> ca.Function:
        x, u0, um, u1, h = (ca.SX.sym(s, d) for s, d in (("x", 6), ("u0", 3), ("um", 3), ("u1", 3), ("h", 1)))
        fr = (ca.SX.sym("c_v", 3), ca.SX.sym("c_c", 3), ca.SX.sym("omega_eps"))
        step = ca.Function("open_step", [x, u0, um, u1, h, *fr], [self._rk4(x, u0, um, u1, h, fr)])
        return step.mapaccum("open_loop", intervals)


_FORWARD = PerModel(8)  # distinct drive inertias kept per model: a session plays a few drives


def forward_dynamics(model: Model, reflected_inertia: np.ndarray | None = None) -> ForwardDynamics:
    """The ForwardDynamics of ``model`` with this reflected inertia, built once and cached beside the model.

    Parameters
    ----------
    model : the plant's model.
    reflected_inertia : (3,) n^2 J_r per crank (kg m^2), default zero.
    """
    key = tuple(float(v) for v in (np.zeros(3) if reflected_inertia is None else np.ravel(reflected_inertia)))
    return _FORWARD.get(model, key, lambda: ForwardDynamics(model, np.array(key)))


def stable_substeps(
    period: float, inertia: np.ndarray, coulomb: np.ndarray, viscous: np.ndarray, omega_eps: float,
    max_step: float = 1e-3,
) -> int:  # fmt: skip
    """RK4 substeps per hold interval: steps no longer than ``max_step`` and stable for the friction slope.

    One RK4 step per millisecond is ample for the mechanism itself: on the paper's table and
    the optimise table, 8 times more substeps move the played angles by at most 3e-9 deg
    (a 16-bit encoder step is 5.5e-3 deg); its fastest open-loop rate is about 14 1/s.
    The regularised friction's slope c_v + c_c / omega_eps over the crank inertia J is
    the fastest decay rate of the plant; RK4 needs h (c_v + c_c / omega_eps) / J below
    its stability bound (2.78), kept here below 1.

    Parameters
    ----------
    period : hold interval (s).
    inertia : (3,) smallest diagonal inertia per crank (kg m^2).
    coulomb, viscous : (3,) friction coefficients (N m, N m s/rad).
    omega_eps : Coulomb regularisation speed (rad/s).
    max_step : longest substep (s).
    """
    rate = float(np.max((np.asarray(viscous, float) + np.asarray(coulomb, float) / omega_eps) / np.asarray(inertia)))
    k = max(1, math.ceil(period / max_step - 1e-9))
    if rate > 0:
        k = max(k, math.ceil(period * rate / _RK4_SAFE - 1e-9))
    return k
