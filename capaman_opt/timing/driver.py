"""The one driver of both timing methods.

geometry check -> initial timing (the paper's law, stretched to its least feasible
duration when no duration is given) -> min-time (when the objective is time, or to test a
given duration against the least feasible one) -> too short? -> main solve -> dense check
-> tighten where the dense check finds an excess between grid points, and solve again
(at most three rounds) -> the result, with status, message, binding limits and stats.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from capaman_opt.errors import InputError
from capaman_opt.limits import LimitCheck, describe_violation, violations
from capaman_opt.model.model import Evaluation
from capaman_opt.nlp import Progress
from capaman_opt.timing.coefficients import least_feasible_duration, max_feasible_b, path_coefficients
from capaman_opt.timing.constraints import binding_limits, binding_words, failure_words
from capaman_opt.timing.cubic_method import CubicMethod
from capaman_opt.timing.method import Method, Solution
from capaman_opt.timing.path_method import PathMethod
from capaman_opt.timing.problem import (
    AnyProblem,
    CubicTimesProblem,
    Initial,
    PhasePlane,
    Status,
    TimingResult,
    Transcription,
    timing_limits,
)
from capaman_opt.timing.verify import dense

REFINE_ROUNDS = 3


def method_for(problem: AnyProblem, transcription: Transcription | None = None) -> Method:
    """The method object that solves a problem: ``CubicMethod`` or ``PathMethod``."""
    tr = transcription or Transcription()
    return CubicMethod(problem, tr) if isinstance(problem, CubicTimesProblem) else PathMethod(problem, tr)


def solve(
    problem: AnyProblem,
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
    return run(method_for(problem, transcription), progress)


class _Run:
    """The state of one drive: the method, the initial timing and the statistics so far."""

    def __init__(self, method: Method, progress: Progress | None) -> None:
        self.m, self.progress = method, progress
        self.pb, self.tr = method.problem, method.tr
        self.kind = self.pb.objective.kind
        self.t_min: float | None = None
        self.initial: Initial | None = None
        self.extra: dict[str, Any] = {}

    def dense(self, sched) -> tuple[Evaluation, list[LimitCheck]]:
        return dense(self.pb.model, sched, self.pb.limits, self.tr.dense_per_interval)


def run(method: Method, progress: Progress | None = None) -> TimingResult:
    """Drive a method from the checks to the result (see the module docstring).

    ``stats["phases_s"]`` holds the wall time of each step: ``checks`` (geometry, static torque, the
    grid's path data), ``initial``, ``min_time``, ``main`` (a solve beyond the least time),
    ``dense`` (the dense check and any tightened solves), ``result`` (binding limits, words).
    """
    r = _Run(method, progress)
    pb = r.pb
    clock = _Clock()
    reasons = method.reasons()
    clock.lap("checks")
    if reasons:
        return _infeasible(reasons, r.kind, stats=method.precheck_stats())
    start = _initial(r)
    r.extra = method.extra()
    r.extra["phases_s"] = clock.laps
    clock.lap("initial")
    target = pb.duration or pb.max_duration
    main = None
    if r.kind == "min_time" or (target is not None and timing_limits(pb.limits)):
        mt = method.solve("min_time", None, start, progress, "least feasible duration")
        r.extra.update(min_time_solve_s=mt.solve_s, min_time_iterations=mt.iterations, min_time_solver=mt.solver)
        if not mt.success or mt.schedule is None:
            return _failed(r, mt)
        r.t_min = mt.schedule.duration
        too_short = _too_short(r, mt)
        if too_short is not None:
            return too_short
        main = mt if r.kind == "min_time" else None
    clock.lap("min_time")
    dur = None
    if main is None:
        dur = (pb.duration, pb.duration) if pb.duration is not None else (
            (0.0, pb.max_duration) if pb.max_duration is not None else None)  # fmt: skip
        main = method.solve(r.kind, dur, start, progress, r.kind)
        if not main.success and pb.duration is not None and r.t_min is not None:
            # Retry from the least-time solution stretched to the duration (it meets the duration exactly).
            again = method.stretched(mt, pb.duration)
            if again is not None:
                main = method.solve(r.kind, dur, again, progress, r.kind + " (retry)")
        if not main.success or main.schedule is None:
            return _failed(r, main)
        clock.lap("main")
    main, ev, checks = _refine(r, main, dur)
    clock.lap("dense")
    r.extra.update(method.result_stats(main))
    r.extra["tightened"] = {k: v for k, v in method.tight.items() if v != r.tr.tighten}
    out = _finish(r, main, ev, checks)
    clock.lap("result")
    return out


class _Clock:
    """Wall time per step of a drive (s), in ``laps`` (shared with the result's stats)."""

    def __init__(self) -> None:
        self.t, self.laps = time.perf_counter(), {}

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.laps[name] = self.laps.get(name, 0.0) + now - self.t
        self.t = now


def _initial(r: _Run) -> Any:
    """The initial timing (kept for comparison) and the NLP's start from it.

    Where the method needs no start (``needs_start``: least time through the pass) the initial
    timing is made only when it is first read, and the start is a function that makes it
    (called by a method only if it falls back to IPOPT).
    """
    pb, m = r.pb, r.m
    target = pb.duration or pb.max_duration

    def stretched() -> tuple[str, float]:
        if target is not None:
            return m.initial_label, target
        dmin = least_feasible_duration(pb.model, m.base_schedule(), pb.limits)
        if dmin is None:
            return m.initial_label, 1.0
        return m.initial_label + " stretched to its least feasible duration", dmin

    if not m.needs_start():
        def make() -> tuple[str, Any]:
            label, duration = stretched()
            return label, m.initial(duration)[0]

        r.initial = Initial(make, r.dense, pb.objective)
        return lambda: m.initial(r.initial.schedule.duration)[1]
    label, duration = stretched()
    sched, start = m.initial(duration)
    r.initial = Initial(lambda: (label, sched), r.dense, pb.objective)
    return start


def _too_short(r: _Run, mt: Solution) -> TimingResult | None:
    """The result when the given duration (bound) is below the least feasible one, else None.

    There is then no schedule at all (nothing to write, even with ``--force``): the message
    says so with the least feasible duration and the limits that bind at it (``mt``, the
    least-time solution; also ``stats["least_time_binding"]``, and their names as data in
    ``stats["least_time_binding_limits"]``), since those are what a shorter duration would need relaxed.
    """
    pb, t_min = r.pb, r.t_min
    key, value = ("duration_s", pb.duration) if pb.duration is not None else ("max_duration_s", pb.max_duration)
    if value is None or value >= t_min:
        return None
    limits = [w for w in binding_words(mt, r.m.binding_families, lambda fam, pts: r.m.place(fam, pts, mt))
              if not w.startswith("duration")]  # fmt: skip
    because = f"; at that duration: {'; '.join(limits)}" if limits else ""
    r.extra["least_time_binding"] = limits
    r.extra["least_time_binding_limits"] = binding_limits(mt, r.m.binding_families)
    return TimingResult(
        Status.INFEASIBLE,
        f"infeasible: [timing] {key} = {value:.6g} s is below the least feasible duration {t_min:.6g} s "
        f"{r.m.too_short_words}: there is no schedule within {value:.6g} s{because}",
        r.kind, binding=[f"duration below the least feasible {t_min:.4g} s"], stats=r.extra, initial=r.initial,
        min_duration=t_min,
    )  # fmt: skip


def _refine(r: _Run, sol: Solution, dur) -> tuple[Solution, Evaluation, list[LimitCheck]]:
    """Dense-check a solution; where a limit is exceeded between grid points, tighten that
    limit on the grid by the excess found and solve again (at most ``REFINE_ROUNDS`` times).

    Returns the best solution with its dense evaluation and checks.
    """
    m = r.m
    ev, checks = r.dense(sol.schedule)
    for k in range(REFINE_ROUNDS):
        over: dict[str, float] = {}
        for c in checks:
            if c.name in m.tight and c.margin_rel < 0:
                over[c.name] = max(over.get(c.name, 0.0), -c.margin_rel)
        if not over:
            break
        for fam, x in over.items():
            m.tight[fam] += 1.5 * x + r.tr.tighten
        new = m.solve(sol.kind, dur, m.restart(sol), r.progress, f"{sol.kind} (tightened {k + 1})")
        if not new.success or new.schedule is None:
            break
        sol = new
        ev, checks = r.dense(sol.schedule)
    return sol, ev, checks


def _infeasible(reasons: list[str], kind: str, **kw: Any) -> TimingResult:
    shown = "; ".join(reasons[:3]) + (f"; and {len(reasons) - 3} more" if len(reasons) > 3 else "")
    return TimingResult(Status.INFEASIBLE, "infeasible: " + shown, kind, binding=list(reasons), **kw)


def _failed(r: _Run, sol: Solution) -> TimingResult:
    """The result of a solve that did not converge: IPOPT's status and the worst rows at its last iterate."""
    status = Status.INFEASIBLE if "Infeasible" in sol.return_status else Status.NOT_CONVERGED
    head = "infeasible" if status is Status.INFEASIBLE else "not converged"
    if sol.words is not None:  # a solve without IPOPT says itself what failed
        words = list(sol.words)
        msg = f"{head}: the {sol.solver} found no timing ({sol.kind}): " + "; ".join(words)
    else:
        words = failure_words(sol, lambda info: r.m.describe_row(info, sol))
        msg = f"{head}: IPOPT stopped with {sol.return_status} after {sol.iterations} iterations ({sol.kind})"
        if words:
            msg += "; worst constraints at the last iterate: " + ", ".join(words)
    res = TimingResult(
        status, msg, r.kind, binding=words, stats=sol.stats(**r.extra), initial=r.initial, min_duration=r.t_min
    )
    if sol.schedule is not None:
        try:
            res.evaluation, res.checks = r.dense(sol.schedule)
            res.schedule = sol.schedule
            res.duration = sol.schedule.duration
            res.objective_value = r.pb.objective.value(res.evaluation)
        except InputError:
            pass
    return res


def _finish(r: _Run, sol: Solution, ev: Evaluation, checks: list[LimitCheck]) -> TimingResult:
    pb, sched = r.pb, sol.schedule
    obj = pb.objective
    value = obj.value(ev)
    binding = binding_words(sol, r.m.binding_families, lambda fam, pts: r.m.place(fam, pts, sol))
    bad = violations(checks)
    if bad:
        status = Status.LIMIT_VIOLATED
        msg = "not optimal: the solver converged but the dense check fails: " + "; ".join(
            describe_violation(c) for c in bad[:3]
        )
    else:
        status = Status.OPTIMAL
        msg = (
            f"optimal: {obj.kind} = {value:.6g} {obj.unit}".rstrip()
            + f", duration {sched.duration:.6g} s ({_solver_words(sol)})"
        )
    return TimingResult(
        status, msg, obj.kind, binding=binding, objective_value=value, duration=sched.duration,
        stats=sol.stats(**r.extra), checks=checks, evaluation=ev, schedule=sched, initial=r.initial,
        phase=_phase(r, sched), min_duration=r.t_min,
    )  # fmt: skip


def _solver_words(sol: Solution) -> str:
    if sol.solver == "IPOPT":
        return f"IPOPT {sol.return_status}, {sol.iterations} iterations, {sol.solve_s:.3g} s"
    return f"{sol.solver}, {sol.solve_s:.3g} s"


def _phase(r: _Run, sched) -> PhasePlane | None:
    """The phase plane of a timing on a crank-space path (None for per-crank times), computed when a
    figure first reads it."""
    path = r.m.path
    if path is None:
        return None
    model, limits, ini = r.pb.model, r.pb.limits, r.initial

    def make() -> dict:
        sig = np.union1d(np.linspace(0.0, 1.0, 801), path.waypoint_sigma)
        coef = path_coefficients(model, path, sig, rates=False)
        b_max = max_feasible_b(coef, limits, iters=30)  # to 1e-9 relative: a figure's curve
        return {"sigma": sig, "b": sched.b_of_sigma(sig),
                "b_initial": ini.schedule.b_of_sigma(sig) if ini else np.full_like(sig, np.nan), "b_max": b_max,
                "waypoint_sigma": path.waypoint_sigma, "note": path.note}  # fmt: skip

    return PhasePlane(make)
