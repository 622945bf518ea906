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


def not_a_knot(t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The derivatives of the cubic spline through (t, y) with not-a-knot ends, as
    ``scipy.interpolate.CubicSpline(t, y, axis=0)`` gives them.

    Here in NumPy because importing ``scipy.interpolate`` took 0.3-0.7 s of every fit whose
    record was processed before (and so had not imported SciPy's signal module): the same
    tridiagonal system for the knots' slopes, solved by elimination.

    Parameters
    ----------
    t : (n,) increasing knots, n >= 4.
    y : (n, m) values.

    Returns
    -------
    (n, m) first and (n, m) second derivatives at the knots; (n - 1, m) the third derivative,
    constant on each interval.
    """
    t = np.asarray(t, float)
    y = np.asarray(y, float).reshape(len(t), -1)
    n = len(t)
    if n < 4:
        raise ValueError(f"not_a_knot needs at least 4 knots, not {n}")
    dx = np.diff(t)[:, None]
    slope = np.diff(y, axis=0) / dx
    # Rows of the slope system: sub[i] s[i-1] + dia[i] s[i] + sup[i] s[i+1] = rhs[i].
    sub, dia, sup = np.zeros((n, 1)), np.zeros((n, 1)), np.zeros((n, 1))
    rhs = np.zeros_like(y)
    sub[1:-1], dia[1:-1], sup[1:-1] = dx[1:], 2.0 * (dx[:-1] + dx[1:]), dx[:-1]
    rhs[1:-1] = 3.0 * (dx[1:] * slope[:-1] + dx[:-1] * slope[1:])
    d0, d1 = t[2] - t[0], t[-1] - t[-3]  # the end rows: third derivative continuous at t[1], t[-2]
    dia[0], sup[0] = dx[1], d0
    rhs[0] = ((dx[0] + 2.0 * d0) * dx[1] * slope[0] + dx[0] ** 2 * slope[1]) / d0
    dia[-1], sub[-1] = dx[-2], d1
    rhs[-1] = (dx[-1] ** 2 * slope[-2] + (2.0 * d1 + dx[-1]) * dx[-2] * slope[-1]) / d1
    # Forward elimination, then back substitution (the Thomas algorithm), on Python floats: a
    # loop over the knots of small-array operations cost 20x more.
    lo, di, up = sub.ravel().tolist(), dia.ravel().tolist(), sup.ravel().tolist()
    cp, den = [up[0] / di[0]], [di[0]]
    for i in range(1, n):
        den.append(di[i] - lo[i] * cp[-1])
        cp.append(up[i] / den[-1])
    s = np.empty_like(y)
    for j in range(y.shape[1]):
        r = rhs[:, j].tolist()
        dp = [r[0] / den[0]]
        for i in range(1, n):
            dp.append((r[i] - lo[i] * dp[-1]) / den[i])
        x = dp[-1]
        out = [x]
        for i in range(n - 2, -1, -1):
            x = dp[i] - cp[i] * x
            out.append(x)
        s[:, j] = out[::-1]
    # Each interval's cubic: c0 (t - t_i)^3 + c1 (t - t_i)^2 + s_i (t - t_i) + y_i.
    tt = (s[:-1] + s[1:] - 2.0 * slope) / dx
    c0, c1 = tt / dx, (slope - s[:-1]) / dx - tt
    second = np.vstack([2.0 * c1, 6.0 * c0[-1:] * dx[-1:] + 2.0 * c1[-1:]])
    return s, second, 6.0 * c0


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
