"""Geometric paths alpha(sigma) in crank space, sigma in [0, 1], for retiming.

``LinearPath`` (straight segments, each run through by the smoothstep 3 u^2 - 2 u^3 in
sigma, so alpha' = 0 at the waypoints and the paper's cubic law is sigma linear in t),
``SplinePath`` (C2, clamped), ``MotionPath`` (the geometry of any ``Motion``, sigma = its
time / its duration).
"""

from __future__ import annotations

import numpy as np

from capaman_opt.errors import InputError
from capaman_opt.motion import Motion, Trajectory


class CrankPath:
    """A geometric path alpha(sigma) in crank space, sigma in [0, 1].

    Attributes
    ----------
    kind : "linear", "spline" or "motion".
    waypoints : (K, 3) crank angles the path passes through (rad).
    waypoint_sigma : (K,) their path parameters.
    stops : sorted sigma values where the cranks are at rest: the ends, and the interior
        waypoints of a linear path. The grid makes b = 0 there where alpha' != 0, or for
        the zero-end-acceleration ramps (``make_grid``).
    breaks : sorted sigma values where a path derivative may jump (grid nodes).
    """

    kind = ""
    table = "path"  # the problem-file table the geometry comes from
    note = ""  # how to read sigma on this path (for the phase-plane figure)

    def __init__(self, waypoints: np.ndarray, waypoint_sigma: np.ndarray, stops: np.ndarray, breaks: np.ndarray):
        self.waypoints = waypoints
        self.waypoint_sigma = waypoint_sigma
        self.stops = np.asarray(stops, float)
        self.breaks = np.union1d(np.asarray(breaks, float), self.stops)

    def derivs(self, sigma: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """alpha and its first three derivatives in sigma at (n,) sigma: four (n, 3) arrays (rad)."""
        raise NotImplementedError

    def side_derivs(self, sigma: np.ndarray, side: np.ndarray) -> tuple[np.ndarray, ...]:
        """``derivs`` with one-sided limits at breakpoints: side -1 (from the left), +1 (right)."""
        eps = 1e-12
        s = np.clip(np.asarray(sigma, float) + eps * np.asarray(side, float), 0.0, 1.0)
        return self.derivs(s)

    def where(self, sigma: float) -> str:
        """Words for a place on the path: 'at waypoint 3', 'between waypoints 1 and 2'."""
        ws = self.waypoint_sigma
        j = int(np.argmin(np.abs(ws - sigma)))
        if abs(ws[j] - sigma) < 1e-6:
            return f"at waypoint {j + 1}"
        k = int(np.clip(np.searchsorted(ws, sigma) - 1, 0, len(ws) - 2))
        return f"between waypoints {k + 1} and {k + 2} (sigma = {sigma:.3g})"

    def trajectory(
        self,
        t: np.ndarray,
        sigma: np.ndarray,
        sd: np.ndarray,
        sdd: np.ndarray,
        s3: np.ndarray,
        side: np.ndarray | None = None,
    ) -> Trajectory:
        """The crank motion of a timing: alpha(sigma(t)) and its first three time derivatives.

        Parameters
        ----------
        t, sigma, sd, sdd, s3 : (n,) times (s), sigma and its time derivatives sigma_dot (1/s),
            sigma_ddot (1/s^2), sigma_dddot (1/s^3).
        side : (n,) optional -1/+1 side at breakpoints.
        """
        al, d1, d2, d3 = self.derivs(sigma) if side is None else self.side_derivs(sigma, side)
        return Trajectory(
            t=np.asarray(t, float),
            alpha=al,
            alpha_dot=d1 * sd[:, None],
            alpha_ddot=d1 * sdd[:, None] + d2 * (sd**2)[:, None],
            alpha_dddot=d1 * s3[:, None] + 3 * d2 * (sd * sdd)[:, None] + d3 * (sd**3)[:, None],
        )


def _waypoints(waypoints: np.ndarray, where: str) -> tuple[np.ndarray, np.ndarray]:
    """Checked (K, 3) waypoints (rad) and their chord-length path parameters (K,)."""
    table = where.strip("[]")
    w = np.asarray(waypoints, float)
    if w.ndim != 2 or w.shape[1] != 3 or w.shape[0] < 2:
        raise InputError(
            f"expected at least two [a1, a2, a3], got shape {list(w.shape)}", table=table, key="waypoints_deg"
        )
    seg = np.linalg.norm(np.diff(w, axis=0), axis=1)
    if np.any(seg <= 1e-9):
        j = int(np.flatnonzero(seg <= 1e-9)[0])
        raise InputError(f"waypoints {j + 1} and {j + 2} are equal; a path must move", table=table, key="waypoints_deg")
    s = np.concatenate([[0.0], np.cumsum(seg)])
    return w, s / s[-1]


class LinearPath(CrankPath):
    """Straight segments between waypoints; the cranks stop at each waypoint.

    Segment j spans sigma_j..sigma_j+1 (chord-length fractions) and is run through by the
    smoothstep u -> 3 u^2 - 2 u^3 of u = (sigma - sigma_j) / (sigma_j+1 - sigma_j): the
    geometry is the straight segment, and alpha' = 0 at the waypoints, so b need not vanish
    there (the cranks are at rest whatever b is) and the grid resolves the slow motion near
    the stops. The paper's cubic timing is then sigma linear in time on each segment.

    Parameters
    ----------
    waypoints : (K, 3) crank angles (rad).
    where : the problem-file table named in errors ("[path]" or "[motion]").
    """

    kind = "linear"
    note = "sigma: smoothstep along each segment (cranks at rest at waypoints for any b; paper's timing: b constant)"

    def __init__(self, waypoints: np.ndarray, where: str = "[path]") -> None:
        w, s = _waypoints(waypoints, where)
        super().__init__(w, s, s, s)

    def derivs(self, sigma: np.ndarray) -> tuple[np.ndarray, ...]:
        sigma = np.asarray(sigma, float)
        s, w = self.waypoint_sigma, self.waypoints
        j = np.clip(np.searchsorted(s, sigma, side="right") - 1, 0, len(s) - 2)
        L = (s[j + 1] - s[j])[:, None]
        u = np.clip((sigma[:, None] - s[j][:, None]) / L, 0.0, 1.0)
        dw = w[j + 1] - w[j]
        return (
            w[j] + dw * (3 * u**2 - 2 * u**3),
            dw * (6 * u - 6 * u**2) / L,
            dw * (6 - 12 * u) / L**2,
            dw * (-12.0) / L**3 + 0 * u,
        )


def clamped_spline(s: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Coefficients (K-1, 4, m) of the C2 cubic spline through (s_j, w_j) with zero end slopes:
    on [s_j, s_j+1], w(x) = sum_k c[j, k] (x - s_j)^k (the interpolant of SciPy's
    ``CubicSpline(bc_type="clamped")``, without importing SciPy)."""
    h = np.diff(s)
    delta = np.diff(w, axis=0) / h[:, None]
    k = len(s)
    A, rhs = np.zeros((k, k)), np.zeros_like(w)
    A[0, 0] = A[-1, -1] = 1.0  # clamped: slope 0 at both ends
    for j in range(1, k - 1):  # continuity of the second derivative at interior knots
        A[j, j - 1 : j + 2] = h[j], 2 * (h[j - 1] + h[j]), h[j - 1]
        rhs[j] = 3 * (h[j] * delta[j - 1] + h[j - 1] * delta[j])
    m = np.linalg.solve(A, rhs)
    hh = h[:, None]
    c2 = (3 * delta - 2 * m[:-1] - m[1:]) / hh
    c3 = (m[:-1] + m[1:] - 2 * delta) / hh**2
    return np.stack([w[:-1], m[:-1], c2, c3], axis=1)


class SplinePath(CrankPath):
    """A C2 cubic spline through the waypoints (chord-length sigma), clamped (zero slope) at the ends."""

    kind = "spline"
    note = "sigma: chord length along the spline (clamped: cranks at rest at the ends for any b)"

    def __init__(self, waypoints: np.ndarray, where: str = "[path]") -> None:
        w, s = _waypoints(waypoints, where)
        self.coef = clamped_spline(s, w)
        super().__init__(w, s, [0.0, 1.0], s)

    def derivs(self, sigma: np.ndarray) -> tuple[np.ndarray, ...]:
        x = np.clip(np.asarray(sigma, float), 0.0, 1.0)
        s = self.waypoint_sigma
        j = np.clip(np.searchsorted(s, x, side="right") - 1, 0, len(s) - 2)
        t = (x - s[j])[:, None]
        c0, c1, c2, c3 = (self.coef[j, k] for k in range(4))
        return (
            c0 + t * (c1 + t * (c2 + t * c3)),
            c1 + t * (2 * c2 + t * 3 * c3),
            2 * c2 + 6 * c3 * t,
            6 * c3 + 0 * t,
        )


class MotionPath(CrankPath):
    """The geometry of a motion: alpha(sigma) = motion(t0 + sigma T0), T0 its duration.

    A motion through waypoints (a law with ``waypoints`` and ``times``, e.g. ``Cubic``)
    keeps them as the path's waypoints and breakpoints.
    """

    kind = "motion"
    table = "motion"
    note = "sigma = time of the given motion / its duration (that motion: b constant)"

    def __init__(self, motion: Motion) -> None:
        self.motion = motion
        self.T0 = float(motion.duration)
        self.t0 = float(motion.t_start)  # a motion is defined on [t_start, t_start + duration]
        times, w = getattr(motion, "times", None), getattr(motion, "waypoints", None)
        if times is not None and w is not None:
            ws = (np.asarray(times, float) - self.t0) / self.T0
        else:
            ws = np.array([0.0, 1.0])
            w = motion.sample(np.array([self.t0, self.t0 + self.T0])).alpha
        super().__init__(w, ws, [0.0, 1.0], ws)

    def derivs(self, sigma: np.ndarray) -> tuple[np.ndarray, ...]:
        x = np.clip(np.asarray(sigma, float), 0.0, 1.0)
        tr = self.motion.sample(self.t0 + x * self.T0)
        if tr.alpha_dddot is None:
            raise InputError("the motion gives no third derivative (alpha_dddot): it cannot be retimed")
        T = self.T0
        return tr.alpha, tr.alpha_dot * T, tr.alpha_ddot * T**2, tr.alpha_dddot * T**3
