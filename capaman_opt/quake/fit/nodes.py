"""The fit's motion: an exact triple integrator (constant crank jerk per interval) on a uniform node grid.

``NodeMotion`` is a ``motion.Motion``: ``sample(t)`` gives the piecewise cubic and its
third derivative (the interval's jerk) exactly.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from capaman_opt.motion import Trajectory


def phi_gamma(tau: Any) -> tuple[Any, Any]:
    """Transition of x = (alpha, alpha_dot, alpha_ddot) (9,) over tau under constant jerk u (3,).

    Works for floats (numpy) and CasADi symbols. x(t + tau) = Phi x(t) + Gam u.
    """
    if isinstance(tau, (ca.SX, ca.MX)):
        eye, zero = ca.DM.eye(3), ca.DM.zeros(3, 3)
        phi = ca.vertcat(
            ca.horzcat(eye, tau * eye, tau**2 / 2 * eye),
            ca.horzcat(zero, eye, tau * eye),
            ca.horzcat(zero, zero, eye),
        )
        gam = ca.vertcat(tau**3 / 6 * eye, tau**2 / 2 * eye, tau * eye)
        return phi, gam
    eye, zero = np.eye(3), np.zeros((3, 3))
    phi = np.block([[eye, tau * eye, tau**2 / 2 * eye], [zero, eye, tau * eye], [zero, zero, eye]])
    gam = np.vstack([tau**3 / 6 * eye, tau**2 / 2 * eye, tau * eye])
    return phi, gam



@dataclass(frozen=True)
class NodeMotion:
    """Piecewise-cubic crank motion from node states and a constant jerk per interval (a ``Motion``).

    Attributes
    ----------
    t : (M+1,) node times (s), uniform.
    alpha, alpha_dot, alpha_ddot : (M+1, 3) node states (rad, rad/s, rad/s^2).
    jerk : (M, 3) constant crank jerk on each interval (rad/s^3).
    t_end : last time of the motion (s); the last interval may run past it.
    """

    t: np.ndarray
    alpha: np.ndarray
    alpha_dot: np.ndarray
    alpha_ddot: np.ndarray
    jerk: np.ndarray
    t_end: float

    @classmethod
    def from_nodes(cls, nodes: dict, t_end: float) -> NodeMotion:
        """From a ``FitResult.nodes``-like dict (t, alpha, alpha_dot, alpha_ddot, jerk)."""
        return cls(nodes["t"], nodes["alpha"], nodes["alpha_dot"], nodes["alpha_ddot"], nodes["jerk"], float(t_end))

    @property
    def t_start(self) -> float:
        """First node time (s)."""
        return float(self.t[0])

    @property
    def duration(self) -> float:
        """t_end - t_start (s)."""
        return self.t_end - self.t_start

    def interval(self, t: np.ndarray) -> np.ndarray:
        """Index of the interval each time falls in (clipped to the grid)."""
        h = float(self.t[1] - self.t[0])
        return np.clip(np.floor((t - self.t[0]) / h + 1e-9).astype(int), 0, len(self.t) - 2)

    def jerk_at(self, t: np.ndarray) -> np.ndarray:
        """(N, 3) crank jerk at times t (rad/s^3)."""
        return self.jerk[self.interval(np.asarray(t, float))]

    def sample(self, t: np.ndarray) -> Trajectory:
        """Exact evaluation of the piecewise cubic at times t (s), with its third derivative."""
        t = np.asarray(t, dtype=float)
        i = self.interval(t)
        tau = (t - self.t[i])[:, None]
        a, v, c, j = self.alpha[i], self.alpha_dot[i], self.alpha_ddot[i], self.jerk[i]
        return Trajectory(
            t=t,
            alpha=a + v * tau + c * tau**2 / 2 + j * tau**3 / 6,
            alpha_dot=v + c * tau + j * tau**2 / 2,
            alpha_ddot=c + j * tau,
            alpha_dddot=j.copy(),
        )
