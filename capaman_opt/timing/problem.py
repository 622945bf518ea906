"""What a timing problem is and what its solve returns: problems, objective, transcription, result."""

from __future__ import annotations

import enum
import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from capaman_opt.errors import InputError
from capaman_opt.limits import LimitCheck, Limits, checked_summary, limits_report
from capaman_opt.model.model import Evaluation, Model
from capaman_opt.motion import Trajectory
from capaman_opt.nlp import ipopt_options

if TYPE_CHECKING:
    from capaman_opt.timing.paths import CrankPath
    from capaman_opt.timing.schedules import Schedule

OBJECTIVES = ("min_time", "min_torque_squared", "min_peak_torque", "weighted")
OBJECTIVE_UNITS = {"min_time": "s", "min_torque_squared": "N^2 m^2 s", "min_peak_torque": "N m", "weighted": ""}
# The limits that a timing moves (the others depend on the geometry only).
TIMING_LIMITS = ("torque", "speed", "accel", "stall_torque", "jerk", "torque_rate")
MIN_TIME_SOLVERS = ("auto", "pass", "ipopt")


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
            raise InputError(f"{self.kind!r} is not one of {', '.join(OBJECTIVES)}", table="objective", key="kind")
        if self.weight_time < 0 or self.weight_torque < 0 or (self.weight_time == 0 and self.weight_torque == 0):
            raise InputError(
                "expected weights >= 0, not both zero", table="objective", key="weight_time, weight_torque"
            )

    @property
    def unit(self) -> str:
        """The unit of the objective's value ("" for the weighted sum)."""
        return OBJECTIVE_UNITS[self.kind]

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
    min_time : how min_time is solved on a path: "pass" (the reachability pass, exact and
        O(N), where the limits are torque, speed and acceleration on constant-a grids;
        IPOPT elsewhere), "ipopt", or "auto" (default): the pass, unless IPOPT settings
        (``max_iter``, ``tol``, ``ipopt``) are given, which ask for IPOPT.
    screen : on path NLPs with many limit rows, IPOPT holds only those that may bind, and
        the rest are checked after each solve (``path_method.SCREEN_ROWS``); False: every row.
    """

    grid_points: int = 200
    samples_per_segment: int = 21
    dense_per_interval: int = 10
    tighten: float = 2e-4
    max_iter: int = 3000
    tol: float = 1e-8
    ipopt: tuple[tuple[str, Any], ...] = ()
    min_time: str = "auto"
    screen: bool = True

    def __post_init__(self) -> None:
        if self.min_time not in MIN_TIME_SOLVERS:
            raise InputError(
                f"{self.min_time!r} is not one of {', '.join(MIN_TIME_SOLVERS)}", table="solver", key="min_time"
            )
        if self.grid_points < 8:
            raise InputError(f"expected at least 8, got {self.grid_points}", table="timing", key="grid_points")
        if self.samples_per_segment < 5:
            raise InputError(
                f"expected at least 5, got {self.samples_per_segment}", table="timing", key="samples_per_segment"
            )
        if self.dense_per_interval < 10:
            raise InputError("the dense check needs at least 10 samples per interval", key="dense_per_interval")

    @property
    def ipopt_tuned(self) -> bool:
        """IPOPT settings differ from the defaults (``max_iter``, ``tol`` or ``ipopt`` given)."""
        return (self.max_iter, self.tol, tuple(self.ipopt)) != (3000, 1e-8, ())

    def ipopt_options(self) -> dict:
        """The IPOPT options of this transcription (quiet: progress comes from the callback)."""
        return ipopt_options(self.max_iter, self.tol, dict(self.ipopt))


class Initial:
    """The timing the optimum is compared with (the paper's cubic law on the same path).

    Made when it is first asked for (a report or a figure), not by the solve, where the solve
    needs no start from it (least time through the pass): a least-time solve that nobody
    compares spends nothing on it. Its dense evaluation is made at the first read too.

    Parameters
    ----------
    make : returns (label, schedule): words for plots and reports, and the timing
        (``sample(t) -> Trajectory``, ``duration``).
    dense : makes (evaluation, checks) of a schedule: its dense evaluation and limit checks.
    objective : the problem's objective (``Objective.value`` of the evaluation).

    Attributes
    ----------
    label, schedule : as ``make`` gives them; ``evaluation``: the dense evaluation; ``checks``: limit
        checks on it; ``objective_value``: the problem's objective evaluated on it.
    """

    def __init__(self, make: Callable[[], tuple[str, Schedule]],
                 dense: Callable[[Schedule], tuple[Evaluation, list[LimitCheck]]],
                 objective: Objective) -> None:  # fmt: skip
        self._make, self._dense_of, self._objective = make, dense, objective

    @functools.cached_property
    def _made(self) -> tuple[str, Schedule]:
        return self._make()

    @property
    def label(self) -> str:
        """Words for plots and reports."""
        return self._made[0]

    @property
    def schedule(self) -> Schedule:
        """The timing."""
        return self._made[1]

    @functools.cached_property
    def _dense(self) -> tuple[Evaluation, list[LimitCheck]]:
        return self._dense_of(self.schedule)

    @property
    def evaluation(self) -> Evaluation:
        """The dense evaluation (made at the first call)."""
        return self._dense[0]

    @property
    def checks(self) -> list[LimitCheck]:
        """Every limit on the dense evaluation."""
        return self._dense[1]

    @functools.cached_property
    def objective_value(self) -> float:
        """The problem's objective on the dense evaluation."""
        return self._objective.value(self.evaluation)


class PhasePlane:
    """Data of the phase plane b(sigma) = sigma_dot^2 (1/s^2), for plots; computed when first read
    (only a figure reads it: the maximum velocity curve is not free).

    Parameters
    ----------
    make : returns the attributes below (``sigma``, ``b``, ``b_initial``, ``b_max``, ``waypoint_sigma``,
        ``note``) as a dict.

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

    FIELDS = ("sigma", "b", "b_initial", "b_max", "waypoint_sigma", "note")

    def __init__(self, make: Callable[[], dict[str, Any]]) -> None:
        self._make = make

    @functools.cached_property
    def _data(self) -> dict[str, Any]:
        d = self._make()
        missing = set(self.FIELDS) - set(d)
        if missing:
            raise ValueError(f"phase plane data lacks {sorted(missing)}")
        return d

    def __getattr__(self, name: str) -> Any:
        if name in PhasePlane.FIELDS:
            return self._data[name]
        raise AttributeError(name)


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

    def writable(self, force: bool) -> bool:
        """Whether the crank table may be written: a schedule that is optimal, or any schedule when ``force``d."""
        return self.schedule is not None and (self.optimal or force)

    def why_not(self, force: bool) -> str:
        """Why no crank table is written ("" when one is): no schedule at all, or not optimal without ``force``."""
        if self.writable(force):
            return ""
        if self.schedule is not None:
            return "no crank table written (use --force to write it anyway)"
        limits = self.stats.get("least_time_binding_limits")
        even = ", even with --force" if force else ""
        if self.min_duration is None or limits is None:
            return f"no crank table written{even}: there is no schedule to write ({self.message})"
        at = f"; at that duration {', '.join(limits)} {'bind' if len(limits) > 1 else 'binds'}" if limits else ""
        return (f"no crank table written{even}: there is no schedule to write: the least feasible duration is "
                f"{self.min_duration:.6g} s{at}")  # fmt: skip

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
            raise InputError(f"expected a positive rate, got {rate_hz}", table="export", key="rate_hz")
        T = self.schedule.duration
        n = int(math.ceil(T * rate_hz - 1e-6)) + 1  # a duration 1e-6 periods past k / rate ends at row k
        t = np.arange(n) / rate_hz
        tr = self.sample(np.minimum(t, T))
        hold = t > T
        derivs = [tr.alpha_dot.copy(), tr.alpha_ddot.copy(), tr.alpha_dddot.copy()]
        for d in derivs:
            d[hold] = 0.0
        return Trajectory(t, tr.alpha, *derivs)

    def to_record(self, problem: dict, rate_hz: float, samples: int | None) -> dict:
        """The record of crank_table.json (versions added by the writer): ``to_dict``, the objective with
        its unit and its reduction against the initial timing, the problem as parsed, the table's entry."""
        d = self.to_dict()
        ini = d.get("initial")
        reduction = None
        if ini and self.objective_value is not None and ini["objective_value"]:
            reduction = 100 * (1 - self.objective_value / ini["objective_value"])
        d["objective"] = {
            "kind": self.objective, "value": self.objective_value, "unit": OBJECTIVE_UNITS[self.objective],
            "initial_value": ini["objective_value"] if ini else None, "reduction_vs_initial_percent": reduction,
        }  # fmt: skip
        d["problem"] = problem
        d["crank_table"] = None if samples is None else {"file": "crank_table.csv", "rate_hz": rate_hz, "rows": samples}
        return d

    def lines(self, name: str) -> list[str]:
        """The summary of an optimal result: the objective against the initial timing, the solve, what binds."""
        unit = f" {OBJECTIVE_UNITS[self.objective]}" if OBJECTIVE_UNITS[self.objective] else ""
        ini, st, cmp = self.initial, self.stats, ""
        if ini is not None and ini.objective_value:
            cmp = (f" (initial, {ini.label}: {ini.objective_value:.6g}{unit}, "
                   f"{100 * (self.objective_value / ini.objective_value - 1):+.2f} %)")  # fmt: skip
        t = st.get("solve_s", 0)
        # the final solve: IPOPT's iterations, or the reachability pass (with its interior point)
        how = (f"{st.get('iterations')} IPOPT iterations in {t:.3g} s" if st.get("solver", "IPOPT") == "IPOPT"
               else f"{st.get('solver')} and {st.get('iterations')} interior-point iterations in {1e3 * t:.3g} ms")
        out = [f"{name}: {self.objective} = {self.objective_value:.6g}{unit}{cmp}; duration {self.duration:.6g} s; "
               + how, f"  checked: {checked_summary(self.checks)}"]
        return out + (["  binding: " + "; ".join(self.binding)] if self.binding else [])

    def to_dict(self) -> dict:
        """JSON-friendly summary (no arrays)."""
        ini = self.initial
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
            "limits": limits_report(self.checks),
            "initial": None
            if ini is None
            else {
                "label": ini.label,
                "duration_s": ini.schedule.duration,
                "objective_value": ini.objective_value,
                "limits": limits_report(ini.checks),
            },
        }


# ---------------------------------------------------------------------- problems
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

    path: CrankPath
    limits: Limits = field(default_factory=Limits)
    objective: Objective = field(default_factory=Objective)
    duration: float | None = None
    max_duration: float | None = None
    zero_end_accel: bool = False
    model: Model = field(default_factory=Model)

    def __post_init__(self) -> None:
        check_durations(self.objective, self.limits, self.duration, self.max_duration)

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
            raise InputError(
                f"expected at least two [a1, a2, a3], got shape {list(w.shape)}", table="motion", key="waypoints_deg"
            )
        check_durations(self.objective, self.limits, self.duration, self.max_duration)
        if self.segment_bounds is not None:
            self._check_segment_bounds(w)
        if self.limits.jerk is not None or self.limits.torque_rate is not None:
            raise InputError(
                "the cubic law's acceleration jumps at every waypoint, so these limits apply to path retiming "
                "([path]) only",
                table="limits",
                key="jerk_degps3" if self.limits.jerk is not None else "torque_rate_Nmps",
            )

    def _check_segment_bounds(self, w: np.ndarray) -> None:
        b = np.asarray(self.segment_bounds, float)
        if b.shape != (w.shape[0] - 1, 2) or np.any(b[:, 0] <= 0) or np.any(b[:, 1] < b[:, 0]):
            raise InputError(
                "expected one [min, max] pair per segment, 0 < min <= max", table="motion", key="segment_bounds_s"
            )
        if self.duration is not None and not (b[:, 0].sum() <= self.duration <= b[:, 1].sum()):
            raise InputError(
                f"{self.duration:g} s is outside the range [{b[:, 0].sum():g}, {b[:, 1].sum():g}] s that "
                "segment_bounds_s allows",
                table="timing",
                key="duration_s",
            )


AnyProblem = TimingProblem | CubicTimesProblem


def timing_limits(limits: Limits) -> list[str]:
    """The names of the limits set that a timing moves (torque, speed, ...)."""
    return [n for n in TIMING_LIMITS if getattr(limits, n) is not None]


def check_durations(obj: Objective, limits: Limits, duration: float | None, max_duration: float | None) -> None:
    """Refuse duration settings that leave the objective nothing to do, or nothing to bound it."""
    if duration is not None and max_duration is not None:
        raise InputError(
            "give duration_s (fixed) or max_duration_s (bound), not both", table="timing", key="max_duration_s"
        )
    for name, v in (("duration_s", duration), ("max_duration_s", max_duration)):
        if v is not None and not (math.isfinite(v) and v > 0):
            raise InputError(f"expected a positive duration, got {v}", table="timing", key=name)
    if obj.kind == "min_time":
        if duration is not None:
            raise InputError(
                "a fixed duration leaves nothing for min_time to minimise", table="timing", key="duration_s"
            )
        if not timing_limits(limits):
            raise InputError(
                "'min_time' needs a limit on the motion: one of torque_Nm, speed_degps, accel_degps2, "
                "stall_torque_Nm/no_load_speed_degps, jerk_degps3, torque_rate_Nmps in [limits]",
                table="objective",
                key="kind",
            )
    elif obj.kind in ("min_torque_squared", "min_peak_torque") and duration is None and max_duration is None:
        raise InputError(f"'{obj.kind}' needs [timing] duration_s or max_duration_s", table="objective", key="kind")
