"""The drives' loop linearised at a pose: is it stable at this servo period?

About a static pose alpha_0 the plant is M0 d'' + C0 d' + K0 d = du (d the angle deviation),
with M0 = M(alpha_0) (+ reflected rotor inertia), K0 = dh/dalpha (gravity's stiffness,
negative: the open-loop instability of MODEL.md section 10) and C0 = dh/dalpha_dot plus
the friction's slope c_v + c_c / omega_eps. Held over each servo period (exact
zero-order-hold discretisation) and closed by the discrete PID of MODEL.md section 11
(with its optional one-period delay; quantisation and saturation left out), it is a
linear map of the loop state (d, d', I, e_prev, u_prev); its spectral radius below 1 means
the loop is stable near alpha_0.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.linalg import expm

from capaman_opt.caching import PerModel
from capaman_opt.model.forward import ForwardDynamics
from capaman_opt.playback.drives import Gains


@dataclass(frozen=True)
class LinearLoop:
    """The linearised closed loop at one pose.

    Attributes
    ----------
    A : (15, 15) one-period map of (d, d', I, e_prev, u_prev).
    spectral_radius : largest |eigenvalue| of A (< 1: stable).
    M0, K0, C0 : (3, 3) mass, stiffness and damping matrices of the plant at the pose (SI).
    """

    A: np.ndarray
    spectral_radius: float
    M0: np.ndarray
    K0: np.ndarray
    C0: np.ndarray


_JAC = PerModel(1)  # one Function of the bias Jacobians per plant


def _bias_jacobians(fd: ForwardDynamics) -> ca.Function:
    a, ad = ca.SX.sym("alpha", 3), ca.SX.sym("alpha_dot", 3)
    h = fd.bias(a, ad)
    return ca.Function("bias_jacobians", [a, ad], [ca.jacobian(h, a), ca.jacobian(h, ad)],
                       ["alpha", "alpha_dot"], ["K", "C"])  # fmt: skip


def plant_matrices(fd: ForwardDynamics, alpha0: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(M0, K0, C0) of the plant at rest at ``alpha0`` (rad), from its own CasADi graph (no friction)."""
    jac = _JAC.get(fd, "bias_jacobians", lambda: _bias_jacobians(fd))
    k0, c0 = (np.array(m) for m in jac(alpha0, np.zeros(3)))
    return np.array(fd.mass(alpha0)), k0, c0


def closed_loop(
    fd: ForwardDynamics,
    alpha0: np.ndarray,
    gains: Gains,
    period: float,
    delay: bool = False,
    damping: np.ndarray | None = None,
) -> LinearLoop:
    """The linearised discrete closed loop at ``alpha0``.

    Parameters
    ----------
    fd : the plant's forward dynamics.
    alpha0 : (3,) pose (rad).
    gains : PID gains.
    period : servo period T_s (s).
    delay : one-period delay of the applied command.
    damping : (3,) extra diagonal damping (N m s/rad), e.g. the friction slope c_v + c_c / omega_eps.
    """
    m0, k0, c0 = plant_matrices(fd, np.asarray(alpha0, float))
    if damping is not None:
        c0 = c0 + np.diag(damping)
    a, _ = loop_matrices(m0, k0, c0, gains, period, delay)
    rho = float(np.max(np.abs(np.linalg.eigvals(a))))
    return LinearLoop(a, rho, m0, k0, c0)


def loop_matrices(
    m0: np.ndarray, k0: np.ndarray, c0: np.ndarray, gains: Gains, period: float, delay: bool
) -> tuple[np.ndarray, np.ndarray]:
    """The one-period map of the linear loop with its inputs: x_{j+1} = A x_j + B w_j.

    x = (d, d', I, e_prev, u_prev) (15,), w_j = (r_j, u_ff,j) (6,): the reference deviation and a
    torque added to the PID's output at tick j (the feed-forward; saturation left out).

    Returns
    -------
    (A (15, 15), B (15, 6)).
    """
    minv = np.linalg.inv(m0)
    ac = np.block([[np.zeros((3, 3)), np.eye(3)], [-minv @ k0, -minv @ c0]])
    bc = np.vstack([np.zeros((3, 3)), minv])
    big = expm(np.block([[ac, bc], [np.zeros((3, 9))]]) * period)
    ad, bd = big[:6, :6], big[:6, 6:]
    eye = np.eye(21)  # columns: the state (15), then the inputs r, u_ff
    sel = {name: eye[3 * i : 3 * i + 3] for i, name in enumerate(("d", "v", "I", "ep", "up", "r", "ff"))}
    e = sel["r"] - sel["d"]
    i_next = sel["I"] + period * e
    u = sel["ff"] + np.diag(gains.kp) @ e + np.diag(gains.ki) @ i_next + np.diag(gains.kd) @ (e - sel["ep"]) / period
    u_app = sel["up"] if delay else u
    m = np.vstack([ad @ np.vstack([sel["d"], sel["v"]]) + bd @ u_app, i_next, e, u])
    return m[:, :15], m[:, 15:]


def reference_response(
    fd: ForwardDynamics,
    alpha0: np.ndarray,
    gains: Gains,
    period: float,
    freqs_hz: np.ndarray,
    ff_matrices: tuple[np.ndarray, np.ndarray, np.ndarray] | None,
    delay: bool = False,
    damping: np.ndarray | None = None,
    derivatives: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Frequency response of the linearised loop from the reference angles to the played angles at the ticks.

    A reference deviation r (rad) at frequency f moves the drives' feed-forward too (the table's
    torque is the model's inverse dynamics of its angles): u_ff = (K_n + D1 C_n + D2 M_n) r,
    with ``ff_matrices`` = (M_n, K_n, C_n) of the model that computed the table (None: no
    feed-forward) and D1, D2 what the table's interpolation makes of the first and second
    derivative at the ticks (``derivatives``; default the exact i w and -w^2). The played angle
    at tick j is the state at t_j.

    Parameters
    ----------
    fd : the plant's forward dynamics.
    alpha0 : (3,) pose (rad) linearised at.
    gains, period, delay : the drives.
    freqs_hz : (F,) frequencies (Hz), below the ticks' Nyquist frequency.
    ff_matrices : (M_n, K_n, C_n) of the feed-forward's model, or None.
    damping : (3,) extra diagonal damping of the plant (the friction's slope).

    Returns
    -------
    (F, 3, 3) complex: played angle over reference angle.
    """
    m0, k0, c0 = plant_matrices(fd, np.asarray(alpha0, float))
    if damping is not None:
        c0 = c0 + np.diag(damping)
    a, b = loop_matrices(m0, k0, c0, gains, period, delay)
    w = 2.0 * np.pi * np.asarray(freqs_hz, float)
    z = np.exp(1j * w * period)
    # X = (z I - A)^-1 B W, played angle d = X[:3]
    x = np.linalg.solve(z[:, None, None] * np.eye(15)[None] - a[None], np.broadcast_to(b, (w.size, 15, 6)))
    g_r, g_ff = x[:, :3, :3], x[:, :3, 3:]
    if ff_matrices is None:
        return g_r
    mn, kn, cn = ff_matrices
    d1, d2 = derivatives if derivatives is not None else (1j * w, -(w**2))
    ff = kn[None] + d1[:, None, None] * cn[None] + d2[:, None, None] * mn[None]
    return g_r + g_ff @ ff


def spline_derivatives(freqs_hz: np.ndarray, period: float) -> tuple[np.ndarray, np.ndarray]:
    """(D1, D2): the first and second derivative at the knots of the C2 cubic spline through samples of
    e^(i w t) every ``period`` s, over the sample (interior knots, from the spline's tridiagonal systems:
    s_(j-1) + 4 s_j + s_(j+1) = 3 (y_(j+1) - y_(j-1)) / T, M_(j-1) + 4 M_j + M_(j+1) = 6 (y_(j+1) - 2 y_j +
    y_(j-1)) / T^2). Near the Nyquist frequency they differ from i w and -w^2 by tens of per cent."""
    th = 2.0 * np.pi * np.asarray(freqs_hz, float) * period
    den = 4.0 + 2.0 * np.cos(th)
    return 6j * np.sin(th) / (den * period), -6.0 * (2.0 - 2.0 * np.cos(th)) / (den * period**2)
