"""Timings: sigma(t) on a path, or the cubic law per crank. Each is a ``motion.Motion``.

- ``GridSchedule``: the solved path grid, exact on every interval (constant a: sigma
  quadratic in t; linear a: inverted Gauss rule; sigma ~ t^3 ramps next to stops);
- ``BlendSchedule``: sigma from stop to stop by 3 s^2 - 2 s^3 (the paper's law in sigma);
- ``LinearSchedule``: sigma linear in t between knots (the paper's cubic law on a
  ``LinearPath``, or a motion stretched);
- ``PerCrankSchedule``: the cubic law with each crank's own segment times.

Every ``sample(t)`` fills the third derivative ``alpha_dddot``. ``make_grid`` lays the
path grid out (nodes, interval types, stops).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from capaman_opt.errors import InputError
from capaman_opt.motion import Trajectory
from capaman_opt.timing.paths import CrankPath

# Interval types of the path transcription: constant a (b linear), linear a (b quadratic),
# and the sigma ~ t^3 ramps out of and into a stop.
CONST, LINEAR, RAMP_OUT, RAMP_IN = range(4)
NQ_TIME = 6  # Gauss points for the time integral on a LINEAR interval


@lru_cache(maxsize=8)
def _legendre(n: int) -> tuple[np.ndarray, np.ndarray]:
    return np.polynomial.legendre.leggauss(n)


def gauss01(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre points and weights of order n on [0, 1]."""
    x, w = _legendre(n)
    return (x + 1) / 2, w / 2


@dataclass(frozen=True)
class Grid:
    """The path grid: nodes, interval lengths and interval types.

    Attributes
    ----------
    sigma : (N+1,) nodes (every stop and breakpoint is one).
    h : (N,) interval lengths.
    types : (N,) CONST, LINEAR, RAMP_OUT or RAMP_IN.
    stop : (N+1,) True where b = 0.
    jump : (N+1,) True where a or a path derivative may jump (stops and breakpoints).
    """

    sigma: np.ndarray
    h: np.ndarray
    types: np.ndarray
    stop: np.ndarray
    jump: np.ndarray

    @property
    def n(self) -> int:
        """Number of intervals."""
        return len(self.h)

    def key(self) -> tuple:
        """The grid's structure (what an NLP built on it depends on)."""
        return tuple(self.types.tolist()), tuple(self.stop.tolist()), tuple(self.jump.tolist())


def _piece_nodes(breaks: np.ndarray, n: int) -> np.ndarray:
    """n intervals over the pieces between breakpoints, >= 4 per piece, in proportion to their lengths."""
    lengths = np.diff(breaks)
    pieces = len(lengths)
    if n < 4 * pieces:
        raise InputError(
            f"{n} is too small: the path has {pieces} pieces, give >= {4 * pieces}", table="timing", key="grid_points"
        )
    counts = np.maximum(4, np.floor(lengths * n).astype(int))
    while counts.sum() > n:  # take back from the largest pieces
        counts[np.argmax(counts)] -= 1
    while counts.sum() < n:  # give to the piece with the longest intervals
        counts[np.argmax(lengths / counts)] += 1
    nodes = [breaks[0]]
    for j in range(pieces):
        nodes.extend(np.linspace(breaks[j], breaks[j + 1], counts[j] + 1)[1:])
    sigma = np.array(nodes)
    sigma[-1] = 1.0
    return sigma


def make_grid(path: CrankPath, n: int, ramps: bool, linear: bool = False) -> Grid:
    """Distribute n intervals over the path's pieces (between breakpoints), >= 4 per piece.

    ``linear`` selects linear-a intervals (continuous a, for jerk and torque-rate limits)
    instead of constant-a ones; ``ramps`` the sigma ~ t^3 profile next to stops. Raises
    InputError when n is too small for the number of pieces.
    """
    sigma = _piece_nodes(path.breaks, n)
    # Where the path has alpha' = 0 (a clamped spline's ends, a motion that starts at rest) the
    # cranks are at rest whatever b is: b stays free there, so they can accelerate at once.
    # b = 0 is kept where the cranks start along a direction, and for the ramps.
    d1 = np.abs(np.concatenate([path.side_derivs(path.stops, -np.ones(len(path.stops)))[1],
                                path.side_derivs(path.stops, np.ones(len(path.stops)))[1]], axis=1))  # fmt: skip
    scale = float(np.max(np.abs(path.derivs(np.linspace(0.0, 1.0, 101))[1])))
    forced = [s for s, d in zip(path.stops, d1, strict=True) if ramps or np.max(d) > 1e-9 * scale]
    stop = np.isin(np.arange(len(sigma)), [int(np.argmin(np.abs(sigma - s))) for s in forced])
    jump = np.isin(np.arange(len(sigma)), [int(np.argmin(np.abs(sigma - s))) for s in path.breaks])
    types = np.full(n, LINEAR if linear else CONST)
    types[stop[:-1]] = RAMP_OUT if ramps else CONST
    types[stop[1:]] = RAMP_IN if ramps else CONST
    return Grid(sigma, np.diff(sigma), types, stop, jump)


def b_at(types, theta, h, b0, b1, aL, aR):
    """b and a at fraction theta of intervals (numpy, broadcasting)."""
    b = np.select(
        [types == CONST, types == LINEAR, types == RAMP_OUT],
        [b0 + 2 * h * theta * aL, b0 + h * theta * (2 - theta) * aL + h * theta**2 * aR, b1 * theta ** (4 / 3)],
        b0 * (1 - theta) ** (4 / 3),
    )
    a = np.select(
        [types == CONST, types == LINEAR, types == RAMP_OUT],
        [aL, (1 - theta) * aL + theta * aR, 2 / 3 * np.cbrt(theta) * b1 / h],
        -2 / 3 * np.cbrt(1 - theta) * b0 / h,
    )
    return np.maximum(b, 0.0), a


def _sorted_times(parts: list[np.ndarray], sides: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    t, side = np.concatenate(parts), np.concatenate(sides)
    order = np.lexsort((side, t))
    return t[order], side[order]


class Schedule:
    """A timing (a ``motion.Motion`` on [0, duration]): ``sample(t) -> Trajectory`` with
    the third derivative, one-sided samples at jumps, and the times of its dense check."""

    duration: float
    t_start: float = 0.0

    def sample(self, t: np.ndarray) -> Trajectory:  # pragma: no cover - interface
        """The crank motion at times t (s)."""
        raise NotImplementedError

    def dense_times(self, per_interval: int) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - interface
        """Times of the dense check and the side (-1/+1) to take at jumps."""
        raise NotImplementedError

    def sample_sided(self, t: np.ndarray, side: np.ndarray) -> Trajectory:  # pragma: no cover - interface
        """``sample`` with one-sided values (side -1 / +1) where the acceleration jumps."""
        raise NotImplementedError


class PathSchedule(Schedule):
    """A timing sigma(t) of a path: ``state3`` gives sigma and its first three time derivatives."""

    path: CrankPath

    def state3(self, t: np.ndarray, side: np.ndarray | None = None) -> tuple[np.ndarray, ...]:  # pragma: no cover
        """sigma, sigma_dot, sigma_ddot, sigma_dddot at times t (side -1/+1 at jumps)."""
        raise NotImplementedError

    def sample(self, t: np.ndarray) -> Trajectory:
        return self.path.trajectory(np.asarray(t, float), *self.state3(t))

    def sample_sided(self, t: np.ndarray, side: np.ndarray) -> Trajectory:
        return self.path.trajectory(np.asarray(t, float), *self.state3(t, side), side=side)

    def b_of_sigma(self, sigma: np.ndarray) -> np.ndarray:  # pragma: no cover - interface
        """b = sigma_dot^2 at path parameters sigma (1/s^2)."""
        raise NotImplementedError


class GridSchedule(PathSchedule):
    """sigma(t) of a solved path grid, exact on every interval.

    Parameters
    ----------
    path, grid : the path and its grid.
    b : (N+1,) sigma_dot^2 at the nodes (1/s^2).
    aL, aR : (N,) sigma_ddot at the left and right end of each interval (1/s^2).
    """

    def __init__(self, path: CrankPath, grid: Grid, b: np.ndarray, aL: np.ndarray, aR: np.ndarray) -> None:
        self.path, self.grid = path, grid
        b = np.maximum(np.asarray(b, float), 0.0)
        b[grid.stop] = 0.0
        self.b = b
        self.aL, self.aR = np.asarray(aL, float).copy(), np.asarray(aR, float).copy()
        t, h = grid.types, grid.h
        # Make constant-a intervals and ramps consistent with their node values.
        c = t == CONST
        self.aL[c] = self.aR[c] = (b[1:][c] - b[:-1][c]) / (2 * h[c])
        ro, ri = t == RAMP_OUT, t == RAMP_IN
        self.aL[ro], self.aR[ro] = 0.0, 2 * b[1:][ro] / (3 * h[ro])
        self.aL[ri], self.aR[ri] = -2 * b[:-1][ri] / (3 * h[ri]), 0.0
        self.dt = self._interval_times()
        self.t_nodes = np.concatenate([[0.0], np.cumsum(self.dt)])
        self.duration = float(self.t_nodes[-1])

    def partial_time(self, i: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """Time from node i to fraction theta of LINEAR interval i (the NLP's Gauss rule on [0, theta])."""
        return self._partial_time_and_rate(i, theta)[0]

    def _interval_times(self) -> np.ndarray:
        g, b = self.grid, self.b
        dt = np.empty(g.n)
        t = g.types
        lin = np.flatnonzero(t == LINEAR)
        dt[lin] = self.partial_time(lin, np.ones(len(lin)))
        with np.errstate(divide="ignore"):
            c = t == CONST
            dt[c] = 2 * g.h[c] / (np.sqrt(b[:-1][c]) + np.sqrt(b[1:][c]))  # exact for constant a
            for typ, end in ((RAMP_OUT, 1), (RAMP_IN, 0)):
                m = t == typ
                dt[m] = 3 * g.h[m] / np.sqrt(b[1:][m] if end else b[:-1][m])
        return dt

    def _interval(self, t: np.ndarray, side: np.ndarray | None) -> np.ndarray:
        """The interval of each time; side -1 takes the interval ending at a node."""
        i = np.searchsorted(self.t_nodes, t, side="right") - 1
        if side is not None:
            at_node = np.isclose(t, self.t_nodes[np.clip(i, 0, self.grid.n)], rtol=0,
                                 atol=1e-12 * max(self.duration, 1.0))  # fmt: skip
            i = np.where(at_node & (np.asarray(side) < 0), i - 1, i)
        return np.clip(i, 0, self.grid.n - 1)

    def _partial_time_and_rate(self, i: np.ndarray, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``partial_time`` and its derivative in theta (of the same Gauss rule: Newton's slope)."""
        s, w = gauss01(NQ_TIME)
        th = theta[:, None] * s[None, :]
        h = self.grid.h[i][:, None]
        aL, aR = self.aL[i][:, None], self.aR[i][:, None]
        bq = np.maximum(self.b[i][:, None] + h * th * (2 - th) * aL + h * th**2 * aR, 1e-300)
        db = h * (2 - 2 * th) * aL + 2 * h * th * aR  # d b / d u at u = theta s
        inv = w / np.sqrt(bq)
        t = self.grid.h[i] * theta * np.sum(inv, axis=1)
        rate = self.grid.h[i] * np.sum(inv * (1 - 0.5 * th * db / bq), axis=1)
        return t, rate

    def _invert_linear(self, i: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """theta on linear-a intervals from the time into them: Newton on the Gauss rule, kept in a
        bracket that shrinks at every step (bisection where a step would leave it). The time is
        monotone in theta; a handful of steps reach the double precision the bisection took 52 for."""
        lo, hi = np.zeros(i.size), np.ones(i.size)
        theta = np.clip(tau / np.maximum(self.dt[i], 1e-300), 0.0, 1.0)
        for _ in range(60):
            t, rate = self._partial_time_and_rate(i, theta)
            below = t < tau
            lo, hi = np.where(below, theta, lo), np.where(below, hi, theta)
            with np.errstate(divide="ignore", invalid="ignore"):
                step = theta - (t - tau) / rate
            inside = np.isfinite(step) & (step >= lo) & (step <= hi)
            new = np.where(inside, step, (lo + hi) / 2)
            moved = float(np.max(np.abs(new - theta), initial=0.0))
            theta = new
            if moved <= 1e-15:
                break
        return theta

    def state(self, t: np.ndarray, side: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
        """sigma, sigma_dot, sigma_ddot, sigma_dddot at times t (s), and the interval of each."""
        t = np.clip(np.asarray(t, float), 0.0, self.duration)
        g = self.grid
        i = self._interval(t, side)
        tau = np.clip(t - self.t_nodes[i], 0.0, self.dt[i])
        typ, h, dt = g.types[i], g.h[i], self.dt[i]
        theta = np.zeros_like(t)
        sdd3 = np.zeros_like(t)
        b0, b1, aL, aR = self.b[i], self.b[i + 1], self.aL[i], self.aR[i]
        m = typ == CONST  # sigma quadratic in t
        theta[m] = (np.sqrt(b0[m]) * tau[m] + aL[m] * tau[m] ** 2 / 2) / h[m]
        m = typ == RAMP_OUT  # sigma ~ t^3 ramps
        theta[m] = (tau[m] / dt[m]) ** 3
        sdd3[m] = 6 * h[m] / dt[m] ** 3
        m = typ == RAMP_IN
        theta[m] = 1 - ((dt[m] - tau[m]) / dt[m]) ** 3
        sdd3[m] = 6 * h[m] / dt[m] ** 3
        m = np.flatnonzero(typ == LINEAR)
        if m.size:
            theta[m] = self._invert_linear(i[m], tau[m])
        theta = np.clip(theta, 0.0, 1.0)
        b, a = b_at(typ, theta, h, b0, b1, aL, aR)
        sd = np.sqrt(b)
        lin = typ == LINEAR
        sdd3[lin] = (aR[lin] - aL[lin]) / h[lin] * sd[lin]
        sigma = g.sigma[i] + h * theta
        return sigma, sd, a, sdd3, i

    def state3(self, t: np.ndarray, side: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
        return self.state(t, side)[:4]

    def dense_times(self, per_interval: int) -> tuple[np.ndarray, np.ndarray]:
        """per_interval samples uniform in time on each interval, plus both sides of every node."""
        frac = np.arange(1, per_interval) / per_interval
        inner = (self.t_nodes[:-1, None] + self.dt[:, None] * frac[None, :]).ravel()
        n = self.grid.n
        return _sorted_times(
            [self.t_nodes[:-1], self.t_nodes[1:], inner], [np.ones(n), -np.ones(n), np.zeros(inner.size)]
        )

    def b_of_sigma(self, sigma: np.ndarray) -> np.ndarray:
        g = self.grid
        i = np.clip(np.searchsorted(g.sigma, sigma, side="right") - 1, 0, g.n - 1)
        theta = np.clip((sigma - g.sigma[i]) / g.h[i], 0.0, 1.0)
        b, _ = b_at(g.types[i], theta, g.h[i], self.b[i], self.b[i + 1], self.aL[i], self.aR[i])
        return b


class _KnotSchedule(PathSchedule):
    """sigma(t) through knots (sigma, time), by a law between consecutive knots."""

    def __init__(self, path: CrankPath, knot_sigma: np.ndarray, knot_times: np.ndarray) -> None:
        self.path = path
        self.ks = np.asarray(knot_sigma, float)
        self.kt = np.asarray(knot_times, float)
        self.t_start = float(self.kt[0])
        self.duration = float(self.kt[-1] - self.kt[0])

    def scaled(self, duration: float) -> _KnotSchedule:
        """The same timing stretched uniformly to ``duration`` (s)."""
        return type(self)(self.path, self.ks, self.kt * (duration / self.duration))


class BlendSchedule(_KnotSchedule):
    """The paper's cubic law in the path parameter: sigma goes from stop to stop with
    3 s^2 - 2 s^3 (zero speed at each stop), the stops' times given.

    Parameters
    ----------
    path : the path.
    knot_sigma : (S,) sigma of the stops (0 and 1 included).
    knot_times : (S,) their times (s).
    """

    def state(self, t: np.ndarray) -> tuple[np.ndarray, ...]:
        """sigma and its first three time derivatives (the blend's third derivative is -12 L / T^3)."""
        t = np.clip(np.asarray(t, float), self.kt[0], self.kt[-1])
        j = np.clip(np.searchsorted(self.kt, t, side="right") - 1, 0, len(self.kt) - 2)
        T = self.kt[j + 1] - self.kt[j]
        L = self.ks[j + 1] - self.ks[j]
        s = (t - self.kt[j]) / T
        sigma = self.ks[j] + L * (3 * s**2 - 2 * s**3)
        return sigma, L * (6 * s - 6 * s**2) / T, L * (6 - 12 * s) / T**2, -12 * L / T**3

    def state3(self, t: np.ndarray, side: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
        # The side picks both the blend segment (time) and the path piece (sigma) at a stop.
        return self.state(t if side is None else self._shift(t, side))

    def _shift(self, t: np.ndarray, side: np.ndarray) -> np.ndarray:
        return np.clip(np.asarray(t) + 1e-12 * np.asarray(side) * max(self.duration, 1.0), 0.0, self.duration)

    def dense_times(self, per_interval: int) -> tuple[np.ndarray, np.ndarray]:
        n = max(2000, 200 * (len(self.kt) - 1))
        t = np.linspace(self.kt[0], self.kt[-1], n)
        k = len(self.kt)
        return _sorted_times([t, self.kt, self.kt], [np.zeros(n), -np.ones(k), np.ones(k)])

    def b_of_sigma(self, sigma: np.ndarray) -> np.ndarray:
        """b at sigma (1/s^2), by inverting the cubic blend in closed form."""
        sigma = np.asarray(sigma, float)
        j = np.clip(np.searchsorted(self.ks, sigma, side="right") - 1, 0, len(self.ks) - 2)
        L = self.ks[j + 1] - self.ks[j]
        y = np.clip((sigma - self.ks[j]) / L, 0.0, 1.0)
        s = 0.5 - np.sin(np.arcsin(1 - 2 * y) / 3)  # inverse of 3 s^2 - 2 s^3
        T = self.kt[j + 1] - self.kt[j]
        return (L * (6 * s - 6 * s**2) / T) ** 2


class LinearSchedule(_KnotSchedule):
    """sigma linear in time between knots: on a ``LinearPath`` with the stops as knots this is the
    paper's cubic law; on a ``MotionPath`` with knots [0, 1], the motion itself stretched.

    Parameters
    ----------
    path : the path.
    knot_sigma, knot_times : (K,) increasing sigma (0 and 1 included) and their times (s).
    """

    def state3(self, t: np.ndarray, side: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
        """sigma and its first three time derivatives; side -1 takes the segment ending at a knot."""
        t = np.clip(np.asarray(t, float), self.kt[0], self.kt[-1])
        j = np.searchsorted(self.kt, t, side="right") - 1
        if side is not None:
            j = np.where(np.isin(t, self.kt) & (np.asarray(side) < 0), j - 1, j)
        j = np.clip(j, 0, len(self.kt) - 2)
        rate = (self.ks[j + 1] - self.ks[j]) / (self.kt[j + 1] - self.kt[j])
        sigma = self.ks[j] + rate * (t - self.kt[j])
        return sigma, rate, np.zeros_like(t), np.zeros_like(t)

    def dense_times(self, per_interval: int) -> tuple[np.ndarray, np.ndarray]:
        n = max(4001, 400 * (len(self.kt) - 1) + 1)
        knots = np.interp(self.path.waypoint_sigma, self.ks, self.kt)  # path breakpoints, both sides
        k = len(knots)
        return _sorted_times(
            [np.linspace(self.kt[0], self.kt[-1], n), knots, knots], [np.zeros(n), -np.ones(k), np.ones(k)]
        )

    def b_of_sigma(self, sigma: np.ndarray) -> np.ndarray:
        """b at sigma (1/s^2): constant on each segment."""
        j = np.clip(np.searchsorted(self.ks, sigma, side="right") - 1, 0, len(self.ks) - 2)
        return ((self.ks[j + 1] - self.ks[j]) / (self.kt[j + 1] - self.kt[j])) ** 2


def _blend(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return 3 * s**2 - 2 * s**3, 6 * s - 6 * s**2, 6 - 12 * s


class PerCrankSchedule(Schedule):
    """The cubic law with each crank's own segment times.

    Parameters
    ----------
    waypoints : (K, 3) crank angles (rad).
    times : (K, 3) time of each waypoint for each crank (s); rows 0 and K-1 equal for all cranks.
    """

    def __init__(self, waypoints: np.ndarray, times: np.ndarray) -> None:
        self.w = np.asarray(waypoints, float)
        self.times = np.asarray(times, float)
        self.duration = float(np.max(self.times[-1]))

    def sample(self, t: np.ndarray) -> Trajectory:
        return self._sample(np.asarray(t, float), np.zeros(np.shape(t)))

    def sample_sided(self, t: np.ndarray, side: np.ndarray) -> Trajectory:
        return self._sample(np.asarray(t, float), np.asarray(side, float))

    def _sample(self, t: np.ndarray, side: np.ndarray) -> Trajectory:
        n = len(t)
        al, ad, add, jerk = (np.empty((n, 3)) for _ in range(4))
        for k in range(3):
            tk = self.times[:, k]
            tt = np.clip(t, tk[0], tk[-1])
            j = np.searchsorted(tk, tt, side="right") - 1
            j = np.where(np.isin(tt, tk) & (side < 0), j - 1, j)  # left side at a waypoint
            j = np.clip(j, 0, len(tk) - 2)
            T = tk[j + 1] - tk[j]
            f, f1, f2 = _blend((tt - tk[j]) / T)
            dw = self.w[j + 1, k] - self.w[j, k]
            al[:, k], ad[:, k], add[:, k] = self.w[j, k] + dw * f, dw * f1 / T, dw * f2 / T**2
            jerk[:, k] = -12 * dw / T**3
        return Trajectory(t, al, ad, add, jerk)

    def dense_times(self, per_interval: int) -> tuple[np.ndarray, np.ndarray]:
        n = max(2001, 10 * per_interval * (len(self.w) - 1) * 20 + 1)
        knots = np.unique(self.times.ravel())
        k = len(knots)
        return _sorted_times([np.linspace(0.0, self.duration, n), knots, knots], [np.zeros(n), -np.ones(k), np.ones(k)])
