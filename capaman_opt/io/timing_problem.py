"""The problem-file reader of ``capaman-opt optimise``: ``[path]``, ``[objective]``,
``[timing]``, ``[solver]`` and ``[motion] times_s = "optimise"`` -> a timing problem and its
transcription (SI and radians; the only place that knows the file's units and keys).

``[path]``      ``waypoints_deg`` (n x 3), ``shape`` ("linear" | "spline"), or ``file`` (a crank
                table CSV whose geometry is retimed); without ``[path]`` the geometry of
                ``[motion]`` is retimed.
``[objective]`` ``kind`` ("min_time" | "min_torque_squared" | "min_peak_torque" | "weighted"),
                ``weight_time`` (1/s, default 1), ``weight_torque`` (1/(N^2 m^2 s), default 1).
``[timing]``    ``duration_s`` (fixes the duration) or ``max_duration_s`` (bounds it),
                ``grid_points`` (N intervals, default 200), ``zero_end_accel`` (default false),
                ``samples_per_segment`` (cubic-times transcription, default 21).
``[solver]``    ``max_iter`` (default 3000), ``tol`` (default 1e-8), ``ipopt`` (a table passed
                to IPOPT as is), ``min_time`` ("auto" | "pass" | "ipopt": how min_time is solved
                on a path, see ``Transcription``), ``screen`` (default true: on large path
                NLPs, IPOPT holds only the limit rows that may bind; false: every row).

Errors of the domain objects carry their table and key; they are placed in the file here.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

from capaman_opt.errors import InputError
from capaman_opt.io.crank_table import read_crank_table
from capaman_opt.io.problem_file import Problem
from capaman_opt.model.model import Model
from capaman_opt.motion import Cubic, Table
from capaman_opt.nlp import ipopt_table
from capaman_opt.timing.paths import CrankPath, LinearPath, MotionPath, SplinePath
from capaman_opt.timing.problem import (
    MIN_TIME_SOLVERS,
    OBJECTIVES,
    CubicTimesProblem,
    Objective,
    TimingProblem,
    Transcription,
)  # fmt: skip

DEG = math.pi / 180.0
PATH_KEYS = ("waypoints_deg", "shape", "file")
OBJECTIVE_KEYS = ("kind", "weight_time", "weight_torque")
TIMING_KEYS = ("duration_s", "max_duration_s", "grid_points", "zero_end_accel", "samples_per_segment")
SOLVER_KEYS = ("max_iter", "tol", "ipopt", "min_time", "screen")
X = TypeVar("X")


def _placed(problem: Problem, build: Callable[[], X]) -> X:
    """``build()``, its InputError placed in the problem file (its own table and key)."""
    try:
        return build()
    except InputError as e:
        raise problem.source.locate(e) from None


def _objective(problem: Problem) -> tuple[str, float, float]:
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
    return kind, wt, wq


def _timing(problem: Problem) -> dict:
    tm = problem.section("timing")
    tm.expect(TIMING_KEYS)
    duration = tm.number("duration_s", None, positive=True)
    max_duration = tm.number("max_duration_s", None, positive=True)
    if duration is not None and max_duration is not None:
        raise tm.error("max_duration_s", "give duration_s (fixed) or max_duration_s (bound), not both")
    out = {
        "duration": duration,
        "max_duration": max_duration,
        "grid_points": tm.number("grid_points", 200, integer=True, lo=8),
        "zero_end_accel": tm.boolean("zero_end_accel", False),
        "samples_per_segment": tm.number("samples_per_segment", 21, integer=True, lo=5),
    }
    tm.finish()
    return out


def _solver(problem: Problem) -> dict:
    sv = problem.section("solver")
    sv.expect(SOLVER_KEYS)
    max_iter = sv.number("max_iter", 3000, integer=True, lo=1)
    tol = sv.number("tol", 1e-8, positive=True)
    try:
        ipopt = ipopt_table(sv.raw("ipopt", {}))
    except InputError as e:
        raise sv.locate(e) from None
    min_time = sv.string("min_time", "auto", choices=MIN_TIME_SOLVERS)
    screen = sv.boolean("screen", True)
    sv.finish()
    return {"max_iter": max_iter, "tol": tol, "ipopt": tuple(ipopt.items()), "min_time": min_time, "screen": screen}


def _path(problem: Problem) -> CrankPath:
    """The geometry of ``[path]``: waypoints (linear or spline), or a crank table's."""
    if problem.motion is not None:
        raise problem.source.error(None, None, "give [path] or [motion], not both: which geometry to retime?")
    sec = problem.section("path")
    sec.expect(PATH_KEYS)
    if "file" in sec:
        for key in ("waypoints_deg", "shape"):
            if key in sec:
                raise sec.error(key, "give file (a crank table) or waypoints_deg, not both")
        rel = sec.string("file")
        base = problem.path.parent if problem.path else None
        fpath = (base / rel) if base is not None and not rel.startswith("/") else Path(rel)
        table = _placed(problem, lambda: read_crank_table(fpath))
        path: CrankPath = _placed(problem, lambda: MotionPath(Table(table.t, table.alpha, source=table.source)))
    else:
        shape = sec.string("shape", "linear", choices=("linear", "spline"))
        w = sec.array("waypoints_deg", shape=(None, 3))
        if w.shape[0] < 2:
            raise sec.error("waypoints_deg", "expected at least two waypoints")
        path = _placed(problem, lambda: (LinearPath if shape == "linear" else SplinePath)(w * DEG))
    sec.finish()
    return path


def _motion_problem(problem: Problem, common: dict, zero_end_accel: bool) -> TimingProblem | CubicTimesProblem:
    """``[motion]`` retimed: its geometry, or (times_s = "optimise") its cubic segment times."""
    if problem.motion is None:
        raise problem.source.error(
            "path", None, "missing: give [path] waypoints_deg (or a [motion] whose geometry to retime)"
        )
    opts = problem.motion_options
    if not opts.get("optimise_times"):
        return _placed(problem, lambda: TimingProblem(MotionPath(problem.motion), zero_end_accel=zero_end_accel,
                                                      **common))  # fmt: skip
    if not isinstance(problem.motion, Cubic):
        raise problem.source.error("motion", "times_s", '"optimise" needs law = "cubic"')
    if zero_end_accel:
        raise problem.source.error(
            "timing", "zero_end_accel", "the cubic law starts with a jump of acceleration; use [path]"
        )
    return _placed(
        problem,
        lambda: CubicTimesProblem(
            problem.motion.waypoints, per_crank=bool(opts.get("per_crank", False)),
            segment_bounds=opts.get("segment_bounds_s"), **common,
        ),
    )  # fmt: skip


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
    kind, wt, wq = _objective(problem)
    tm = _timing(problem)
    sv = _solver(problem)
    spacing = {"grid_points": tm["grid_points"], "samples_per_segment": tm["samples_per_segment"]}
    tr = _placed(problem, lambda: Transcription(**spacing, **sv))
    limits = problem.limits.planned()  # the feedback reserve is kept free of the plan
    if limits.continuous_torque is not None:  # a check on the result would fail where the plan ignored it
        raise problem.source.error(
            "limits", "continuous_torque_Nm", "optimise does not plan for the RMS (continuous) torque; it is "
            "checked by simulate, quake check and fit, and surveys (kind = \"min_torque_squared\" lowers it)",
        )  # fmt: skip
    if model is None:
        model = Model(problem.robot, problem.payload, problem.load)
    obj = _placed(problem, lambda: Objective(kind, wt, wq))
    common = {
        "limits": limits, "objective": obj, "duration": tm["duration"], "max_duration": tm["max_duration"],
        "model": model,
    }  # fmt: skip
    if problem.has("path"):
        path = _path(problem)
        return _placed(problem, lambda: TimingProblem(path, zero_end_accel=tm["zero_end_accel"], **common)), tr
    return _motion_problem(problem, common, tm["zero_end_accel"]), tr
