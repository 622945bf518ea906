"""Optimal timing of crank motions under actuator limits (pure core: no files, no printing).

Two problems, one result type:

1. **Path retiming** (``TimingProblem``): a fixed geometric path alpha(sigma) in crank
   space, sigma in [0, 1], retimed by a path parameter sigma(t). With
   b(sigma) = sigma_dot^2 and a(sigma) = sigma_ddot (Verscheure, Demeulenaere, Swevers,
   De Schutter, Diehl, IEEE TAC 54(10), 2009) the crank torques are linear in (a, b)::

       tau(sigma) = m(sigma) a + c(sigma) b + g(sigma),
       g = tau(alpha, 0, 0),  m = tau(alpha, 0, alpha') - g,  c = tau(alpha, alpha', alpha'') - g,

   computed with the model's own CasADi ``tau_fun`` (exact: tau is linear in
   alpha_ddot and quadratic in alpha_dot). Torque, speed and acceleration limits are
   then linear, the time and the torque-squared integral convex, so min-time and
   min-torque problems under a duration bound are convex and IPOPT finds their global
   optimum.
2. **The paper's cubic timing, optimised** (``CubicTimesProblem``): the cubic law
   through waypoints with its segment durations (shared or per crank) as variables.

Paths: ``LinearPath`` (straight segments, each run through by the smoothstep
3 u^2 - 2 u^3 in sigma, so alpha' = 0 at the waypoints and the paper's cubic law is
sigma linear in t), ``SplinePath`` (C2, clamped), ``MotionPath`` (the geometry of a motion
law or crank table, sigma = its time / its duration).

Transcription of the path problem (``Transcription``): N grid intervals with a(sigma)
constant on each (b linear; the exact sigma(t) is quadratic in t), the scheme of
Verscheure et al.; with a jerk or torque-rate limit, a(sigma) linear on each interval
instead (continuous a and torque). Where the path starts or ends along a direction
(alpha' != 0), b = 0 there (a *stop*); with ``zero_end_accel`` (implied by jerk and
torque-rate limits) every stop is left and reached with sigma ~ t^3, a = 0 at the stop,
so the torque starts and ends at the static torque. Every profile is an exact sigma(t),
so the exported motion is the optimised one, not an interpolation of it. Limits are
imposed on both sides of every node and at every interval midpoint, tightened by
``Transcription.tighten``, and verified after the solve on a dense resampling
(``Transcription.dense_per_interval`` samples per interval and both sides of every node);
where a limit is exceeded there, it is tightened on the grid by the excess and the problem
solved again (``_refine``); a violation beyond 0.1 % that remains makes the result not optimal.

Everything is SI and radians; the problem-file reader ``from_problem`` is the only
place that knows about file units and keys:

``[path]``      ``waypoints_deg`` (n x 3), ``shape`` ("linear" | "spline"), or ``file`` (a crank
                table CSV whose geometry is retimed); without ``[path]`` the geometry of
                ``[motion]`` is retimed.
``[objective]`` ``kind`` ("min_time" | "min_torque_squared" | "min_peak_torque" | "weighted"),
                ``weight_time`` (1/s, default 1), ``weight_torque`` (1/(N^2 m^2 s), default 1).
``[timing]``    ``duration_s`` (fixes the duration) or ``max_duration_s`` (bounds it),
                ``grid_points`` (N intervals, default 200), ``zero_end_accel`` (default false),
                ``samples_per_segment`` (cubic-times transcription, default 21).
``[solver]``    ``max_iter`` (default 3000), ``tol`` (default 1e-8), ``ipopt`` (a table passed
                to IPOPT as is).
"""

from __future__ import annotations

import enum
import math
import time
import weakref
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np
from scipy.interpolate import CubicSpline

from capaman_opt.errors import InputError
from capaman_opt.limits import LimitCheck, Limits, check, describe_violation, violations
from capaman_opt.model.model import Evaluation, Model
from capaman_opt.motion import Cubic, MotionLaw, Quintic, Sine, Table, Trajectory, _Segments

DEG = math.pi / 180.0
OBJECTIVES = ("min_time", "min_torque_squared", "min_peak_torque", "weighted")
Progress = Callable[[dict], None]

# Interval types of the path transcription: constant a (b linear), linear a (b quadratic),
# and the sigma ~ t^3 ramps out of and into a stop.
CONST, LINEAR, RAMP_OUT, RAMP_IN = range(4)
_NQ_TIME = 6  # Gauss points for the time integral on a LINEAR interval
_NQ_TAU = 3  # Gauss points for the torque-squared integral on every interval
_GL = {n: np.polynomial.legendre.leggauss(n) for n in (_NQ_TIME, _NQ_TAU, 8)}


def _gauss01(n: int) -> tuple[np.ndarray, np.ndarray]:
    x, w = _GL[n]
    return (x + 1) / 2, w / 2


# ====================================================================== results
class Status(enum.Enum):
    """Outcome of a timing solve."""

    OPTIMAL = "optimal"
    INFEASIBLE = "infeasible"
    NOT_CONVERGED = "not_converged"
    LIMIT_VIOLATED = "limit_violated"  # solver converged, dense check found a violation > 0.1 %


@dataclass(frozen=True)
class Objective:
    """What to minimise.

    Attributes
    ----------
    kind : "min_time" (duration, s), "min_torque_squared" (integral of sum_k tau_k^2 dt,
        N^2 m^2 s), "min_peak_torque" (max |tau_k| over the motion, N m), or "weighted"
        (weight_time * duration + weight_torque * torque-squared integral).
    weight_time, weight_torque : weights of the "weighted" kind (1/s and 1/(N^2 m^2 s)).
    """

    kind: str = "min_time"
    weight_time: float = 1.0
    weight_torque: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in OBJECTIVES:
            raise InputError(f"[objective] kind: {self.kind!r} is not one of {', '.join(OBJECTIVES)}")
        if self.weight_time < 0 or self.weight_torque < 0 or (self.weight_time == 0 and self.weight_torque == 0):
            raise InputError("[objective] weight_time, weight_torque: expected weights >= 0, not both zero")

    @property
    def uses_torque_squared(self) -> bool:
        """True when the objective integrates tau^2."""
        return self.kind == "min_torque_squared" or (self.kind == "weighted" and self.weight_torque > 0)

    def value(self, ev: Evaluation) -> float:
        """The objective evaluated on a (dense) evaluation, in its own units."""
        if self.kind == "min_time":
            return ev.traj.duration
        if self.kind == "min_peak_torque":
            return float(np.max(np.abs(ev.tau)))
        e = torque_squared(ev)
        if self.kind == "min_torque_squared":
            return e
        return self.weight_time * ev.traj.duration + self.weight_torque * e


def torque_squared(ev: Evaluation) -> float:
    """Integral of sum_k tau_k^2 dt by the trapezoid rule on the evaluation's samples (N^2 m^2 s)."""
    return float(np.trapezoid(np.sum(ev.tau**2, axis=1), ev.t))


@dataclass(frozen=True)
class Transcription:
    """How a timing problem is discretised and solved.

    Attributes
    ----------
    grid_points : N, number of grid intervals on the path (>= 4 per path piece).
    samples_per_segment : constraint samples per segment of the cubic-times problem.
    dense_per_interval : samples per interval of the after-solve check (>= 10).
    tighten : fraction by which limits are tightened on the grid (margin for the
        values between grid points).
    max_iter, tol : IPOPT iteration limit and tolerance.
    ipopt : further IPOPT options, passed as is.
    """

    grid_points: int = 200
    samples_per_segment: int = 21
    dense_per_interval: int = 10
    tighten: float = 2e-4
    max_iter: int = 3000
    tol: float = 1e-8
    ipopt: tuple[tuple[str, Any], ...] = ()

    def __post_init__(self) -> None:
        if self.grid_points < 8:
            raise InputError(f"[timing] grid_points: expected at least 8, got {self.grid_points}")
        if self.samples_per_segment < 5:
            raise InputError(f"[timing] samples_per_segment: expected at least 5, got {self.samples_per_segment}")
        if self.dense_per_interval < 10:
            raise InputError("dense_per_interval: the dense check needs at least 10 samples per interval")

    def ipopt_options(self) -> dict:
        """The IPOPT options of this transcription (quiet: progress comes from the callback)."""
        opts = {
            "print_level": 0, "sb": "yes", "max_iter": int(self.max_iter), "tol": float(self.tol),
            "mu_strategy": "adaptive",
        }  # fmt: skip
        opts.update(dict(self.ipopt))
        return opts


@dataclass
class Initial:
    """The timing the optimum is compared with (the paper's cubic law on the same path).

    Attributes
    ----------
    label : words for plots and reports.
    schedule : the timing (``sample(t) -> Trajectory``, ``duration``).
    evaluation : dense evaluation.
    checks : limit checks on it.
    objective_value : the problem's objective evaluated on it.
    """

    label: str
    schedule: Schedule
    evaluation: Evaluation
    checks: list[LimitCheck]
    objective_value: float


@dataclass
class PhasePlane:
    """Data of the phase plane b(sigma) = sigma_dot^2 (1/s^2), for plots.

    Attributes
    ----------
    sigma : (n,) path parameter.
    b : (n,) optimal b.
    b_initial : (n,) b of the initial timing (NaN where not defined).
    b_max : (n,) the largest b at which some a meets the torque, speed, acceleration
        and torque-speed limits at sigma (the maximum velocity curve; inf if unbounded).
    waypoint_sigma : sigma of the waypoints.
    note : how to read sigma on this path (for the figure).
    """

    sigma: np.ndarray
    b: np.ndarray
    b_initial: np.ndarray
    b_max: np.ndarray
    waypoint_sigma: np.ndarray
    note: str = ""


@dataclass
class TimingResult:
    """Outcome of ``solve``. Never None: a failure is a status and a message.

    Attributes
    ----------
    status : Status.
    message : one paragraph for the user.
    binding : the constraints that bind at the solution (or, on failure, that cause
        it), in the user's terms ("torque of crank 2 at waypoint 3").
    objective : objective kind; ``objective_value`` its value on the dense resampling
        (s, N^2 m^2 s or N m).
    duration : duration of the optimal motion (s), None when there is none.
    stats : solver statistics: ``iterations``, ``solve_s``, ``build_s``, ``return_status``,
        ``success``, ``solver_objective`` (the NLP's own value), ``min_duration_s`` when
        the least feasible duration was computed, ``grid_points``.
    checks : every limit on the dense resampling (peak, limit, margin, time).
    evaluation : the dense evaluation (None when there is no motion).
    schedule : the optimal timing; ``sample(t)`` gives the trajectory at any times.
    initial : the initial (comparison) timing, when one exists.
    phase : phase-plane data (path retiming and shared cubic times only).
    min_duration : least feasible duration under the limits (s), when computed.
    """

    status: Status
    message: str
    objective: str
    binding: list[str] = field(default_factory=list)
    objective_value: float | None = None
    duration: float | None = None
    stats: dict = field(default_factory=dict)
    checks: list[LimitCheck] = field(default_factory=list)
    evaluation: Evaluation | None = None
    schedule: Schedule | None = None
    initial: Initial | None = None
    phase: PhasePlane | None = None
    min_duration: float | None = None

    @property
    def optimal(self) -> bool:
        """True when the solver converged and the dense check passed."""
        return self.status is Status.OPTIMAL

    def sample(self, t: np.ndarray) -> Trajectory:
        """The optimal crank motion at times t (s); raises InputError when there is none."""
        if self.schedule is None:
            raise InputError(f"no motion to sample: {self.message}")
        return self.schedule.sample(np.asarray(t, float))

    def sample_rate(self, rate_hz: float) -> Trajectory:
        """The optimal motion at t = k / rate_hz, k = 0, 1, ... up to the first period at or
        after the end (a servo drive plays one row per period): rows after the end hold the
        final waypoint at rest.
        """
        if self.schedule is None:
            raise InputError(f"no motion to sample: {self.message}")
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise InputError(f"[export] rate_hz: expected a positive rate, got {rate_hz}")
        T = self.schedule.duration
        n = int(math.ceil(T * rate_hz - 1e-6)) + 1  # a duration 1e-6 periods past k / rate ends at row k
        t = np.arange(n) / rate_hz
        tr = self.sample(np.minimum(t, T))
        hold = t > T
        ad, add = tr.alpha_dot.copy(), tr.alpha_ddot.copy()
        ad[hold] = 0.0
        add[hold] = 0.0
        return Trajectory(t, tr.alpha, ad, add)

    def to_dict(self) -> dict:
        """JSON-friendly summary (no arrays)."""
        return {
            "status": self.status.value,
            "optimal": self.optimal,
            "message": self.message,
            "binding": list(self.binding),
            "objective": self.objective,
            "objective_value": self.objective_value,
            "duration_s": self.duration,
            "min_duration_s": self.min_duration,
            "solver": dict(self.stats),
            "limits": [c.to_dict() for c in self.checks],
            "initial": None
            if self.initial is None
            else {
                "label": self.initial.label,
                "duration_s": self.initial.schedule.duration,
                "objective_value": self.initial.objective_value,
                "limits": [c.to_dict() for c in self.initial.checks],
            },
        }


# ====================================================================== paths
class Path:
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
        self, t: np.ndarray, sigma: np.ndarray, sd: np.ndarray, sdd: np.ndarray, side: np.ndarray | None = None
    ) -> Trajectory:
        """The crank motion of a timing: alpha(sigma(t)) and its time derivatives.

        Parameters
        ----------
        t, sigma, sd, sdd : (n,) times (s), sigma, sigma_dot (1/s), sigma_ddot (1/s^2).
        side : (n,) optional -1/+1 side at breakpoints.
        """
        al, d1, d2, _ = self.derivs(sigma) if side is None else self.side_derivs(sigma, side)
        return Trajectory(
            t=np.asarray(t, float),
            alpha=al,
            alpha_dot=d1 * sd[:, None],
            alpha_ddot=d1 * sdd[:, None] + d2 * (sd**2)[:, None],
        )


def _waypoints(waypoints: np.ndarray, where: str) -> tuple[np.ndarray, np.ndarray]:
    """Checked (K, 3) waypoints (rad) and their chord-length path parameters (K,)."""
    w = np.asarray(waypoints, float)
    if w.ndim != 2 or w.shape[1] != 3 or w.shape[0] < 2:
        raise InputError(f"{where} waypoints_deg: expected at least two [a1, a2, a3], got shape {list(w.shape)}")
    seg = np.linalg.norm(np.diff(w, axis=0), axis=1)
    if np.any(seg <= 1e-9):
        j = int(np.flatnonzero(seg <= 1e-9)[0])
        raise InputError(f"{where} waypoints_deg: waypoints {j + 1} and {j + 2} are equal; a path must move")
    s = np.concatenate([[0.0], np.cumsum(seg)])
    return w, s / s[-1]


class LinearPath(Path):
    """Straight segments between waypoints; the cranks stop at each waypoint.

    Segment j spans sigma_j..sigma_j+1 (chord-length fractions) and is run through by the
    smoothstep u -> 3 u^2 - 2 u^3 of u = (sigma - sigma_j) / (sigma_j+1 - sigma_j): the
    geometry is the straight segment, and alpha' = 0 at the waypoints, so b need not vanish
    there (the cranks are at rest whatever b is) and the grid resolves the slow motion near
    the stops. The paper's cubic timing is then sigma linear in time on each segment.
    """

    kind = "linear"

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


class SplinePath(Path):
    """A C2 cubic spline through the waypoints (chord-length sigma), clamped (zero slope) at the ends."""

    kind = "spline"

    def __init__(self, waypoints: np.ndarray, where: str = "[path]") -> None:
        w, s = _waypoints(waypoints, where)
        self.spline = CubicSpline(s, w, axis=0, bc_type="clamped")
        super().__init__(w, s, [0.0, 1.0], s)

    def derivs(self, sigma: np.ndarray) -> tuple[np.ndarray, ...]:
        x = np.clip(np.asarray(sigma, float), 0.0, 1.0)
        return tuple(self.spline(x, nu) for nu in range(4))


class MotionPath(Path):
    """The geometry of a motion law: alpha(sigma) = law(t0 + sigma T0), T0 its duration."""

    kind = "motion"

    def __init__(self, motion: MotionLaw) -> None:
        self.motion = motion
        self.T0 = float(motion.duration)
        self.t0 = float(motion.t_start)  # a law is defined on [t_start, t_start + duration]
        if isinstance(motion, _Segments):
            ws = (motion.times - self.t0) / self.T0
            w = motion.waypoints
        else:
            ws = np.array([0.0, 1.0])
            w = motion.sample(np.array([self.t0, self.t0 + self.T0])).alpha
        super().__init__(w, ws, [0.0, 1.0], ws)

    def derivs(self, sigma: np.ndarray) -> tuple[np.ndarray, ...]:
        x = np.clip(np.asarray(sigma, float), 0.0, 1.0)
        t = self.t0 + x * self.T0
        tr = self.motion.sample(t)
        T = self.T0
        return tr.alpha, tr.alpha_dot * T, tr.alpha_ddot * T**2, _third_derivative(self.motion, t) * T**3


def _third_derivative(motion: MotionLaw, t: np.ndarray) -> np.ndarray:
    """d^3 alpha / dt^3 of a motion law at times t (rad/s^3)."""
    if isinstance(motion, _Segments):
        tt = np.clip(t, motion.times[0], motion.times[-1])
        seg = np.clip(np.searchsorted(motion.times, tt, side="right") - 1, 0, len(motion.times) - 2)
        T = (motion.times[seg + 1] - motion.times[seg])[:, None]
        s = ((tt - motion.times[seg]) / T[:, 0])[:, None]
        f3 = np.full_like(s, -12.0) if isinstance(motion, Cubic) else 60 - 360 * s + 360 * s**2
        if not isinstance(motion, (Cubic, Quintic)):
            raise InputError(f"no third derivative for the {motion.name!r} law")
        return (motion.waypoints[seg + 1] - motion.waypoints[seg]) * f3 / T**3
    if isinstance(motion, Sine):
        w = 2 * math.pi * motion.freq
        return -motion.amplitude * w**3 * np.cos(w * t[:, None] + motion.phase)
    if isinstance(motion, Table):
        return motion.spline(np.clip(t, motion.t_start, motion.t_start + motion.duration), 3)
    # Any other law: central differences of its acceleration.
    h = 1e-5 * max(motion.duration, 1e-3)
    return (motion.sample(t + h).alpha_ddot - motion.sample(t - h).alpha_ddot) / (2 * h)


# ====================================================================== coefficients
_COEF_CACHE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _coef_function(model: Model) -> ca.Function:
    """(alpha, alpha', alpha'', alpha''') -> g, m, c and their sigma-derivatives, from ``model.tau_fun``."""
    if model not in _COEF_CACHE:
        al, d1, d2, d3 = (ca.SX.sym(n, 3) for n in ("alpha", "d1", "d2", "d3"))
        z = ca.SX.zeros(3)
        tau = model.tau_fun
        g = tau(al, z, z)
        m0 = tau(al, z, d1)
        c0 = tau(al, d1, d2)
        # Derivatives along the path by forward AD (for torque-rate limits).
        dg = ca.jtimes(g, al, d1)
        dm = ca.jtimes(m0, ca.vertcat(al, d1), ca.vertcat(d1, d2)) - dg
        dc = ca.jtimes(c0, ca.vertcat(al, d1, d2), ca.vertcat(d1, d2, d3)) - dg
        f = ca.Function(
            "path_coefficients", [al, d1, d2, d3], [g, m0 - g, c0 - g, dg, dm, dc],
            ["alpha", "d1", "d2", "d3"], ["g", "m", "c", "dg", "dm", "dc"],
        )  # fmt: skip
        _COEF_CACHE[model] = (f, {})
    return _COEF_CACHE[model]


def path_coefficients(model: Model, path: Path, sigma: np.ndarray, side: np.ndarray | None = None) -> dict:
    """Coefficients of tau = m a + c b + g along a path.

    Parameters
    ----------
    model : the model.
    path : the path.
    sigma : (n,) path parameters; ``side`` (n,) -1/+1 for one-sided values at breakpoints.

    Returns
    -------
    dict of (n, 3) arrays: ``alpha``, ``d1``, ``d2``, ``d3`` (path derivatives, rad),
    ``g``, ``m``, ``c`` (N m) and ``dg``, ``dm``, ``dc`` (their sigma-derivatives, N m).
    """
    f, mapped = _coef_function(model)
    sigma = np.atleast_1d(np.asarray(sigma, float))
    al, d1, d2, d3 = path.derivs(sigma) if side is None else path.side_derivs(sigma, side)
    n = len(sigma)
    if n not in mapped:
        mapped[n] = f.map(n, "serial")
    out = mapped[n](al.T, d1.T, d2.T, d3.T)
    res = {"alpha": al, "d1": d1, "d2": d2, "d3": d3}
    for name, v in zip(("g", "m", "c", "dg", "dm", "dc"), out, strict=True):
        res[name] = np.array(v).T
    return res


# ====================================================================== grid and schedule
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


def make_grid(path: Path, n: int, ramps: bool, linear: bool = False) -> Grid:
    """Distribute n intervals over the path's pieces (between breakpoints), >= 4 per piece.

    ``linear`` selects linear-a intervals (continuous a, for jerk and torque-rate limits)
    instead of constant-a ones; ``ramps`` the sigma ~ t^3 profile next to stops. Raises
    InputError when n is too small for the number of pieces.
    """
    br = path.breaks
    lengths = np.diff(br)
    pieces = len(lengths)
    if n < 4 * pieces:
        raise InputError(f"[timing] grid_points = {n} is too small: the path has {pieces} pieces, give >= {4 * pieces}")
    counts = np.maximum(4, np.floor(lengths * n).astype(int))
    while counts.sum() > n:  # take back from the largest pieces
        counts[np.argmax(counts)] -= 1
    while counts.sum() < n:  # give to the piece with the longest intervals
        counts[np.argmax(lengths / counts)] += 1
    nodes = [br[0]]
    for j in range(pieces):
        nodes.extend(np.linspace(br[j], br[j + 1], counts[j] + 1)[1:])
    sigma = np.array(nodes)
    sigma[-1] = 1.0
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


def _b_at(types, theta, h, b0, b1, aL, aR):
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


class Schedule:
    """A timing: ``duration`` (s) and ``sample(t) -> Trajectory``."""

    duration: float

    def sample(self, t: np.ndarray) -> Trajectory:  # pragma: no cover - interface
        """The crank motion at times t (s)."""
        raise NotImplementedError

    def dense_times(self, per_interval: int) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - interface
        """Times of the dense check and the side (-1/+1) to take at jumps."""
        raise NotImplementedError

    def sample_sided(self, t: np.ndarray, side: np.ndarray) -> Trajectory:  # pragma: no cover - interface
        """``sample`` with one-sided values (side -1 / +1) where the acceleration jumps."""
        raise NotImplementedError


class GridSchedule(Schedule):
    """sigma(t) of a solved path grid, exact on every interval.

    Parameters
    ----------
    path, grid : the path and its grid.
    b : (N+1,) sigma_dot^2 at the nodes (1/s^2).
    aL, aR : (N,) sigma_ddot at the left and right end of each interval (1/s^2).
    """

    def __init__(self, path: Path, grid: Grid, b: np.ndarray, aL: np.ndarray, aR: np.ndarray) -> None:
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

    def _partial(self, i: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """Time from node i to fraction theta of LINEAR interval i (the NLP's Gauss rule on [0, theta])."""
        s, w = _gauss01(_NQ_TIME)
        th = theta[:, None] * s[None, :]
        h = self.grid.h[i][:, None]
        bq = self.b[i][:, None] + h * th * (2 - th) * self.aL[i][:, None] + h * th**2 * self.aR[i][:, None]
        return self.grid.h[i] * theta * np.sum(w / np.sqrt(np.maximum(bq, 1e-300)), axis=1)

    def _interval_times(self) -> np.ndarray:
        g, b = self.grid, self.b
        dt = np.empty(g.n)
        t = g.types
        lin = np.flatnonzero(t == LINEAR)
        dt[lin] = self._partial(lin, np.ones(len(lin)))
        with np.errstate(divide="ignore"):
            c = t == CONST
            dt[c] = 2 * g.h[c] / (np.sqrt(b[:-1][c]) + np.sqrt(b[1:][c]))  # exact for constant a
            for typ, end in ((RAMP_OUT, 1), (RAMP_IN, 0)):
                m = t == typ
                dt[m] = 3 * g.h[m] / np.sqrt(b[1:][m] if end else b[:-1][m])
        return dt

    def state(self, t: np.ndarray, side: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
        """sigma, sigma_dot, sigma_ddot, sigma_dddot at times t (s); side -1 takes the interval ending at a node."""
        t = np.clip(np.asarray(t, float), 0.0, self.duration)
        g = self.grid
        i = np.searchsorted(self.t_nodes, t, side="right") - 1
        if side is not None:
            at_node = np.isclose(t, self.t_nodes[np.clip(i, 0, g.n)], rtol=0, atol=1e-12 * max(self.duration, 1.0))
            i = np.where(at_node & (np.asarray(side) < 0), i - 1, i)
        i = np.clip(i, 0, g.n - 1)
        tau = np.clip(t - self.t_nodes[i], 0.0, self.dt[i])
        typ, h, dt = g.types[i], g.h[i], self.dt[i]
        theta = np.zeros_like(t)
        sdd3 = np.zeros_like(t)
        b0, b1, aL, aR = self.b[i], self.b[i + 1], self.aL[i], self.aR[i]
        # Constant-a intervals: sigma quadratic in t.
        m = typ == CONST
        theta[m] = (np.sqrt(b0[m]) * tau[m] + aL[m] * tau[m] ** 2 / 2) / h[m]
        # sigma ~ t^3 ramps.
        m = typ == RAMP_OUT
        theta[m] = (tau[m] / dt[m]) ** 3
        sdd3[m] = 6 * h[m] / dt[m] ** 3
        m = typ == RAMP_IN
        theta[m] = 1 - ((dt[m] - tau[m]) / dt[m]) ** 3
        sdd3[m] = 6 * h[m] / dt[m] ** 3
        # Linear-a intervals: invert the time integral by bisection (monotone in theta).
        m = np.flatnonzero(typ == LINEAR)
        if m.size:
            lo, hi = np.zeros(m.size), np.ones(m.size)
            target = tau[m]
            for _ in range(52):
                mid = (lo + hi) / 2
                below = self._partial(i[m], mid) < target
                lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
            theta[m] = (lo + hi) / 2
        theta = np.clip(theta, 0.0, 1.0)
        b, a = _b_at(typ, theta, h, b0, b1, aL, aR)
        sd = np.sqrt(b)
        lin = typ == LINEAR
        sdd3[lin] = (aR[lin] - aL[lin]) / h[lin] * sd[lin]
        sigma = g.sigma[i] + h * theta
        return sigma, sd, a, sdd3, i

    def sample(self, t: np.ndarray) -> Trajectory:
        sigma, sd, sdd, _, _ = self.state(t)
        return self.path.trajectory(t, sigma, sd, sdd)

    def sample_sided(self, t: np.ndarray, side: np.ndarray) -> Trajectory:
        sigma, sd, sdd, _, _ = self.state(t, side)
        return self.path.trajectory(t, sigma, sd, sdd, side=side)

    def dense_times(self, per_interval: int) -> tuple[np.ndarray, np.ndarray]:
        """per_interval samples uniform in time on each interval, plus both sides of every node."""
        frac = np.arange(1, per_interval) / per_interval
        inner = (self.t_nodes[:-1, None] + self.dt[:, None] * frac[None, :]).ravel()
        t = np.concatenate([self.t_nodes[:-1], self.t_nodes[1:], inner])
        side = np.concatenate([np.ones(self.grid.n), -np.ones(self.grid.n), np.zeros(inner.size)])
        order = np.lexsort((side, t))
        return t[order], side[order]

    def state3(self, t: np.ndarray, side: np.ndarray) -> tuple[np.ndarray, ...]:
        """sigma and its first three time derivatives at times t (side -1/+1 at nodes)."""
        return self.state(t, side)[:4]

    def b_of_sigma(self, sigma: np.ndarray) -> np.ndarray:
        """b at path parameters sigma (1/s^2)."""
        g = self.grid
        i = np.clip(np.searchsorted(g.sigma, sigma, side="right") - 1, 0, g.n - 1)
        theta = np.clip((sigma - g.sigma[i]) / g.h[i], 0.0, 1.0)
        b, _ = _b_at(g.types[i], theta, g.h[i], self.b[i], self.b[i + 1], self.aL[i], self.aR[i])
        return b


def jerk_and_torque_rate(
    model: Model, path: Path, sched: Schedule, t: np.ndarray, side: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(n, 3) crank jerk (rad/s^3) and torque rate (N m/s) of a path timing, exactly.

    jerk = d1 s3 + 3 d2 sd a + d3 sd^3 and dtau/dt = sd (dm a + dc b + 2 c a + dg) + m s3,
    with sd, a, s3 the first three time derivatives of sigma, d1..d3 the path derivatives
    and dm, dc, dg the sigma-derivatives of the torque coefficients.
    """
    sigma, sd, a, s3 = sched.state3(t, side)
    c = path_coefficients(model, path, sigma, side)
    b = sd**2
    jerk = c["d1"] * s3[:, None] + 3 * c["d2"] * (sd * a)[:, None] + c["d3"] * (sd**3)[:, None]
    rate = (
        c["dm"] * (sd * a)[:, None] + c["m"] * s3[:, None] + c["dc"] * (sd * b)[:, None]
        + 2 * c["c"] * (sd * a)[:, None] + c["dg"] * sd[:, None]
    )  # fmt: skip
    return jerk, rate


class BlendSchedule(Schedule):
    """The paper's cubic law in the path parameter: sigma goes from stop to stop with
    3 s^2 - 2 s^3 (zero speed at each stop), the stops' times given.

    Parameters
    ----------
    path : the path.
    stop_sigma : (S,) sigma of the stops (0 and 1 included).
    stop_times : (S,) their times (s).
    """

    def __init__(self, path: Path, stop_sigma: np.ndarray, stop_times: np.ndarray) -> None:
        self.path = path
        self.ss = np.asarray(stop_sigma, float)
        self.ts = np.asarray(stop_times, float)
        self.duration = float(self.ts[-1] - self.ts[0])

    def scaled(self, duration: float) -> BlendSchedule:
        """The same law stretched uniformly to ``duration`` (s)."""
        return BlendSchedule(self.path, self.ss, self.ts * (duration / self.duration))

    def state(self, t: np.ndarray) -> tuple[np.ndarray, ...]:
        t = np.clip(np.asarray(t, float), self.ts[0], self.ts[-1])
        j = np.clip(np.searchsorted(self.ts, t, side="right") - 1, 0, len(self.ts) - 2)
        T = self.ts[j + 1] - self.ts[j]
        L = self.ss[j + 1] - self.ss[j]
        s = (t - self.ts[j]) / T
        return self.ss[j] + L * (3 * s**2 - 2 * s**3), L * (6 * s - 6 * s**2) / T, L * (6 - 12 * s) / T**2

    def sample(self, t: np.ndarray) -> Trajectory:
        sigma, sd, sdd = self.state(t)
        return self.path.trajectory(t, sigma, sd, sdd)

    def sample_sided(self, t: np.ndarray, side: np.ndarray) -> Trajectory:
        # The side picks both the blend segment (time) and the path piece (sigma) at a stop.
        sigma, sd, sdd = self.state(self._shift(t, side))
        return self.path.trajectory(t, sigma, sd, sdd, side=side)

    def _shift(self, t: np.ndarray, side: np.ndarray) -> np.ndarray:
        return np.clip(np.asarray(t) + 1e-12 * np.asarray(side) * max(self.duration, 1.0), 0.0, self.duration)

    def state3(self, t: np.ndarray, side: np.ndarray) -> tuple[np.ndarray, ...]:
        """sigma and its first three time derivatives (the blend's third derivative is -12 L / T^3)."""
        tt = np.clip(self._shift(t, side), self.ts[0], self.ts[-1])
        sigma, sd, sdd = self.state(tt)
        j = np.clip(np.searchsorted(self.ts, tt, side="right") - 1, 0, len(self.ts) - 2)
        T = self.ts[j + 1] - self.ts[j]
        return sigma, sd, sdd, -12 * (self.ss[j + 1] - self.ss[j]) / T**3

    def dense_times(self, per_interval: int) -> tuple[np.ndarray, np.ndarray]:
        n = max(2000, 200 * (len(self.ts) - 1))
        t = np.linspace(self.ts[0], self.ts[-1], n)
        t = np.concatenate([t, self.ts, self.ts])
        side = np.concatenate([np.zeros(n), -np.ones(len(self.ts)), np.ones(len(self.ts))])
        order = np.lexsort((side, t))
        return t[order], side[order]

    def b_of_sigma(self, sigma: np.ndarray) -> np.ndarray:
        """b at sigma (1/s^2), by inverting the cubic blend in closed form."""
        sigma = np.asarray(sigma, float)
        j = np.clip(np.searchsorted(self.ss, sigma, side="right") - 1, 0, len(self.ss) - 2)
        L = self.ss[j + 1] - self.ss[j]
        y = np.clip((sigma - self.ss[j]) / L, 0.0, 1.0)
        s = 0.5 - np.sin(np.arcsin(1 - 2 * y) / 3)  # inverse of 3 s^2 - 2 s^3
        T = self.ts[j + 1] - self.ts[j]
        return (L * (6 * s - 6 * s**2) / T) ** 2


class LinearSchedule(Schedule):
    """sigma linear in time between knots: on a ``LinearPath`` with the stops as knots this is the
    paper's cubic law; on a ``MotionPath`` with knots [0, 1], the motion itself stretched.

    Parameters
    ----------
    path : the path.
    knot_sigma, knot_times : (K,) increasing sigma (0 and 1 included) and their times (s).
    """

    def __init__(self, path: Path, knot_sigma: np.ndarray, knot_times: np.ndarray) -> None:
        self.path = path
        self.ks = np.asarray(knot_sigma, float)
        self.kt = np.asarray(knot_times, float)
        self.duration = float(self.kt[-1] - self.kt[0])

    def scaled(self, duration: float) -> LinearSchedule:
        """The same timing stretched uniformly to ``duration`` (s)."""
        return LinearSchedule(self.path, self.ks, self.kt * (duration / self.duration))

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

    def sample(self, t: np.ndarray) -> Trajectory:
        sigma, sd, a, _ = self.state3(t)
        return self.path.trajectory(np.asarray(t, float), sigma, sd, a)

    def sample_sided(self, t: np.ndarray, side: np.ndarray) -> Trajectory:
        sigma, sd, a, _ = self.state3(t, side)
        return self.path.trajectory(np.asarray(t, float), sigma, sd, a, side=side)

    def dense_times(self, per_interval: int) -> tuple[np.ndarray, np.ndarray]:
        n = max(4001, 400 * (len(self.kt) - 1) + 1)
        knots = np.interp(self.path.waypoint_sigma, self.ks, self.kt)  # path breakpoints, both sides
        t = np.concatenate([np.linspace(self.kt[0], self.kt[-1], n), knots, knots])
        side = np.concatenate([np.zeros(n), -np.ones(len(knots)), np.ones(len(knots))])
        order = np.lexsort((side, t))
        return t[order], side[order]

    def b_of_sigma(self, sigma: np.ndarray) -> np.ndarray:
        """b at sigma (1/s^2): constant on each segment."""
        j = np.clip(np.searchsorted(self.ks, sigma, side="right") - 1, 0, len(self.ks) - 2)
        return ((self.ks[j + 1] - self.ks[j]) / (self.kt[j + 1] - self.kt[j])) ** 2


# ====================================================================== problems
@dataclass(frozen=True)
class TimingProblem:
    """Retime a fixed path under limits.

    Attributes
    ----------
    path : the geometry (``LinearPath``, ``SplinePath`` or ``MotionPath``).
    limits : the limits (SI); those on timing (torque, speed, acceleration, the
        torque-speed line, jerk, torque rate) are imposed, the geometric ones checked.
    objective : what to minimise.
    duration : fixed duration (s), or None.
    max_duration : upper bound on the duration (s), or None.
    zero_end_accel : start and end every stop with zero path acceleration (the torque
        starts and ends at the static torque); implied by a jerk or torque-rate limit.
    model : the model (default: the prototype preset).
    """

    path: Path
    limits: Limits = field(default_factory=Limits)
    objective: Objective = field(default_factory=Objective)
    duration: float | None = None
    max_duration: float | None = None
    zero_end_accel: bool = False
    model: Model = field(default_factory=Model)

    def __post_init__(self) -> None:
        _check_durations(self.objective, self.limits, self.duration, self.max_duration)

    @property
    def linear_accel(self) -> bool:
        """True when the transcription needs a continuous path acceleration (jerk or torque-rate limits)."""
        return self.limits.jerk is not None or self.limits.torque_rate is not None

    @property
    def ramps(self) -> bool:
        """True when stops use the zero-acceleration (sigma ~ t^3) profile."""
        return self.zero_end_accel or self.linear_accel


@dataclass(frozen=True)
class CubicTimesProblem:
    """The paper's cubic law through waypoints, its segment durations optimised.

    Attributes
    ----------
    waypoints : (K, 3) crank angles (rad).
    per_crank : each crank has its own segment durations (they sum to the same total).
    segment_bounds : (K-1, 2) [min, max] duration of each segment (s), or None.
    limits, objective, duration, max_duration, model : as in ``TimingProblem``.
    """

    waypoints: np.ndarray
    limits: Limits = field(default_factory=Limits)
    objective: Objective = field(default_factory=Objective)
    duration: float | None = None
    max_duration: float | None = None
    per_crank: bool = False
    segment_bounds: np.ndarray | None = None
    model: Model = field(default_factory=Model)

    def __post_init__(self) -> None:
        w = np.asarray(self.waypoints, float)
        if w.ndim != 2 or w.shape[1] != 3 or w.shape[0] < 2:
            raise InputError(f"[motion] waypoints_deg: expected at least two [a1, a2, a3], got shape {list(w.shape)}")
        _check_durations(self.objective, self.limits, self.duration, self.max_duration)
        if self.segment_bounds is not None:
            b = np.asarray(self.segment_bounds, float)
            if b.shape != (w.shape[0] - 1, 2) or np.any(b[:, 0] <= 0) or np.any(b[:, 1] < b[:, 0]):
                raise InputError("[motion] segment_bounds_s: expected one [min, max] pair per segment, 0 < min <= max")
            if self.duration is not None and not (b[:, 0].sum() <= self.duration <= b[:, 1].sum()):
                raise InputError(
                    f"[timing] duration_s = {self.duration:g} s is outside the range "
                    f"[{b[:, 0].sum():g}, {b[:, 1].sum():g}] s that segment_bounds_s allows"
                )
        if self.limits.jerk is not None or self.limits.torque_rate is not None:
            raise InputError(
                "[limits] jerk_degps3 / torque_rate_Nmps: the cubic law's acceleration jumps at every waypoint, "
                "so these limits apply to path retiming ([path]) only"
            )


def _timing_limits(limits: Limits) -> list[str]:
    names = ("torque", "speed", "accel", "stall_torque", "jerk", "torque_rate")
    return [n for n in names if getattr(limits, n) is not None]


def _check_durations(obj: Objective, limits: Limits, duration: float | None, max_duration: float | None) -> None:
    if duration is not None and max_duration is not None:
        raise InputError("[timing] duration_s and max_duration_s: give one of them (fixed or bounded duration)")
    for name, v in (("duration_s", duration), ("max_duration_s", max_duration)):
        if v is not None and not (math.isfinite(v) and v > 0):
            raise InputError(f"[timing] {name}: expected a positive duration, got {v}")
    if obj.kind == "min_time":
        if duration is not None:
            raise InputError("[timing] duration_s: a fixed duration leaves nothing for min_time to minimise")
        if not _timing_limits(limits):
            raise InputError(
                "[objective] kind = 'min_time' needs a limit on the motion: one of torque_Nm, speed_degps, "
                "accel_degps2, stall_torque_Nm/no_load_speed_degps, jerk_degps3, torque_rate_Nmps in [limits]"
            )
    elif obj.kind in ("min_torque_squared", "min_peak_torque") and duration is None and max_duration is None:
        raise InputError(f"[objective] kind = '{obj.kind}' needs [timing] duration_s or max_duration_s")


# ====================================================================== NLP machinery
class _ProgressCallback(ca.Callback):
    """IPOPT iteration callback forwarding (iteration, objective, primal infeasibility) to a Python function."""

    def __init__(self, name: str, nx: int, ng: int, np_: int) -> None:
        ca.Callback.__init__(self)
        self.nx, self.ng, self.np_ = nx, ng, np_
        self.fn: Progress | None = None
        self.lbg = self.ubg = None
        self.phase = ""
        self.iter = 0
        self.construct(name, {})

    def get_n_in(self) -> int:
        return ca.nlpsol_n_out()

    def get_n_out(self) -> int:
        return 1

    def get_name_in(self, i: int) -> str:
        return ca.nlpsol_out(i)

    def get_name_out(self, i: int) -> str:
        return "ret"

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        n = ca.nlpsol_out(i)
        size = {"f": 1, "x": self.nx, "lam_x": self.nx, "g": self.ng, "lam_g": self.ng, "lam_p": self.np_}[n]
        return ca.Sparsity.dense(size, 1)

    def eval(self, arg: list) -> list:
        if self.fn is not None:
            g = np.array(arg[2]).ravel()
            inf = float(np.max(np.maximum(self.lbg - g, 0) + np.maximum(g - self.ubg, 0), initial=0.0))
            self.fn({"phase": self.phase, "iter": self.iter, "objective": float(arg[1]), "inf_pr": inf})
        self.iter += 1
        return [0]


@dataclass
class _NLP:
    solver: ca.Function
    callback: _ProgressCallback
    build_s: float
    rows: dict  # family -> (start, count) in g
    nx: int
    ng: int
    nparam: int
    param_names: list = field(default_factory=list)  # path-data parameter blocks, in order
    row_points: dict = field(default_factory=dict)  # family -> indices of its points (rows crank-major)
    ilin: np.ndarray = field(default_factory=lambda: np.zeros(0, int))  # linear-a intervals (a variables)
    speed_bound: bool = False  # speed at the nodes imposed as a bound on b


_PATH_CACHE: dict[tuple, _NLP] = {}


@dataclass(frozen=True)
class _Points:
    """Evaluation points (interval index, fraction theta) of a grid, with their kinds."""

    ip: np.ndarray
    theta: np.ndarray
    types: np.ndarray
    at_stop: np.ndarray
    side: np.ndarray

    @property
    def n(self) -> int:
        return len(self.ip)


def _constraint_points(grid: Grid) -> _Points:
    """Where the limits are imposed: both sides of every node and every interval midpoint
    (the path derivatives vary within an interval, and on linear-a grids b is quadratic).
    ``_row_points`` picks the points of each row family.
    """
    n = grid.n
    linear = bool(np.any(grid.types == LINEAR))
    if linear:  # the right ends serve the jerk and torque-rate rows (they jump at every node)
        ip = [np.arange(n), np.arange(n), np.arange(n)]
        th = [np.zeros(n), np.full(n, 0.5), np.ones(n)]
    else:
        ip = [np.arange(n), np.arange(n), np.arange(n)]
        th = [np.zeros(n), np.ones(n), np.full(n, 0.5)]
    ip, th = np.concatenate(ip), np.concatenate(th)
    order = np.lexsort((th, ip))
    ip, th = ip[order], th[order]
    at_stop = ((th == 0) & grid.stop[ip]) | ((th == 1) & grid.stop[ip + 1])
    side = np.where(th == 0, 1.0, np.where(th == 1, -1.0, 0.0))
    return _Points(ip, th, grid.types[ip], at_stop, side)


def _row_points(grid: Grid, pts: _Points, family: str) -> np.ndarray:
    """Indices of the points where a row family is imposed (see ``_constraint_points``)."""
    if not np.any(grid.types == LINEAR):
        # Constant a: a jumps at every node, so both sides count; the speed limit at the nodes
        # is a bound on b there (``_PathRun.xbounds``), so its rows are the midpoints only.
        return np.flatnonzero(pts.theta == 0.5) if family == "speed" else np.arange(pts.n)
    if family in ("jerk", "torque_rate"):  # they jump at every node, where da/dsigma does
        return np.arange(pts.n)
    # Torque, speed, acceleration are continuous at nodes where a is: one side suffices there.
    return np.flatnonzero((pts.theta != 1) | grid.jump[pts.ip + 1])


def _energy_points(grid: Grid) -> tuple[_Points, np.ndarray, np.ndarray]:
    """Gauss points of the torque-squared integral.

    Returns the points, the Gauss weight of each, and a mask of the points whose
    parameter is proportional to time (next to stops: sigma ~ t^2 or t^3 there, so the
    substitution removes the 1/sqrt(b) singularity); the others integrate h / sqrt(b) in sigma.
    """
    s, w = _gauss01(_NQ_TAU)
    n = grid.n
    ip = np.repeat(np.arange(n), _NQ_TAU)
    sq = np.tile(s, n)
    typ = grid.types[ip]
    out = (typ == CONST) & grid.stop[ip]
    inn = (typ == CONST) & grid.stop[ip + 1]
    th = np.select(
        [out, inn, typ == RAMP_OUT, typ == RAMP_IN],
        [sq**2, 1 - (1 - sq) ** 2, sq**3, 1 - (1 - sq) ** 3],
        sq,
    )
    timed = out | inn | (typ == RAMP_OUT) | (typ == RAMP_IN)
    return _Points(ip, th, typ, np.zeros(len(ip), bool), np.zeros(len(ip))), np.tile(w, n), timed


def _weights(pts: _Points) -> dict[str, np.ndarray]:
    """Numeric weights of a(theta), b(theta) in (aL, aR, b_i, b_{i+1}) for every point (see ``_b_at``)."""
    th, t = pts.theta, pts.types
    z = np.zeros_like(th)
    cst, lin, ro, ri = (t == k for k in (CONST, LINEAR, RAMP_OUT, RAMP_IN))
    return {
        # a = A1 aL + A2 aR + (A3 b_i + A4 b_{i+1}) / h
        "A1": np.where(lin, 1 - th, np.where(cst, 1.0, z)),
        "A2": np.where(lin, th, z),
        "A3": np.where(ri, -2 / 3 * np.cbrt(1 - th), z),
        "A4": np.where(ro, 2 / 3 * np.cbrt(th), z),
        # b = B3 b_i + B4 b_{i+1} + h (B1 aL + B2 aR)
        "B1": np.where(lin, th * (2 - th), np.where(cst, 2 * th, z)),
        "B2": np.where(lin, th**2, z),
        "B3": np.where(lin | cst, 1.0, np.where(ri, (1 - th) ** (4 / 3), z)),
        "B4": np.where(ro, th ** (4 / 3), z),
        # sqrt(b) of a ramp: sqrt(b_end) * S
        "S3": np.where(ri, (1 - th) ** (2 / 3), z),
        "S4": np.where(ro, th ** (2 / 3), z),
    }


def _gather(x: ca.SX, idx: np.ndarray) -> ca.SX:
    return x[[int(i) for i in idx]]


def _ab_expr(pts: _Points, b: ca.SX, aL: ca.SX, aR: ca.SX, h: ca.SX) -> tuple[ca.SX, ca.SX, dict]:
    w = {k: ca.DM(v) for k, v in _weights(pts).items()}
    ip = pts.ip
    aLp, aRp, b0, b1, hp = _gather(aL, ip), _gather(aR, ip), _gather(b, ip), _gather(b, ip + 1), _gather(h, ip)
    a = w["A1"] * aLp + w["A2"] * aRp + (w["A3"] * b0 + w["A4"] * b1) / hp
    bb = w["B3"] * b0 + w["B4"] * b1 + hp * (w["B1"] * aLp + w["B2"] * aRp)
    return a, bb, {"w": w, "aL": aLp, "aR": aRp, "b0": b0, "b1": b1, "h": hp}


def _accelerations(grid: Grid, xb: ca.SX, h: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX, np.ndarray]:
    """sigma_ddot at both ends of every interval: variables on linear-a intervals, derived
    from b elsewhere (constant a = (b_i+1 - b_i) / 2h; ramps 0 at the stop, 2 b / 3h at the other end).

    Returns aL, aR (scaled like b), the variables xaL, xaR of the linear-a intervals, and their indices.
    """
    n, t = grid.n, grid.types
    ilin = np.flatnonzero(t == LINEAR)
    xaL, xaR = ca.SX.sym("aL", len(ilin)), ca.SX.sym("aR", len(ilin))
    b0, b1 = xb[:-1], xb[1:]
    cst = ca.DM((t == CONST).astype(float))
    ro = ca.DM((t == RAMP_OUT).astype(float))
    ri = ca.DM((t == RAMP_IN).astype(float))
    aL = cst * (b1 - b0) / (2 * h) + ri * (-2 * b0 / (3 * h))
    aR = cst * (b1 - b0) / (2 * h) + ro * (2 * b1 / (3 * h))
    if ilin.size:
        zL, zR = ca.SX.zeros(n), ca.SX.zeros(n)
        zL[ilin.tolist()] = xaL
        zR[ilin.tolist()] = xaR
        aL, aR = aL + zL, aR + zR
    return aL, aR, xaL, xaR, ilin


def _interval_times(grid: Grid, b: ca.SX, aL: ca.SX, aR: ca.SX, h: ca.SX) -> ca.SX:
    """Duration of every interval (s): closed form for constant a and ramps, Gauss rule on linear a."""
    n, t = grid.n, grid.types
    dt = ca.SX.zeros(n)
    left, right = grid.stop[:-1], grid.stop[1:]
    groups = [
        ((t == CONST) & left, lambda b0, b1, hh: 2 * hh / ca.sqrt(b1)),  # no sqrt(0) at a stop
        ((t == CONST) & right, lambda b0, b1, hh: 2 * hh / ca.sqrt(b0)),
        ((t == CONST) & ~left & ~right, lambda b0, b1, hh: 2 * hh / (ca.sqrt(b0) + ca.sqrt(b1))),
        (t == RAMP_OUT, lambda b0, b1, hh: 3 * hh / ca.sqrt(b1)),
        (t == RAMP_IN, lambda b0, b1, hh: 3 * hh / ca.sqrt(b0)),
    ]
    for mask, fn in groups:
        idx = np.flatnonzero(mask)
        if idx.size:
            dt[idx.tolist()] = fn(_gather(b, idx), _gather(b, idx + 1), _gather(h, idx))
    ilin = np.flatnonzero(t == LINEAR)
    if ilin.size:
        s, wq = _gauss01(_NQ_TIME)
        b0n, aLn, aRn, hn = _gather(b, ilin), _gather(aL, ilin), _gather(aR, ilin), _gather(h, ilin)
        acc = 0
        for sq, wv in zip(s, wq, strict=True):
            acc = acc + wv / ca.sqrt(b0n + hn * sq * (2 - sq) * aLn + hn * sq**2 * aRn)
        dt[ilin.tolist()] = hn * acc
    return dt


def _build_path_nlp(grid: Grid, kind: str, flags: frozenset, duration_row: bool, ipopt: dict) -> _NLP:
    """Build (once per structure) the path-retiming NLP with path data and scales as parameters.

    Decision variables (scaled by the parameter ``scale[0]`` so that they are O(1)): b at
    the nodes, then sigma_ddot at both ends of each linear-a interval, then the peak
    torque (min_peak_torque). Limits are bounds on the constraint rows (``lbg``, ``ubg``)
    and on b (the speed limit on constant-a grids), so they change without a rebuild.
    """
    linear = bool(np.any(grid.types == LINEAR))
    key = (
        tuple(grid.types.tolist()), tuple(grid.stop.tolist()), tuple(grid.jump.tolist()),
        kind, flags, duration_row, tuple(sorted(ipopt.items())),
    )  # fmt: skip
    if key in _PATH_CACHE:
        return _PATH_CACHE[key]
    t0 = time.perf_counter()
    n = grid.n
    pts = _constraint_points(grid)
    P = pts.n
    xb = ca.SX.sym("b", n + 1)
    h = ca.SX.sym("h", n)
    scale = ca.SX.sym("scale", 4)  # b scale, torque-speed ratio stall/no_load, weight_time, weight_torque
    bs, r_ts, w_t, w_tau = scale[0], scale[1], scale[2], scale[3]
    xaLs, xaRs, xaL, xaR, ilin = _accelerations(grid, xb, h)
    xs = [xb, xaL, xaR]
    peak = kind == "min_peak_torque"
    if peak:
        # One copy of the peak per interval, chained by equalities: a single peak variable
        # would be a dense column in every torque row and fill the KKT factorisation.
        xP = ca.SX.sym("peak", n)
        xs.append(xP)
    b, aL, aR = bs * xb, bs * xaLs, bs * xaRs
    rates = bool(flags & {"jerk", "torque_rate"})
    names = ["G", "M", "C", "D1", "D2"] + (["D3", "dG", "dM", "dC"] if rates else [])
    par = {nm: ca.SX.sym(nm, P, 3) for nm in names}
    plist = [h, scale] + [ca.vec(par[nm]) for nm in names]
    a_p, b_p, parts = _ab_expr(pts, b, aL, aR, h)
    rep = lambda v: ca.repmat(v, 1, 3)  # noqa: E731
    tau = par["M"] * rep(a_p) + par["C"] * rep(b_p) + par["G"]
    rows: dict[str, tuple[int, int]] = {}
    row_points: dict[str, np.ndarray] = {}
    g_list: list[ca.SX] = []

    def add(name: str, expr: ca.SX) -> None:
        if expr.size1() == P and expr.size2() == 3:  # a limit family at the points, crank by crank
            idx = _row_points(grid, pts, name)
            row_points[name] = idx
            expr = expr[[int(i) for i in idx], :]
        start = sum(int(e.numel()) for e in g_list)
        g_list.append(ca.vec(expr))
        rows[name] = (start, int(expr.numel()))

    lin = pts.types == LINEAR
    if flags & {"torque_speed", "jerk", "torque_rate"}:
        # sigma_dot at the points, never differentiating sqrt at 0 (b = 0 at stops exactly).
        w = parts["w"]
        ro = ca.DM((pts.types == RAMP_OUT).astype(float))
        ri = ca.DM((pts.types == RAMP_IN).astype(float))
        plain = ca.DM((~pts.at_stop & np.isin(pts.types, (CONST, LINEAR))).astype(float))
        sd = (
            plain * ca.sqrt(b_p * plain + (1 - plain))
            + ri * w["S3"] * ca.sqrt(parts["b0"] * ri + (1 - ri))
            + ro * w["S4"] * ca.sqrt(parts["b1"] * ro + (1 - ro))
        )
    add("torque", tau)
    if "speed" in flags:
        add("speed", par["D1"] ** 2 * rep(b_p))
    if "accel" in flags:
        add("accel", par["D1"] * rep(a_p) + par["D2"] * rep(b_p))
    if "torque_speed" in flags:
        spd = r_ts * ca.fabs(par["D1"]) * rep(sd)
        add("torque_speed_pos", tau + spd)
        add("torque_speed_neg", -tau + spd)
    if rates:
        # sigma_dddot: (da/dsigma) sigma_dot on linear-a intervals, constant (2/9) b^1.5 / h^2 on ramps.
        nm_ = ca.DM(lin.astype(float))
        ro = ca.DM((pts.types == RAMP_OUT).astype(float))
        ri = ca.DM((pts.types == RAMP_IN).astype(float))
        hp = parts["h"]
        s3 = (
            nm_ * sd * (parts["aR"] - parts["aL"]) / hp
            + 2 / 9 * (ro * parts["b1"] ** 1.5 + ri * parts["b0"] ** 1.5) / hp**2
        )
        if "jerk" in flags:
            add("jerk", par["D1"] * rep(s3) + 3 * par["D2"] * rep(sd * a_p) + par["D3"] * rep(sd**3))
        if "torque_rate" in flags:
            add(
                "torque_rate",
                par["dM"] * rep(sd * a_p) + par["M"] * rep(s3) + par["dC"] * rep(sd * b_p)
                + 2 * par["C"] * rep(sd * a_p) + par["dG"] * rep(sd),
            )  # fmt: skip
    if peak:
        pk = rep(_gather(xP, pts.ip))
        add("peak_pos", tau - pk)
        add("peak_neg", -tau - pk)
        add("peak_chain", xP[1:] - xP[:-1])
    if linear:
        mid = np.flatnonzero(lin & (pts.theta == 0.5))
        add("b_mid", _gather(b_p, mid) / bs)  # b is quadratic on linear-a intervals: keep it >= 0 between nodes
        hl = _gather(h, ilin)
        dyn = [_gather(xb, ilin + 1) - _gather(xb, ilin) - hl * (xaL + xaR)]
        nodes = np.array([j for j in range(1, n) if not grid.stop[j]], dtype=int)
        if nodes.size:  # a continuous at every node that is not a stop
            dyn.append(_gather(xaRs, nodes - 1) - _gather(xaLs, nodes))
        add("dynamics", ca.vertcat(*dyn))
    dt = _interval_times(grid, b, aL, aR, h)
    T = ca.sum1(dt)
    if duration_row:
        add("duration", T)
    if kind == "min_time":
        f = T
    elif peak:
        f = xP[0]
    else:
        epts, ew, timed = _energy_points(grid)
        for nm in ("Gq", "Mq", "Cq"):
            par[nm] = ca.SX.sym(nm, epts.n, 3)
            plist.append(ca.vec(par[nm]))
        aq, bq, _ = _ab_expr(epts, b, aL, aR, h)
        tq = par["Mq"] * rep(aq) + par["Cq"] * rep(bq) + par["Gq"]
        sg = ca.DM((~timed).astype(float))
        wgt = ca.DM(ew) * (sg * _gather(h, epts.ip) / ca.sqrt(bq * sg + (1 - sg)) + (1 - sg) * _gather(dt, epts.ip))
        E = ca.sum1(wgt * ca.sum2(tq**2))
        f = E if kind == "min_torque_squared" else w_t * T + w_tau * E
    x = ca.vertcat(*xs)
    g = ca.vertcat(*g_list)
    p = ca.vertcat(*plist)
    cb = _ProgressCallback(f"progress_{len(_PATH_CACHE)}", x.numel(), g.numel(), p.numel())
    opts = {"ipopt": dict(ipopt), "print_time": False, "iteration_callback": cb, "show_eval_warnings": False}
    solver = ca.nlpsol("timing", "ipopt", {"x": x, "f": f, "g": g, "p": p}, opts)
    nlp = _NLP(
        solver, cb, time.perf_counter() - t0, rows, int(x.numel()), int(g.numel()), int(p.numel()),
        param_names=names, row_points=row_points, ilin=ilin, speed_bound=not linear,
    )  # fmt: skip
    _PATH_CACHE[key] = nlp
    return nlp


# ====================================================================== limits in (a, b)
_FAMILY_WORDS = {
    "torque": "torque", "speed": "speed", "accel": "acceleration", "torque_speed_pos": "torque-speed line use",
    "torque_speed_neg": "torque-speed line use", "jerk": "jerk", "torque_rate": "torque rate",
    "peak_pos": "|torque| at the peak", "peak_neg": "|torque| at the peak",
}  # fmt: skip
_LIMIT_KEYS = {
    "torque": "torque_Nm", "speed": "speed_degps", "accel": "accel_degps2", "torque_speed_pos": "stall_torque_Nm",
    "torque_speed_neg": "stall_torque_Nm", "jerk": "jerk_degps3", "torque_rate": "torque_rate_Nmps",
}  # fmt: skip


def _flags(limits: Limits) -> frozenset:
    f = set()
    for name, flag in (("speed", "speed"), ("accel", "accel"), ("stall_torque", "torque_speed"), ("jerk", "jerk")):
        if getattr(limits, name) is not None:
            f.add(flag)
    if limits.torque_rate is not None:
        f.add("torque_rate")
    return frozenset(f)


def _feasible(coef: dict, limits: Limits, b: np.ndarray) -> np.ndarray:
    """(n,) True where some a meets the torque, speed, acceleration and torque-speed limits at b (1/s^2)."""
    g, m, c, d1, d2 = (coef[k] for k in ("g", "m", "c", "d1", "d2"))
    bb = b[:, None]
    lo = np.full(len(b), -np.inf)
    hi = np.full(len(b), np.inf)
    ok = np.ones(len(b), bool)

    def band(coef_a: np.ndarray, rest: np.ndarray, bound: np.ndarray) -> None:
        nonlocal lo, hi, ok
        for k in range(3):
            ca_, r, bd = coef_a[:, k], rest[:, k], bound[:, k]
            small = np.abs(ca_) < 1e-12
            ok &= ~small | (np.abs(r) <= bd)
            with np.errstate(divide="ignore", invalid="ignore"):
                e1, e2 = (-bd - r) / ca_, (bd - r) / ca_
            lo = np.where(small, lo, np.maximum(lo, np.minimum(e1, e2)))
            hi = np.where(small, hi, np.minimum(hi, np.maximum(e1, e2)))

    rest = c * bb + g
    if limits.torque is not None:
        band(m, rest, np.full_like(rest, limits.torque))
    if limits.stall_torque is not None:
        eff = limits.stall_torque * (1 - np.abs(d1) * np.sqrt(bb) / limits.no_load_speed)
        ok &= np.all(eff >= 0, axis=1)
        band(m, rest, np.maximum(eff, 0))
    if limits.speed is not None:
        ok &= np.all(d1**2 * bb <= limits.speed**2, axis=1)
    if limits.accel is not None:
        band(d1, d2 * bb, np.full_like(rest, limits.accel))
    return ok & (lo <= hi)


def max_feasible_b(coef: dict, limits: Limits, iters: int = 50) -> np.ndarray:
    """The maximum velocity curve: the largest b = sigma_dot^2 at which some a meets the
    torque, speed, acceleration and torque-speed limits at each point.

    Parameters
    ----------
    coef : ``path_coefficients`` at n points.
    limits : the limits (SI).

    Returns
    -------
    (n,) b_max (1/s^2); -1 where no (a, b >= 0) is feasible; inf where b is unbounded.
    The feasible b need not start at 0 (where alpha' = 0, only a large enough b may hold
    the torque), so b is scanned over 0 and 1e-6..1e10 1/s^2 before the bisection.
    """
    n = len(coef["g"])
    scan = np.concatenate([[0.0], np.logspace(-6, 10, 97)])
    ok = np.stack([_feasible(coef, limits, np.full(n, b)) for b in scan], axis=1)
    last = len(scan) - 1 - np.argmax(ok[:, ::-1], axis=1)  # largest feasible scan value
    unbounded = ok[:, -1]
    lo = scan[last]
    hi = scan[np.minimum(last + 1, len(scan) - 1)]
    for _ in range(iters):
        mid = (lo + hi) / 2
        f = _feasible(coef, limits, mid)
        lo, hi = np.where(f, mid, lo), np.where(f, hi, mid)
    return np.where(~ok.any(axis=1), -1.0, np.where(unbounded, np.inf, lo))


def least_feasible_duration(model: Model, schedule: Schedule, limits: Limits) -> float | None:
    """The least duration to which ``schedule`` can be stretched uniformly within the
    torque, speed, acceleration and torque-speed limits (s); None if no stretch is feasible.

    Under a uniform stretch of duration D0 to D, with s = (D0 / D)^2, the torque is
    g + (tau - g) s, the speed scales with sqrt(s), the acceleration with s: exact.
    """
    t, side = schedule.dense_times(10)
    tr = schedule.sample_sided(t, side)
    tau = model.torques(tr.alpha, tr.alpha_dot, tr.alpha_ddot)
    g = model.torques(tr.alpha, np.zeros_like(tr.alpha), np.zeros_like(tr.alpha))
    d = tau - g

    def ok(s: float) -> bool:
        q = np.abs(g + d * s)
        v = np.abs(tr.alpha_dot) * math.sqrt(s)
        res = True
        if limits.torque is not None:
            res &= bool(np.all(q <= limits.torque))
        if limits.speed is not None:
            res &= bool(np.all(v <= limits.speed))
        if limits.accel is not None:
            res &= bool(np.all(np.abs(tr.alpha_ddot) * s <= limits.accel))
        if limits.stall_torque is not None:
            res &= bool(np.all(q / limits.stall_torque + v / limits.no_load_speed <= 1))
        return res

    grid = np.logspace(-8, 8, 161)
    flags = [ok(s) for s in grid]
    if not flags[0]:
        return None
    if all(flags):
        return None
    j = flags.index(False)
    lo, hi = grid[j - 1], grid[j]
    for _ in range(60):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return schedule.duration / math.sqrt(lo)


# ====================================================================== path solve
@dataclass
class _Solution:
    success: bool
    return_status: str
    iterations: int
    solve_s: float
    build_s: float
    f: float
    x: np.ndarray
    g: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    nlp: _NLP
    schedule: GridSchedule | None
    kind: str
    lam_g: np.ndarray | None = None


class _PathRun:
    """One path problem on one grid: coefficients computed once, NLPs from the cache."""

    def __init__(self, problem: TimingProblem, tr: Transcription) -> None:
        self.pb, self.tr = problem, tr
        self.model, self.path, self.limits = problem.model, problem.path, problem.limits
        self.grid = make_grid(problem.path, tr.grid_points, problem.ramps, linear=problem.linear_accel)
        self.pts = _constraint_points(self.grid)
        g = self.grid
        self.sig_p = g.sigma[self.pts.ip] + g.h[self.pts.ip] * self.pts.theta
        self.coef = path_coefficients(self.model, self.path, self.sig_p, self.pts.side)
        self.flags = _flags(self.limits)
        self.tight = dict.fromkeys(("torque", "speed", "accel", "torque_speed", "jerk", "torque_rate"), tr.tighten)
        self._energy: dict | None = None

    # ------------------------------------------------------------ numeric data
    def energy_coef(self) -> dict:
        if self._energy is None:
            ep, _, _ = _energy_points(self.grid)
            sig = self.grid.sigma[ep.ip] + self.grid.h[ep.ip] * ep.theta
            self._energy = path_coefficients(self.model, self.path, sig)
        return self._energy

    def params(self, nlp: _NLP, kind: str, bs: float) -> np.ndarray:
        lim = self.limits
        ratio = lim.stall_torque / lim.no_load_speed if lim.stall_torque is not None else 1.0
        ob = self.pb.objective
        parts = [self.grid.h, [bs, ratio, ob.weight_time, ob.weight_torque]]
        key = {"G": "g", "M": "m", "C": "c", "D1": "d1", "D2": "d2", "D3": "d3", "dG": "dg", "dM": "dm", "dC": "dc"}
        for nm in nlp.param_names:
            parts.append(self.coef[key[nm]].ravel(order="F"))
        if kind in ("min_torque_squared", "weighted"):
            e = self.energy_coef()
            parts += [e["g"].ravel(order="F"), e["m"].ravel(order="F"), e["c"].ravel(order="F")]
        return np.concatenate([np.asarray(p, float).ravel() for p in parts])

    def bounds(self, nlp: _NLP, dur: tuple[float, float] | None) -> tuple[np.ndarray, np.ndarray]:
        lim, tg = self.limits, self.tight
        lbg, ubg = np.full(nlp.ng, -np.inf), np.full(nlp.ng, np.inf)

        def put(name: str, lo: float, hi: float) -> None:
            if name in nlp.rows:
                s, n = nlp.rows[name]
                lbg[s : s + n], ubg[s : s + n] = lo, hi

        if lim.torque is not None:
            k = 1 - tg["torque"]
            put("torque", -lim.torque * k, lim.torque * k)
        if lim.speed is not None:
            put("speed", -np.inf, (lim.speed * (1 - tg["speed"])) ** 2)
        if lim.accel is not None:
            k = 1 - tg["accel"]
            put("accel", -lim.accel * k, lim.accel * k)
        if lim.stall_torque is not None:
            k = 1 - tg["torque_speed"]
            put("torque_speed_pos", -np.inf, lim.stall_torque * k)
            put("torque_speed_neg", -np.inf, lim.stall_torque * k)
        if lim.jerk is not None:
            k = 1 - tg["jerk"]
            put("jerk", -lim.jerk * k, lim.jerk * k)
        if lim.torque_rate is not None:
            k = 1 - tg["torque_rate"]
            put("torque_rate", -lim.torque_rate * k, lim.torque_rate * k)
        put("peak_pos", -np.inf, 0.0)
        put("peak_neg", -np.inf, 0.0)
        put("peak_chain", 0.0, 0.0)
        put("b_mid", 0.0, np.inf)
        put("dynamics", 0.0, 0.0)
        if dur is not None:
            put("duration", dur[0], dur[1])
        return lbg, ubg

    def xbounds(self, nlp: _NLP, bs: float) -> tuple[np.ndarray, np.ndarray]:
        g, n = self.grid, self.grid.n
        lbx, ubx = np.full(nlp.nx, -np.inf), np.full(nlp.nx, np.inf)
        lbx[: n + 1] = 0.0
        if self.limits.speed is not None and nlp.speed_bound:
            # Constant-a grids: b is linear between nodes, so the speed limit at both sides
            # of every node is exact, and it is a bound on b there.
            vmax = (self.limits.speed * (1 - self.tight["speed"])) ** 2
            d1sq = np.max(self.coef["d1"] ** 2, axis=1)
            with np.errstate(divide="ignore"):
                bmax = np.where(d1sq > 0, vmax / d1sq, np.inf)
            at_node = self.pts.theta != 0.5
            node = self.pts.ip + (self.pts.theta == 1)
            ub = np.full(n + 1, np.inf)
            np.minimum.at(ub, node[at_node], bmax[at_node])
            ubx[: n + 1] = ub / bs
        ubx[: n + 1][g.stop] = 0.0
        lbx[n + 1 + 2 * len(nlp.ilin) :] = 0.0  # peak copies
        return lbx, ubx

    def x0(self, nlp: _NLP, b_nodes: np.ndarray, bs: float, peak: float = 1.0) -> np.ndarray:
        g = self.grid
        b = np.maximum(np.asarray(b_nodes, float), 0.0)
        b[g.stop] = 0.0
        a = (np.diff(b) / (2 * g.h))[nlp.ilin]
        x = np.concatenate([b, a, a]) / bs
        if nlp.nx > x.size:
            x = np.concatenate([x, np.full(nlp.nx - x.size, peak)])
        return x

    # ------------------------------------------------------------ solving
    def solve(
        self,
        kind: str,
        dur: tuple[float, float] | None,
        b0: np.ndarray,
        bs: float,
        progress: Progress | None,
        phase: str,
        x_start: np.ndarray | None = None,
    ) -> _Solution:
        """Solve the NLP of ``kind`` from b0 (node values, 1/s^2), or from a previous solution's x."""
        nlp = _build_path_nlp(self.grid, kind, self.flags, dur is not None, self.tr.ipopt_options())
        p = self.params(nlp, kind, bs)
        lbg, ubg = self.bounds(nlp, dur)
        lbx, ubx = self.xbounds(nlp, bs)
        peak0 = float(np.max(np.abs(self.coef["g"]))) * 1.5 + 1e-3
        x0 = self.x0(nlp, b0, bs, peak0) if x_start is None or x_start.size != nlp.nx else x_start
        x0 = np.clip(x0, lbx, ubx)
        cb = nlp.callback
        cb.fn, cb.lbg, cb.ubg, cb.phase, cb.iter = progress, lbg, ubg, phase, 0
        t0 = time.perf_counter()
        try:
            out = nlp.solver(x0=x0, p=p, lbg=lbg, ubg=ubg, lbx=lbx, ubx=ubx)
        finally:
            cb.fn = None
        wall = time.perf_counter() - t0
        st = nlp.solver.stats()
        x = np.array(out["x"]).ravel()
        n, ilin = self.grid.n, nlp.ilin
        sched = None
        if np.all(np.isfinite(x)):
            try:
                aL, aR = np.zeros(n), np.zeros(n)  # derived from b except on linear-a intervals
                aL[ilin] = x[n + 1 : n + 1 + len(ilin)] * bs
                aR[ilin] = x[n + 1 + len(ilin) : n + 1 + 2 * len(ilin)] * bs
                sched = GridSchedule(self.path, self.grid, x[: n + 1] * bs, aL, aR)
                if not (math.isfinite(sched.duration) and sched.duration > 0):
                    sched = None
                elif dur is not None and dur[0] == dur[1]:
                    # A fixed duration, exactly: stretch by the ~1e-9 the solver leaves (b and a
                    # scale with the square of the stretch; the limits move by as little).
                    k = (sched.duration / dur[0]) ** 2
                    sched = GridSchedule(self.path, self.grid, x[: n + 1] * bs * k, aL * k, aR * k)
            except (ValueError, FloatingPointError):
                sched = None
        return _Solution(
            success=bool(st.get("success", False)),
            return_status=str(st.get("return_status", "unknown")),
            iterations=int(st.get("iter_count", cb.iter)),
            solve_s=float(st.get("t_wall_total", wall)),
            build_s=nlp.build_s,
            f=float(out["f"]),
            x=x,
            g=np.array(out["g"]).ravel(),
            lbg=lbg,
            ubg=ubg,
            nlp=nlp,
            schedule=sched,
            kind=kind,
        )

    # ------------------------------------------------------------ words
    def row_info(self, nlp: _NLP, row: int) -> tuple[str, int | None, int | None]:
        """(family, crank 1..3 or None, point index or None) of a constraint row."""
        for name, (s, cnt) in nlp.rows.items():
            if s <= row < s + cnt:
                j = row - s
                if name in _FAMILY_WORDS:
                    idx = nlp.row_points[name]
                    return name, j // len(idx) + 1, int(idx[j % len(idx)])
                if name == "b_mid":
                    mid = np.flatnonzero((self.pts.types == LINEAR) & (self.pts.theta == 0.5))
                    return name, None, int(mid[j])
                return name, None, None
        return "?", None, None

    def point_words(self, p: int, sched: GridSchedule | None) -> str:
        where = self.path.where(float(self.sig_p[p]))
        if sched is not None:
            return f"{where}, t = {self.point_time(sched, p):.4g} s"
        return where

    def point_time(self, sched: GridSchedule, p: int) -> float:
        i, th = int(self.pts.ip[p]), float(self.pts.theta[p])
        if th == 0:
            return float(sched.t_nodes[i])
        if th == 1:
            return float(sched.t_nodes[i + 1])
        if self.grid.types[i] == LINEAR:
            return float(sched.t_nodes[i] + sched._partial(np.array([i]), np.array([th]))[0])
        # Special intervals: invert their closed forms through a dense look-up.
        tt = np.linspace(sched.t_nodes[i], sched.t_nodes[i + 1], 401)
        sig = sched.state(tt)[0]
        return float(np.interp(self.sig_p[p], sig, tt))

    def failure_words(self, sol: _Solution, top: int = 3) -> list[str]:
        """The constraints most violated at the last iterate, in the user's terms."""
        viol = np.maximum(sol.lbg - sol.g, 0) + np.maximum(sol.g - sol.ubg, 0)
        scale = np.where(np.isfinite(sol.ubg) & (sol.ubg != 0), np.abs(sol.ubg), 1.0)
        scale = np.where(np.isfinite(sol.lbg) & (sol.lbg != 0) & ~np.isfinite(sol.ubg), np.abs(sol.lbg), scale)
        rel = viol / scale
        out, seen = [], set()
        for row in np.argsort(-rel):
            if rel[row] <= 1e-6 or len(out) >= top:
                break
            fam, k, p = self.row_info(sol.nlp, int(row))
            if fam in _FAMILY_WORDS and p is not None:
                words = f"{_FAMILY_WORDS[fam]} of crank {k} {self.path.where(float(self.sig_p[p]))}"
            elif fam == "duration":
                words = "duration"
            else:
                words = "path-parameter dynamics (b = sigma_dot^2 >= 0)"
            if words not in seen:
                seen.add(words)
                out.append(f"{words} (off by {100 * rel[row]:.3g} %)")
        return out

    def binding_words(self, sol: _Solution, sched: GridSchedule) -> list[str]:
        """Limits at their (tightened) bound on the grid, grouped into time spans."""
        nlp = sol.nlp
        out = []
        peak = float(np.max(np.abs(sol.g[slice(*_span(nlp.rows["torque"]))]))) if "torque" in nlp.rows else 1.0
        for name, (s, cnt) in nlp.rows.items():
            if name not in _LIMIT_KEYS and name not in ("peak_pos", "peak_neg"):
                continue
            g, lo, hi = sol.g[s : s + cnt], sol.lbg[s : s + cnt], sol.ubg[s : s + cnt]
            if name.startswith("peak"):
                act = np.abs(g - hi) <= 1e-6 * max(peak, 1e-9)
                key = "min_peak_torque"
            else:
                act = np.zeros(cnt, bool)
                for bound in (lo, hi):
                    fin = np.isfinite(bound)
                    act[fin] |= np.abs(g[fin] - bound[fin]) <= 1e-5 * np.abs(bound[fin]) + 1e-9
                key = _LIMIT_KEYS[name]
            pidx = nlp.row_points[name]
            P = len(pidx)
            for k in range(3):
                idx = pidx[np.flatnonzero(act[k * P : (k + 1) * P])]
                if idx.size == 0:
                    continue
                label = f"{_FAMILY_WORDS[name]} of crank {k + 1}"
                if name in ("torque_speed_neg", "peak_neg") and any(o.startswith(label) for o in out):
                    continue
                out.append(f"{label} ({key}) {self._spans(idx, sched)}")
        if "duration" in nlp.rows:
            s, _ = nlp.rows["duration"]
            if abs(sol.g[s] - sol.ubg[s]) <= 1e-6 * max(sol.ubg[s], 1e-9):
                fixed = sol.lbg[s] == sol.ubg[s]
                out.append(f"duration ({'duration_s' if fixed else 'max_duration_s'} = {sol.ubg[s]:.6g} s)")
        return out

    def _spans(self, idx: np.ndarray, sched: GridSchedule) -> str:
        """Active points as time spans; points up to 3 intervals apart belong to one span."""
        idx = np.sort(idx)
        ip = self.pts.ip[idx]
        runs = np.split(idx, np.flatnonzero(np.diff(ip) > 3) + 1)
        if len(runs) == 1 and ip[-1] - ip[0] <= 1:
            return self.point_words(int(runs[0][0]), sched)
        parts = []
        for r in runs[:4]:
            t0, t1 = self.point_time(sched, int(r[0])), self.point_time(sched, int(r[-1]))
            parts.append(f"{t0:.3g} s" if t1 - t0 < 1e-3 * sched.duration else f"{t0:.3g}-{t1:.3g} s")
        more = f" and {len(runs) - 4} more" if len(runs) > 4 else ""
        return "at the limit for t = " + ", ".join(parts) + more


# ====================================================================== checks before and after
_GEOMETRIC = ("crank_range", "stroke", "cone", "dk_margin", "cond")


def _static_evaluation(model: Model, alpha: np.ndarray, t: np.ndarray) -> Evaluation:
    z = np.zeros_like(alpha)
    return model.evaluate(Trajectory(t, alpha, z, z.copy()))


def check_geometry(model: Model, path: Path, limits: Limits, n: int = 2000) -> list[str]:
    """Check what no timing can change: reachability and the geometric limits along the path.

    Raises InputError naming the (1-based) waypoint, or the place between waypoints, where
    the crank angles have no real pose.

    Returns
    -------
    Sentences naming each geometric limit that the path breaks, and where.
    """
    table = "[motion]" if isinstance(path, MotionPath) else "[path]"
    for label, sigma in (("waypoints", path.waypoint_sigma), ("path", np.linspace(0.0, 1.0, n))):
        alpha = path.derivs(sigma)[0]
        words = [path.where(float(s)) for s in sigma]
        model.require_reachable(
            alpha, [w.removeprefix("at ") if label == "waypoints" else f"the path {w}" for w in words], table
        )
    sigma = np.union1d(np.linspace(0.0, 1.0, n), path.waypoint_sigma)
    alpha = path.derivs(sigma)[0]
    ev = _static_evaluation(model, alpha, sigma)
    out = []
    keys = {"stroke": "stroke_m", "cone": "cone_deg", "cond": "cond_max", "dk_margin": "dk_margin"}
    for c in violations([c for c in check(ev, limits) if c.name in _GEOMETRIC]):
        where = path.where(float(sigma[c.index]))
        unit = f" {c.unit}" if c.unit else ""
        if c.name == "dk_margin":
            out.append(f"{c.label} falls to {c.peak:.3g} {where}, below dk_margin = {c.limit:.3g}")
        elif c.name == "crank_range":
            key = "alpha_min_deg" if "(min)" in c.label else "alpha_max_deg"
            words = c.label.replace(" (min)", "").replace(" (max)", "")
            out.append(f"{words} is {c.peak:.4g}{unit} {where}, beyond {key} = {c.limit:.4g}{unit}")
        else:
            out.append(f"{c.label} is {c.peak:.4g}{unit} {where}, beyond {keys[c.name]} = {c.limit:.4g}{unit}")
    return out


def _static_words(model: Model, path: Path, limits: Limits) -> list[str]:
    """Static torque above the torque limits where the motion starts and ends at rest.

    (At an interior waypoint the cranks pass through rest while accelerating, so the
    static torque bounds nothing there; the maximum velocity curve check covers it.)
    """
    alpha = path.derivs(np.array([0.0, 1.0]))[0]
    z = np.zeros_like(alpha)
    g = np.abs(model.torques(alpha, z, z))
    out = []
    for key, bound in (("torque_Nm", limits.torque), ("stall_torque_Nm", limits.stall_torque)):
        if bound is None:
            continue
        for i, sigma in enumerate((0.0, 1.0)):
            cranks = [k + 1 for k in range(3) if g[i, k] > bound]
            if cranks:
                who = f"crank {cranks[0]}" if len(cranks) == 1 else "cranks " + ", ".join(map(str, cranks))
                worst = float(g[i, [k - 1 for k in cranks]].max())
                out.append(
                    f"limit {key} = {bound:.4g} N m is below the static torque {worst:.4g} N m of {who} "
                    + path.where(sigma)
                )
    return out


def _infeasible(reasons: list[str], kind: str, **kw: Any) -> TimingResult:
    shown = "; ".join(reasons[:3]) + (f"; and {len(reasons) - 3} more" if len(reasons) > 3 else "")
    return TimingResult(Status.INFEASIBLE, "infeasible: " + shown, kind, binding=list(reasons), **kw)


def _mvc_words(path: Path, coef: dict, sig: np.ndarray, limits: Limits, at_stop: np.ndarray) -> list[str]:
    """Points where no (a, b) meets the limits (b = 0 where the grid stops the path)."""
    bmax = max_feasible_b(coef, limits)
    bad = np.flatnonzero((bmax < 0) | (at_stop & ~_feasible(coef, limits, np.zeros(len(sig)))))
    if bad.size == 0:
        return []
    p = int(bad[0])
    g = coef["g"][p]
    k = int(np.argmax(np.abs(g)))
    return [
        f"no speed or acceleration keeps every torque within the limits {path.where(float(sig[p]))} "
        f"(static torque of crank {k + 1} is {abs(g[k]):.4g} N m there)"
    ]


def _dense(model: Model, sched: Schedule, limits: Limits, per_interval: int) -> tuple[Evaluation, list[LimitCheck]]:
    """Evaluate a timing on its dense check grid and check every limit there."""
    t, side = sched.dense_times(per_interval)
    ev = model.evaluate(sched.sample_sided(t, side))
    kw = {}
    if (limits.jerk is not None or limits.torque_rate is not None) and hasattr(sched, "state3"):
        jerk, rate = jerk_and_torque_rate(model, sched.path, sched, t, side)
        kw = {"jerk": jerk, "torque_rate": rate}
    return ev, check(ev, limits, **kw)


def _initial(problem: TimingProblem, label: str, sched: Schedule, per_interval: int) -> Initial:
    ev, checks = _dense(problem.model, sched, problem.limits, per_interval)
    return Initial(label, sched, ev, checks, problem.objective.value(ev))


def _base_schedule(path: Path) -> Schedule:
    """The paper's law on the path, duration 1 s: the motion itself, or the cubic blend from stop to stop."""
    if isinstance(path, LinearPath):  # the paper's cubic law, segment times in proportion to their lengths
        return LinearSchedule(path, path.waypoint_sigma, path.waypoint_sigma)
    if isinstance(path, MotionPath):
        return LinearSchedule(path, np.array([0.0, 1.0]), np.array([0.0, 1.0]))
    return BlendSchedule(path, np.array([0.0, 1.0]), np.array([0.0, 1.0]))  # a spline: 3 s^2 - 2 s^3 in sigma


def _stats(sol: _Solution, **extra: Any) -> dict:
    d = {
        "return_status": sol.return_status,
        "success": sol.success,
        "iterations": sol.iterations,
        "solve_s": sol.solve_s,
        "build_s": sol.build_s,
        "solver_objective": sol.f,
    }
    d.update(extra)
    return d


def _solve_path(pb: TimingProblem, tr: Transcription, progress: Progress | None) -> TimingResult:
    obj = pb.objective
    geo = check_geometry(pb.model, pb.path, pb.limits)
    run = _PathRun(pb, tr)
    reasons = geo + _static_words(pb.model, pb.path, pb.limits)
    if not reasons:
        reasons = _mvc_words(pb.path, run.coef, run.sig_p, pb.limits, run.pts.at_stop)
    if reasons:
        return _infeasible(reasons, obj.kind, stats={"grid_points": tr.grid_points})
    base = _base_schedule(pb.path)
    target = pb.duration or pb.max_duration
    label = "the paper's cubic timing" if not isinstance(pb.path, MotionPath) else "the given motion"
    if target is not None:
        init_sched = base.scaled(target)
    else:
        dmin = least_feasible_duration(pb.model, base, pb.limits)
        init_sched = base.scaled(dmin if dmin is not None else 1.0)
        if dmin is not None:
            label += " stretched to its least feasible duration"
    initial = _initial(pb, label, init_sched, tr.dense_per_interval)
    bs = 1.0 / init_sched.duration**2
    b_init = init_sched.b_of_sigma(run.grid.sigma)
    extra: dict[str, Any] = {"grid_points": run.grid.n}
    t_min = None
    main: _Solution | None = None
    if obj.kind == "min_time" or (target is not None and _timing_limits(pb.limits)):
        mt = run.solve("min_time", None, b_init, bs, progress, "least feasible duration")
        extra.update(min_time_solve_s=mt.solve_s, min_time_iterations=mt.iterations)
        if not mt.success or mt.schedule is None:
            return _failed(run, mt, pb, initial, extra)
        t_min = mt.schedule.duration
        if obj.kind == "min_time":
            main = mt
            if pb.max_duration is not None and t_min > pb.max_duration:
                return _too_short(pb, run, initial, extra, t_min, "max_duration_s", pb.max_duration)
        elif pb.duration is not None and pb.duration < t_min:
            return _too_short(pb, run, initial, extra, t_min, "duration_s", pb.duration)
        elif pb.max_duration is not None and pb.max_duration < t_min:
            return _too_short(pb, run, initial, extra, t_min, "max_duration_s", pb.max_duration)
    dur = None
    if main is None:
        if pb.duration is not None:
            dur = (pb.duration, pb.duration)
        elif pb.max_duration is not None:
            dur = (0.0, pb.max_duration)
        main = run.solve(obj.kind, dur, b_init, bs, progress, obj.kind)
        if not main.success and pb.duration is not None and t_min is not None:
            # Retry from the least-time solution stretched to the duration (it meets the duration exactly).
            stretched = mt.schedule.b * (t_min / pb.duration) ** 2
            main = run.solve(obj.kind, dur, stretched, bs, progress, obj.kind + " (retry)")
        if not main.success or main.schedule is None:
            return _failed(run, main, pb, initial, extra, t_min)
    main, ev, checks = _refine(run, main, dur, bs, progress)
    extra["tightened"] = {k: v for k, v in run.tight.items() if v != tr.tighten}
    return _finish_path(run, main, pb, initial, extra, t_min, ev, checks)


def _span(r: tuple[int, int]) -> tuple[int, int]:
    return r[0], r[0] + r[1]


_CHECK_FAMILIES = ("torque", "speed", "accel", "torque_speed", "jerk", "torque_rate")  # limits that timing moves


def _refine(run: _PathRun, sol: _Solution, dur, bs: float, progress: Progress | None, rounds: int = 3):
    """Dense-check a solution; where a limit is exceeded between grid points, tighten that
    limit on the grid by the excess found and solve again (at most ``rounds`` times).

    Returns the best solution with its dense evaluation and checks.
    """
    pb = run.pb
    ev, checks = _dense(pb.model, sol.schedule, pb.limits, run.tr.dense_per_interval)
    for r in range(rounds):
        over: dict[str, float] = {}
        for c in checks:
            if c.name in _CHECK_FAMILIES and c.margin_rel < 0:
                over[c.name] = max(over.get(c.name, 0.0), -c.margin_rel)
        if not over:
            break
        for fam, x in over.items():
            run.tight[fam] += 1.5 * x + run.tr.tighten
        new = run.solve(sol.kind, dur, sol.schedule.b, bs, progress, f"{sol.kind} (tightened {r + 1})", sol.x)
        if not new.success or new.schedule is None:
            break
        sol = new
        ev, checks = _dense(pb.model, sol.schedule, pb.limits, run.tr.dense_per_interval)
    return sol, ev, checks


def _too_short(pb, run, initial, extra, t_min, key, value) -> TimingResult:
    words = f"duration below the least feasible {t_min:.4g} s"
    return TimingResult(
        Status.INFEASIBLE,
        f"infeasible: [timing] {key} = {value:.6g} s is below the least feasible duration {t_min:.6g} s "
        f"under these limits (min_time on the same grid)",
        pb.objective.kind, binding=[words], stats=extra, initial=initial, min_duration=t_min,
    )  # fmt: skip


def _failed(run: _PathRun, sol: _Solution, pb, initial, extra, t_min=None) -> TimingResult:
    words = run.failure_words(sol)
    status = Status.INFEASIBLE if "Infeasible" in sol.return_status else Status.NOT_CONVERGED
    msg = (
        f"{'infeasible' if status is Status.INFEASIBLE else 'not converged'}: IPOPT stopped with "
        f"{sol.return_status} after {sol.iterations} iterations ({sol.kind})"
    )
    if words:
        msg += "; worst constraints at the last iterate: " + ", ".join(words)
    res = TimingResult(
        status, msg, pb.objective.kind, binding=words, stats=_stats(sol, **extra), initial=initial, min_duration=t_min
    )
    if sol.schedule is not None:
        try:
            res.evaluation, res.checks = _dense(pb.model, sol.schedule, pb.limits, run.tr.dense_per_interval)
            res.schedule = sol.schedule
            res.duration = sol.schedule.duration
            res.objective_value = pb.objective.value(res.evaluation)
        except InputError:
            pass
    return res


def _finish_path(run: _PathRun, sol: _Solution, pb: TimingProblem, initial, extra, t_min, ev, checks) -> TimingResult:
    sched = sol.schedule
    value = pb.objective.value(ev)
    binding = run.binding_words(sol, sched)
    bad = violations(checks)
    unit = {"min_time": "s", "min_torque_squared": "N^2 m^2 s", "min_peak_torque": "N m", "weighted": ""}[
        pb.objective.kind
    ]
    if bad:
        status = Status.LIMIT_VIOLATED
        msg = "not optimal: the solver converged but the dense check fails: " + "; ".join(
            describe_violation(c) for c in bad[:3]
        )
    else:
        status = Status.OPTIMAL
        msg = (
            f"optimal: {pb.objective.kind} = {value:.6g} {unit}".rstrip()
            + f", duration {sched.duration:.6g} s (IPOPT {sol.return_status}, {sol.iterations} iterations, "
            f"{sol.solve_s:.3g} s)"
        )
    sig = np.linspace(0.0, 1.0, 801)
    sig = np.union1d(sig, pb.path.waypoint_sigma)
    coef = path_coefficients(pb.model, pb.path, sig)
    phase = PhasePlane(
        sig, sched.b_of_sigma(sig), initial.schedule.b_of_sigma(sig) if initial else np.full_like(sig, np.nan),
        max_feasible_b(coef, pb.limits), pb.path.waypoint_sigma, _phase_note(pb.path),
    )  # fmt: skip
    return TimingResult(
        status, msg, pb.objective.kind, binding=binding, objective_value=value, duration=sched.duration,
        stats=_stats(sol, **extra), checks=checks, evaluation=ev, schedule=sched, initial=initial, phase=phase,
        min_duration=t_min,
    )  # fmt: skip


def _phase_note(path: Path) -> str:
    if isinstance(path, LinearPath):
        return (
            "sigma: smoothstep along each segment (cranks at rest at waypoints for any b; paper's timing: b constant)"
        )
    if isinstance(path, MotionPath):
        return "sigma = time of the given motion / its duration (that motion: b constant)"
    return "sigma: chord length along the spline (clamped: cranks at rest at the ends for any b)"


def solve(
    problem: TimingProblem | CubicTimesProblem,
    transcription: Transcription | None = None,
    progress: Progress | None = None,
) -> TimingResult:
    """Solve a timing problem.

    Parameters
    ----------
    problem : a ``TimingProblem`` (path retiming) or a ``CubicTimesProblem``.
    transcription : grid and solver settings (default ``Transcription()``).
    progress : called at every IPOPT iteration with a dict ``phase``, ``iter``,
        ``objective``, ``inf_pr`` (largest constraint violation).

    Returns
    -------
    TimingResult; a failure is a status with a message, never an exception. Raises
    InputError for malformed problems (e.g. an unreachable waypoint).
    """
    tr = transcription or Transcription()
    if isinstance(problem, CubicTimesProblem):
        return _solve_cubic(problem, tr, progress)
    return _solve_path(problem, tr, progress)


# ====================================================================== cubic segment times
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
        al, ad, add = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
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
        return Trajectory(t, al, ad, add)

    def dense_times(self, per_interval: int) -> tuple[np.ndarray, np.ndarray]:
        n = max(2001, 10 * per_interval * (len(self.w) - 1) * 20 + 1)
        base = np.linspace(0.0, self.duration, n)
        knots = np.unique(self.times.ravel())
        t = np.concatenate([base, knots, knots])
        side = np.concatenate([np.zeros(n), -np.ones(len(knots)), np.ones(len(knots))])
        order = np.lexsort((side, t))
        return t[order], side[order]


_CUBIC_CACHE: dict[tuple, _NLP] = {}
_PERCRANK_CACHE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _cubic_samples(w: np.ndarray, s: np.ndarray, model: Model) -> dict:
    """Per segment j and fraction s: g, d (tau = g + d / T_j^2), speed and acceleration numerators (x T)."""
    M = len(w) - 1
    j = np.repeat(np.arange(M), len(s))
    ss = np.tile(s, M)
    f, f1, f2 = (x[:, None] for x in _blend(ss))
    dw = w[j + 1] - w[j]
    al = w[j] + dw * f
    z = np.zeros_like(al)
    g = model.torques(al, z, z)
    d = model.torques(al, dw * f1, dw * f2) - g
    return {"g": g, "d": d, "v": dw * f1, "a": dw * f2, "seg": j, "alpha": al}


def _build_cubic_nlp(M: int, S: int, kind: str, flags: frozenset, duration_row: bool, ipopt: dict) -> _NLP:
    """Shared segment times: tau = g + d / T_j^2 at every sample, the samples' data as parameters."""
    flags = flags & {"speed", "accel", "torque_speed"}
    key = (M, S, kind, flags, duration_row, tuple(sorted(ipopt.items())))
    if key in _CUBIC_CACHE:
        return _CUBIC_CACHE[key]
    t0 = time.perf_counter()
    n = M * S
    T = ca.SX.sym("T", M)
    xs = [T]
    peak = kind == "min_peak_torque"
    if peak:
        xP = ca.SX.sym("peak")
        xs.append(xP)
    sel = [int(j) for j in np.repeat(np.arange(M), S)]
    Ts = ca.repmat(T[sel], 1, 3)
    par = {nm: ca.SX.sym(nm, n, 3) for nm in ("G", "D", "V", "A")}
    ratio = ca.SX.sym("ratio")
    plist = [ratio] + [ca.vec(par[nm]) for nm in ("G", "D", "V", "A")]
    tau = par["G"] + par["D"] / Ts**2
    rows: dict[str, tuple[int, int]] = {}
    g_list: list[ca.SX] = []

    def add(name: str, expr: ca.SX) -> None:
        start = sum(int(e.numel()) for e in g_list)
        g_list.append(ca.vec(expr))
        rows[name] = (start, int(expr.numel()))

    add("torque", tau)
    if "speed" in flags:
        add("speed", par["V"] / Ts)
    if "accel" in flags:
        add("accel", par["A"] / Ts**2)
    if "torque_speed" in flags:
        spd = ratio * ca.fabs(par["V"]) / Ts
        add("torque_speed_pos", tau + spd)
        add("torque_speed_neg", -tau + spd)
    if peak:
        add("peak_pos", tau - xP)
        add("peak_neg", -tau - xP)
    total = ca.sum1(T)
    if duration_row:
        add("duration", total)
    if kind == "min_time":
        f = total
    elif peak:
        f = xP
    else:
        nq = 8
        s, wq = _gauss01(nq)
        Gq, Dq = ca.SX.sym("Gq", M * nq, 3), ca.SX.sym("Dq", M * nq, 3)
        wts = ca.SX.sym("w", 2)
        plist += [ca.vec(Gq), ca.vec(Dq), wts]
        selq = [int(j) for j in np.repeat(np.arange(M), nq)]
        Tq = T[selq]
        tq = Gq + Dq / ca.repmat(Tq, 1, 3) ** 2
        E = ca.sum1(ca.DM(np.tile(wq, M)) * Tq * ca.sum2(tq**2))
        f = E if kind == "min_torque_squared" else wts[0] * total + wts[1] * E
    x, g, p = ca.vertcat(*xs), ca.vertcat(*g_list), ca.vertcat(*plist)
    cb = _ProgressCallback(f"cubic_progress_{len(_CUBIC_CACHE)}", x.numel(), g.numel(), p.numel())
    opts = {"ipopt": dict(ipopt), "print_time": False, "iteration_callback": cb, "show_eval_warnings": False}
    solver = ca.nlpsol("cubic_times", "ipopt", {"x": x, "f": f, "g": g, "p": p}, opts)
    nlp = _NLP(solver, cb, time.perf_counter() - t0, rows, int(x.numel()), int(g.numel()), int(p.numel()))
    _CUBIC_CACHE[key] = nlp
    return nlp


def _build_percrank_nlp(
    model: Model, K: int, order: tuple, S: int, kind: str, flags: frozenset, duration_row: bool, ipopt: dict
) -> _NLP:
    """Per-crank segment times, for one order of the cranks' interior waypoint times.

    Between two consecutive events (waypoint times of any crank, in ``order``) every crank is
    in a known segment of its cubic law, so the S samples of each sub-interval, at fixed
    fractions of it, are smooth in the variables and exact (both sides of every waypoint
    included); the order is kept by the rows ``order`` (gaps >= 0).
    """
    flags = flags & {"speed", "accel", "torque_speed"}
    cache = _PERCRANK_CACHE.setdefault(model, {})
    key = (K, order, S, kind, flags, duration_row, tuple(sorted(ipopt.items())))
    if key in cache:
        return cache[key]
    t0 = time.perf_counter()
    M = K - 1
    T = ca.MX.sym("T", M, 3)
    W = ca.MX.sym("W", K, 3)
    ratio = ca.MX.sym("ratio")
    wts = ca.MX.sym("w", 2)
    xs = [ca.vec(T)]
    peak = kind == "min_peak_torque"
    if peak:
        xP = ca.MX.sym("peak")
        xs.append(xP)
    starts = [ca.vertcat(0, ca.cumsum(T[:, k])) for k in range(3)]  # waypoint times of each crank
    total = starts[0][M]
    # Events: interior waypoints (j integer) and segment midpoints (j + 0.5, where the speed peaks).
    events = [starts[k][int(j)] if j == int(j) else starts[k][int(j)] + T[int(j), k] / 2 for k, j in order]
    edges = [ca.MX(0)] + events + [total]
    seg = [0, 0, 0]
    s_c = np.linspace(0.0, 1.0, S)
    s_q, w_q = _gauss01(6)
    cols: dict[str, list] = {"A": [], "AD": [], "ADD": [], "Aq": [], "ADq": [], "ADDq": []}
    lengths = []
    for ell in range(len(edges) - 1):
        if ell > 0 and order[ell - 1][1] == int(order[ell - 1][1]):
            seg[order[ell - 1][0]] += 1
        e0, e1 = edges[ell], edges[ell + 1]
        lengths.append(e1 - e0)
        for frac, tag in ((s_c, ""), (s_q, "q")):
            t = e0 + (e1 - e0) * ca.DM(frac).T  # (1, n)
            rows_ = ([], [], [])
            for k in range(3):
                j = seg[k]
                Tj = T[j, k]
                sk = (t - starts[k][j]) / Tj
                dw = W[j + 1, k] - W[j, k]
                rows_[0].append(W[j, k] + dw * (3 * sk**2 - 2 * sk**3))
                rows_[1].append(dw * (6 * sk - 6 * sk**2) / Tj)
                rows_[2].append(dw * (6 - 12 * sk) / Tj**2)
            for name, r in zip(("A", "AD", "ADD"), rows_, strict=True):
                cols[name + tag].append(ca.vertcat(*r))
    L = len(lengths)
    A, AD, ADD = (ca.horzcat(*cols[n]) for n in ("A", "AD", "ADD"))
    tau = model.tau_fun.map(L * S, "serial")(A, AD, ADD)  # (3, L S)
    rows: dict[str, tuple[int, int]] = {}
    g_list: list[ca.MX] = []

    def add(name: str, expr: ca.MX) -> None:
        start_ = sum(int(e.numel()) for e in g_list)
        g_list.append(ca.vec(expr.T))
        rows[name] = (start_, int(expr.numel()))

    add("torque", tau)
    if "speed" in flags:
        add("speed", AD)
    if "accel" in flags:
        add("accel", ADD)
    if "torque_speed" in flags:
        spd = ratio * ca.fabs(AD)
        add("torque_speed_pos", tau + spd)
        add("torque_speed_neg", -tau + spd)
    if peak:
        add("peak_pos", tau - xP)
        add("peak_neg", -tau - xP)
    add("sum", ca.vertcat(ca.sum1(T[:, 1]) - total, ca.sum1(T[:, 2]) - total))
    if len(events) > 1:
        add("order", ca.vertcat(*[events[i + 1] - events[i] for i in range(len(events) - 1)]))
    if duration_row:
        add("duration", total)
    if kind == "min_time":
        f = total
    elif peak:
        f = xP
    else:
        Aq, ADq, ADDq = (ca.horzcat(*cols[n]) for n in ("Aq", "ADq", "ADDq"))
        tq = model.tau_fun.map(L * len(s_q), "serial")(Aq, ADq, ADDq)
        wq = ca.repmat(ca.DM(w_q).T, 1, L) * ca.horzcat(*[lengths[ell] for ell in range(L) for _ in s_q])
        E = ca.sum2(wq * ca.sum1(tq**2))
        f = E if kind == "min_torque_squared" else wts[0] * total + wts[1] * E
    x, g, p = ca.vertcat(*xs), ca.vertcat(*g_list), ca.vertcat(ca.vec(W), ratio, wts)
    cb = _ProgressCallback(f"percrank_progress_{len(cache)}", x.numel(), g.numel(), p.numel())
    # Few variables, an expensive exact Hessian (second derivatives of the model at every sample):
    # a quasi-Newton Hessian is much cheaper here.
    ipopt = {**dict(ipopt), "hessian_approximation": "limited-memory"}
    opts = {"ipopt": ipopt, "print_time": False, "iteration_callback": cb, "show_eval_warnings": False}
    solver = ca.nlpsol("cubic_times_per_crank", "ipopt", {"x": x, "f": f, "g": g, "p": p}, opts)
    nlp = _NLP(solver, cb, time.perf_counter() - t0, rows, int(x.numel()), int(g.numel()), int(p.numel()))
    cache[key] = nlp
    return nlp


def _snap_ties(times: np.ndarray, rel: float = 1e-7) -> np.ndarray:
    """Waypoint times (K, 3) with near-ties across cranks made exact ties and the end made common.

    The optimum often has two cranks reach waypoints together; the solver returns them a
    few nanoseconds apart, and that sliver would show as a torque blip in the dense check.
    """
    t = times.copy()
    t[-1] = np.mean(t[-1])
    tol = rel * max(float(t[-1, 0]), 1e-9)
    inner = t[1:-1].ravel()
    order = np.argsort(inner)
    vals = inner[order]
    groups = np.split(np.arange(len(vals)), np.flatnonzero(np.diff(vals) > tol) + 1) if len(vals) else []
    for grp in groups:
        inner[order[grp]] = vals[grp].mean()
    t[1:-1] = inner.reshape(t[1:-1].shape)
    return t


def _event_order(T: np.ndarray) -> tuple:
    """Order of the cranks' events for segment durations T (M, 3): ((crank, j), ...) with j an interior
    waypoint index, or j + 0.5 for the midpoint of segment j.
    """
    M = T.shape[0]
    start = np.vstack([np.zeros((1, 3)), np.cumsum(T, axis=0)])
    ev = [(start[j, k], k, float(j)) for k in range(3) for j in range(1, M)]
    ev += [(start[j, k] + T[j, k] / 2, k, j + 0.5) for k in range(3) for j in range(M)]
    return tuple((k, j) for _, k, j in sorted(ev))


class _CubicRun:
    """One cubic-times problem: sample data computed once, NLPs from the caches."""

    def __init__(self, pb: CubicTimesProblem, tr: Transcription) -> None:
        self.pb, self.tr = pb, tr
        self.w = np.asarray(pb.waypoints, float)
        self.M = len(self.w) - 1
        self.S = tr.samples_per_segment
        self.path = LinearPath(self.w, where="[motion]")
        self.flags = _flags(pb.limits)
        self.tight = dict.fromkeys(("torque", "speed", "accel", "torque_speed"), tr.tighten)
        if not pb.per_crank:
            # The samples include s = 0.5, where a segment's speed peaks.
            self.smp = _cubic_samples(self.w, np.union1d(np.linspace(0.0, 1.0, self.S), [0.5]), pb.model)
            self.per_seg = len(self.smp["g"]) // self.M
            self.eq = _cubic_samples(self.w, _gauss01(8)[0], pb.model)

    def schedule(self, T: np.ndarray) -> Schedule:
        if self.pb.per_crank:
            times = np.vstack([np.zeros((1, 3)), np.cumsum(T.reshape(self.M, 3, order="F"), axis=0)])
            return PerCrankSchedule(self.w, _snap_ties(times))
        return LinearSchedule(self.path, self.path.waypoint_sigma, np.concatenate([[0.0], np.cumsum(T)]))

    def solve(self, kind: str, dur, T0: np.ndarray, progress: Progress | None, phase: str) -> _Solution:
        """Solve for segment times from T0 ((M,) shared, or (M,) / (3 M,) per crank)."""
        if not self.pb.per_crank:
            return self._solve_once(kind, dur, T0, None, progress, phase)
        T = np.asarray(T0, float).ravel()
        T = np.tile(T, 3) if T.size == self.M else T
        order = _event_order(T.reshape(self.M, 3, order="F"))
        best, seen = None, {order}
        for _ in range(2 * len(order) + 1):
            sol = self._solve_once(kind, dur, T, order, progress, phase)
            if sol.success and (best is None or sol.f < best.f - 1e-12 * max(1.0, abs(best.f))):
                best = sol
            if not sol.success or "order" not in sol.nlp.rows:
                break
            # Swap events pressed together by an active order row (negative multiplier: it pushes back).
            s0, cnt = sol.nlp.rows["order"]
            lam = sol.lam_g[s0 : s0 + cnt]
            gap = sol.g[s0 : s0 + cnt]
            push = np.flatnonzero((gap <= 1e-7 * max(sol.x[: self.M].sum(), 1e-9)) & (lam < -1e-9))
            if push.size == 0:
                break
            new = list(order)
            i = int(push[0])
            new[i], new[i + 1] = new[i + 1], new[i]
            if tuple(new) in seen:  # ties pushing both ways: the tie itself is optimal
                break
            order, T = tuple(new), sol.x[: 3 * self.M]
            seen.add(order)
        return best if best is not None else sol

    def _solve_once(self, kind: str, dur, T0: np.ndarray, order, progress: Progress | None, phase: str) -> _Solution:
        pb, lim, ob = self.pb, self.pb.limits, self.pb.objective
        ipopt = self.tr.ipopt_options()
        ratio = lim.stall_torque / lim.no_load_speed if lim.stall_torque is not None else 1.0
        if pb.per_crank:
            S = max(5, self.S // 2) | 1  # per sub-interval: there are about 6 of them per segment
            nlp = _build_percrank_nlp(pb.model, self.M + 1, order, S, kind, self.flags, dur is not None, ipopt)
            p = np.concatenate([self.w.ravel(order="F"), [ratio, ob.weight_time, ob.weight_torque]])
        else:
            nlp = _build_cubic_nlp(self.M, self.per_seg, kind, self.flags, dur is not None, ipopt)
            p = [[ratio]] + [self.smp[k].ravel(order="F") for k in ("g", "d", "v", "a")]
            if kind in ("min_torque_squared", "weighted"):
                p += [self.eq["g"].ravel(order="F"), self.eq["d"].ravel(order="F"), [ob.weight_time, ob.weight_torque]]
            p = np.concatenate([np.asarray(x, float).ravel() for x in p])
        lbg, ubg = np.full(nlp.ng, -np.inf), np.full(nlp.ng, np.inf)

        def put(name: str, lo: float, hi: float) -> None:
            if name in nlp.rows:
                s, n = nlp.rows[name]
                lbg[s : s + n], ubg[s : s + n] = lo, hi

        tg = self.tight
        if lim.torque is not None:
            put("torque", -lim.torque * (1 - tg["torque"]), lim.torque * (1 - tg["torque"]))
        if lim.speed is not None:
            put("speed", -lim.speed * (1 - tg["speed"]), lim.speed * (1 - tg["speed"]))
        if lim.accel is not None:
            put("accel", -lim.accel * (1 - tg["accel"]), lim.accel * (1 - tg["accel"]))
        if lim.stall_torque is not None:
            for nm in ("torque_speed_pos", "torque_speed_neg"):
                put(nm, -np.inf, lim.stall_torque * (1 - tg["torque_speed"]))
        put("peak_pos", -np.inf, 0.0)
        put("peak_neg", -np.inf, 0.0)
        put("sum", 0.0, 0.0)
        put("order", 0.0, np.inf)
        if dur is not None:
            put("duration", *dur)
        nT = self.M * (3 if pb.per_crank else 1)
        lbx, ubx = np.full(nlp.nx, 1e-3), np.full(nlp.nx, np.inf)
        if pb.segment_bounds is not None:
            b = np.asarray(pb.segment_bounds, float)
            reps = 3 if pb.per_crank else 1
            lbx[:nT], ubx[:nT] = np.tile(b[:, 0], reps), np.tile(b[:, 1], reps)
        if nlp.nx > nT:
            lbx[nT:], ubx[nT:] = 0.0, np.inf
        x0 = np.full(nlp.nx, 1.5 * self._static_peak() + 1e-3)  # the peak variable, if any, after the times
        x0[:nT] = np.tile(T0, nT // len(T0))
        x0 = np.clip(x0, lbx, ubx)
        cb = nlp.callback
        cb.fn, cb.lbg, cb.ubg, cb.phase, cb.iter = progress, lbg, ubg, phase, 0
        t0 = time.perf_counter()
        try:
            out = nlp.solver(x0=x0, p=p, lbg=lbg, ubg=ubg, lbx=lbx, ubx=ubx)
        finally:
            cb.fn = None
        st = nlp.solver.stats()
        x = np.array(out["x"]).ravel()
        T = x[:nT]
        if dur is not None and dur[0] == dur[1] and np.all(np.isfinite(T)):  # a fixed duration, exactly
            T = T * (dur[0] / (T[: self.M].sum()))
        sched = self.schedule(T) if np.all(np.isfinite(T)) and np.all(T > 0) else None
        return _Solution(
            bool(st.get("success", False)), str(st.get("return_status", "unknown")), int(st.get("iter_count", cb.iter)),
            float(st.get("t_wall_total", time.perf_counter() - t0)), nlp.build_s, float(out["f"]), x,
            np.array(out["g"]).ravel(), lbg, ubg, nlp, sched, kind, np.array(out["lam_g"]).ravel(),
        )  # fmt: skip

    def _static_peak(self) -> float:
        z = np.zeros_like(self.w)
        return float(np.max(np.abs(self.pb.model.torques(self.w, z, z))))

    def failure_words(self, sol: _Solution, top: int = 3) -> list[str]:
        viol = np.maximum(sol.lbg - sol.g, 0) + np.maximum(sol.g - sol.ubg, 0)
        bound = np.where(np.isfinite(sol.ubg), np.abs(sol.ubg), np.abs(sol.lbg))
        rel = viol / np.where(bound > 0, bound, 1.0)
        out = []
        for row in np.argsort(-rel)[:top]:
            if rel[row] <= 1e-6:
                break
            name = next(n for n, (s, c) in sol.nlp.rows.items() if s <= row < s + c)
            s, c = sol.nlp.rows[name]
            j = row - s
            if name in _FAMILY_WORDS:
                n_per = c // 3
                k, q = j // n_per + 1, j % n_per
                where = (
                    f"in segment {q // self.per_seg + 1}" if not self.pb.per_crank else f"at sample {q + 1} of {n_per}"
                )
                out.append(f"{_FAMILY_WORDS[name]} of crank {k} {where} (off by {100 * rel[row]:.3g} %)")
            else:
                out.append(f"{name} (off by {100 * rel[row]:.3g} %)")
        return out

    def binding_words(self, sol: _Solution) -> list[str]:
        out = []
        for name, (s, c) in sol.nlp.rows.items():
            if name not in _LIMIT_KEYS:
                continue
            g, lo, hi = sol.g[s : s + c], sol.lbg[s : s + c], sol.ubg[s : s + c]
            act = np.zeros(c, bool)
            for bound in (lo, hi):
                fin = np.isfinite(bound)
                act[fin] |= np.abs(g[fin] - bound[fin]) <= 1e-5 * np.abs(bound[fin]) + 1e-9
            n_per = c // 3
            for k in range(3):
                idx = np.flatnonzero(act[k * n_per : (k + 1) * n_per])
                if idx.size:
                    label = f"{_FAMILY_WORDS[name]} of crank {k + 1} ({_LIMIT_KEYS[name]})"
                    if label in out:
                        continue
                    if self.pb.per_crank:
                        out.append(label)
                    else:
                        segs = sorted({int(q) // self.per_seg + 1 for q in idx})
                        out.append(f"{label} in segment{'s' if len(segs) > 1 else ''} {', '.join(map(str, segs))}")
        if "duration" in sol.nlp.rows:
            s, _ = sol.nlp.rows["duration"]
            if abs(sol.g[s] - sol.ubg[s]) <= 1e-6 * max(sol.ubg[s], 1e-9):
                fixed = sol.lbg[s] == sol.ubg[s]
                out.append(f"duration ({'duration_s' if fixed else 'max_duration_s'} = {sol.ubg[s]:.6g} s)")
        return out


def _solve_cubic(pb: CubicTimesProblem, tr: Transcription, progress: Progress | None) -> TimingResult:
    obj, lim = pb.objective, pb.limits
    run = _CubicRun(pb, tr)
    path = run.path
    if pb.per_crank:  # the crank-space path depends on the times: check the waypoints here, the rest densely
        pb.model.require_reachable(run.w, [f"waypoint {i + 1}" for i in range(len(run.w))])
        geo = [
            s for s in check_geometry(pb.model, LinearPath(run.w, "[motion]"), lim) if "at waypoint" in s
        ]  # fmt: skip
    else:
        geo = check_geometry(pb.model, path, lim)
    reasons = geo + _static_words(pb.model, path, lim)
    if reasons:
        return _infeasible(reasons, obj.kind)
    M = run.M
    base = run.schedule(np.full(M * (3 if pb.per_crank else 1), 1.0 / M))
    target = pb.duration or pb.max_duration
    label = "the paper's cubic timing (equal segment times)"
    if target is not None:
        T0 = np.full(M, target / M)
    else:
        dmin = least_feasible_duration(pb.model, base, lim)
        T0 = np.full(M, (dmin if dmin is not None else 1.0) / M)
        if dmin is not None:
            label += " stretched to its least feasible duration"
    init_sched = run.schedule(np.tile(T0, 3) if pb.per_crank else T0)
    ev0, ch0 = _dense(pb.model, init_sched, lim, tr.dense_per_interval)
    initial = Initial(label, init_sched, ev0, ch0, obj.value(ev0))
    extra: dict[str, Any] = {"segments": M, "per_crank": pb.per_crank, "samples_per_segment": run.S}
    t_min, main, dur = None, None, None
    if obj.kind == "min_time" or (target is not None and _timing_limits(lim)):
        mt = run.solve("min_time", None, T0, progress, "least feasible duration")
        extra.update(min_time_solve_s=mt.solve_s, min_time_iterations=mt.iterations)
        if not mt.success or mt.schedule is None:
            return _cubic_failed(run, mt, initial, extra)
        t_min = mt.schedule.duration
        key, value = ("duration_s", pb.duration) if pb.duration is not None else ("max_duration_s", pb.max_duration)
        if obj.kind == "min_time":
            main = mt
            if pb.max_duration is not None and t_min > pb.max_duration:
                return _too_short_cubic(pb, initial, extra, t_min, key, value)
        elif value is not None and value < t_min:
            return _too_short_cubic(pb, initial, extra, t_min, key, value)
    if main is None:
        if pb.duration is not None:
            dur = (pb.duration, pb.duration)
        elif pb.max_duration is not None:
            dur = (0.0, pb.max_duration)
        main = run.solve(obj.kind, dur, T0, progress, obj.kind)
        if not main.success or main.schedule is None:
            return _cubic_failed(run, main, initial, extra, t_min)
    ev, checks = _dense(pb.model, main.schedule, lim, tr.dense_per_interval)
    for r in range(3):  # tighten where the dense check finds an excess between samples
        over = {}
        for c in checks:
            if c.name in run.tight and c.margin_rel < 0:
                over[c.name] = max(over.get(c.name, 0.0), -c.margin_rel)
        if not over:
            break
        for fam, x in over.items():
            run.tight[fam] += 1.5 * x + tr.tighten
        new = run.solve(main.kind, dur, main.x[: M * (3 if pb.per_crank else 1)], progress, f"tightened {r + 1}")
        if not new.success or new.schedule is None:
            break
        main = new
        ev, checks = _dense(pb.model, main.schedule, lim, tr.dense_per_interval)
    value = obj.value(ev)
    bad = violations(checks)
    if bad:
        status = Status.LIMIT_VIOLATED
        msg = "not optimal: the solver converged but the dense check fails: " + "; ".join(
            describe_violation(c) for c in bad[:3]
        )
    else:
        status = Status.OPTIMAL
        msg = (
            f"optimal: {obj.kind} = {value:.6g}, duration {main.schedule.duration:.6g} s "
            f"(IPOPT {main.return_status}, {main.iterations} iterations, {main.solve_s:.3g} s)"
        )
    phase = None
    if not pb.per_crank:
        sig = np.union1d(np.linspace(0.0, 1.0, 801), path.waypoint_sigma)
        coef = path_coefficients(pb.model, path, sig)
        phase = PhasePlane(
            sig, main.schedule.b_of_sigma(sig), init_sched.b_of_sigma(sig), max_feasible_b(coef, lim),
            path.waypoint_sigma, _phase_note(path),
        )  # fmt: skip
    times = main.x[: M * (3 if pb.per_crank else 1)]
    extra["segment_times_s"] = times.reshape(M, 3, order="F").tolist() if pb.per_crank else times.tolist()
    extra["tightened"] = {k: v for k, v in run.tight.items() if v != tr.tighten}
    return TimingResult(
        status, msg, obj.kind, binding=run.binding_words(main), objective_value=value,
        duration=main.schedule.duration, stats=_stats(main, **extra), checks=checks, evaluation=ev,
        schedule=main.schedule, initial=initial, phase=phase, min_duration=t_min,
    )  # fmt: skip


def _too_short_cubic(pb, initial, extra, t_min, key, value) -> TimingResult:
    return TimingResult(
        Status.INFEASIBLE,
        f"infeasible: [timing] {key} = {value:.6g} s is below the least feasible duration {t_min:.6g} s "
        "of the cubic law under these limits",
        pb.objective.kind, binding=[f"duration below the least feasible {t_min:.4g} s"], stats=extra,
        initial=initial, min_duration=t_min,
    )  # fmt: skip


def _cubic_failed(run: _CubicRun, sol: _Solution, initial, extra, t_min=None) -> TimingResult:
    words = run.failure_words(sol)
    status = Status.INFEASIBLE if "Infeasible" in sol.return_status else Status.NOT_CONVERGED
    msg = (
        f"{'infeasible' if status is Status.INFEASIBLE else 'not converged'}: IPOPT stopped with "
        f"{sol.return_status} after {sol.iterations} iterations ({sol.kind})"
    )
    if words:
        msg += "; worst constraints at the last iterate: " + ", ".join(words)
    res = TimingResult(
        status, msg, run.pb.objective.kind, binding=words, stats=_stats(sol, **extra), initial=initial,
        min_duration=t_min,
    )  # fmt: skip
    if sol.schedule is not None:
        try:
            res.evaluation, res.checks = _dense(run.pb.model, sol.schedule, run.pb.limits, run.tr.dense_per_interval)
            res.schedule, res.duration = sol.schedule, sol.schedule.duration
            res.objective_value = run.pb.objective.value(res.evaluation)
        except InputError:
            pass
    return res


# ====================================================================== problem files
PATH_KEYS = ("waypoints_deg", "shape", "file")
OBJECTIVE_KEYS = ("kind", "weight_time", "weight_torque")
TIMING_KEYS = ("duration_s", "max_duration_s", "grid_points", "zero_end_accel", "samples_per_segment")
SOLVER_KEYS = ("max_iter", "tol", "ipopt")


def from_problem(problem: Any, model: Model | None = None) -> tuple[TimingProblem | CubicTimesProblem, Transcription]:
    """The timing problem and transcription of a parsed problem file.

    Tables read (see the module docstring for every key): ``[path]`` (or the geometry of
    ``[motion]``; ``[motion] times_s = "optimise"`` makes a ``CubicTimesProblem``),
    ``[objective]``, ``[timing]``, ``[solver]``, ``[limits]``.

    Parameters
    ----------
    problem : a ``problem_file.Problem``.
    model : a model to reuse (default: built from the problem's robot, payload and load).

    Returns
    -------
    (problem, transcription). Raises InputError naming file, line and key.
    """
    from capaman_opt.io.problem_file import read_crank_csv

    ob = problem.section("objective")
    for key in ("duration_s", "max_duration_s", "grid_points"):
        if key in ob:
            raise ob.error(key, "belongs in [timing] (with duration_s, max_duration_s, grid_points, zero_end_accel)")
    ob.expect(OBJECTIVE_KEYS)
    kind = ob.string("kind", choices=OBJECTIVES)
    if kind != "weighted":
        for key in ("weight_time", "weight_torque"):
            if key in ob:
                raise ob.error(key, "applies to kind = 'weighted' only")
    wt = ob.number("weight_time", 1.0, nonnegative=True)
    wq = ob.number("weight_torque", 1.0, nonnegative=True)
    ob.finish()
    tm = problem.section("timing")
    tm.expect(TIMING_KEYS)
    duration = tm.number("duration_s", None, positive=True)
    max_duration = tm.number("max_duration_s", None, positive=True)
    if duration is not None and max_duration is not None:
        raise tm.error("max_duration_s", "give duration_s (fixed) or max_duration_s (bound), not both")
    grid_points = tm.number("grid_points", 200, integer=True, lo=8)
    zero_end_accel = tm.boolean("zero_end_accel", False)
    sps = tm.number("samples_per_segment", 21, integer=True, lo=5)
    tm.finish()
    sv = problem.section("solver")
    sv.expect(SOLVER_KEYS)
    max_iter = sv.number("max_iter", 3000, integer=True, lo=1)
    tol = sv.number("tol", 1e-8, positive=True)
    ipopt = sv.raw("ipopt", {})
    if not isinstance(ipopt, dict) or not all(
        isinstance(k, str) and isinstance(v, (int, float, str)) and not isinstance(v, bool) for k, v in ipopt.items()
    ):
        raise sv.error("ipopt", "expected a table of IPOPT options (name = number or string)")
    sv.finish()
    tr = Transcription(
        grid_points=grid_points, samples_per_segment=sps, max_iter=max_iter, tol=tol, ipopt=tuple(ipopt.items())
    )
    limits = problem.limits or Limits()
    if model is None:
        model = Model(problem.robot, problem.payload, problem.load)
    try:
        obj = Objective(kind, wt, wq)
        common = {
            "limits": limits,
            "objective": obj,
            "duration": duration,
            "max_duration": max_duration,
            "model": model,
        }
        if problem.has("path"):
            if problem.motion is not None:
                raise InputError(
                    f"{problem.source.label}: give [path] or [motion], not both: which geometry to retime?"
                )
            sec = problem.section("path")
            sec.expect(PATH_KEYS)
            if "file" in sec:
                for key in ("waypoints_deg", "shape"):
                    if key in sec:
                        raise sec.error(key, "give file (a crank table) or waypoints_deg, not both")
                rel = sec.string("file")
                base = problem.path.parent if problem.path else None
                fpath = (base / rel) if base is not None and not rel.startswith("/") else rel
                t, alpha = read_crank_csv(fpath)
                path = MotionPath(Table(t, alpha * DEG, source=str(fpath)))
            else:
                shape = sec.string("shape", "linear", choices=("linear", "spline"))
                w = sec.array("waypoints_deg", shape=(None, 3))
                if w.shape[0] < 2:
                    raise sec.error("waypoints_deg", "expected at least two waypoints")
                path = (LinearPath if shape == "linear" else SplinePath)(w * DEG)
            sec.finish()
            return TimingProblem(path, zero_end_accel=zero_end_accel, **common), tr
        if problem.motion is None:
            raise InputError(
                f"{problem.source.label}: [path]: missing: give [path] waypoints_deg (or a [motion] whose geometry "
                "to retime)"
            )
        opts = problem.motion_options
        if opts.get("optimise_times"):
            if not isinstance(problem.motion, Cubic):
                raise InputError('[motion] times_s = "optimise" needs law = "cubic"')
            if zero_end_accel:
                raise InputError(
                    "[timing] zero_end_accel: the cubic law starts with a jump of acceleration; use [path]"
                )
            return (
                CubicTimesProblem(
                    problem.motion.waypoints, per_crank=bool(opts.get("per_crank", False)),
                    segment_bounds=opts.get("segment_bounds_s"), **common,
                ),
                tr,
            )  # fmt: skip
        return TimingProblem(MotionPath(problem.motion), zero_end_accel=zero_end_accel, **common), tr
    except InputError as e:
        msg = str(e)
        if msg.startswith(str(problem.source.label)):
            raise
        # Point at the table the message names, so the user finds the line.
        for table in ("timing", "objective", "limits", "motion", "path"):
            if msg.startswith(f"[{table}]"):
                rest = msg.removeprefix(f"[{table}] ")
                key = rest.split(":")[0].split(" ")[0]
                text = rest.removeprefix(f"{key}: ") if rest.startswith(f"{key}: ") else rest
                line = problem.source.line_of(table, key)
                where = f"{problem.source.label}:{line}" if line else problem.source.label
                text = text if text is rest else f"{key}: {text}"
                raise InputError(f"{where}: [{table}] {text}") from None
        raise InputError(f"{problem.source.label}: {msg}") from None
