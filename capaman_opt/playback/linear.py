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
    minv = np.linalg.inv(m0)
    ac = np.block([[np.zeros((3, 3)), np.eye(3)], [-minv @ k0, -minv @ c0]])
    bc = np.vstack([np.zeros((3, 3)), minv])
    big = expm(np.block([[ac, bc], [np.zeros((3, 9))]]) * period)
    ad, bd = big[:6, :6], big[:6, 6:]
    eye = np.eye(15)
    sel = {name: eye[3 * i : 3 * i + 3] for i, name in enumerate(("d", "v", "I", "ep", "up"))}
    e = -sel["d"]
    i_next = sel["I"] + period * e
    u = np.diag(gains.kp) @ e + np.diag(gains.ki) @ i_next + np.diag(gains.kd) @ (e - sel["ep"]) / period
    u_app = sel["up"] if delay else u
    a = np.vstack([ad @ np.vstack([sel["d"], sel["v"]]) + bd @ u_app, i_next, e, u])
    rho = float(np.max(np.abs(np.linalg.eigvals(a))))
    return LinearLoop(a, rho, m0, k0, c0)
