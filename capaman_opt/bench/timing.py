"""Benchmark lines of the timing module (printed, never asserted), for ``capaman-opt bench``.

On the paper's path (60 -> 120 -> 60 deg, straight in crank space) under a torque and a
speed limit:

1. for 50, 200 and 1000 grid intervals (IPOPT at 1000 not in a quick run), the time to build
   the solver (once per structure and process: the NLP for IPOPT, the compiled sweeps for
   the reachability pass), to
   compute the path data (the (a, b) coefficients, through the compiled model), to solve,
   and to solve again, for ``min_time`` (the reachability pass) and ``min_torque_squared``
   in 1 s (IPOPT); min_time at N = 1000 through IPOPT as well (``[solver] min_time =
   "ipopt"``, the method before the pass);
2. TOPP-RA (PyPI ``toppra``, if installed) on the same path, limits and inverse dynamics,
   measured in the same run: its setup (constraints, path, algorithm object) and its solve
   (parameterisation and trajectory), and how far its outputs go beyond the torque limit
   on a dense resampling, next to ours;
3. the targets of the timing work, each beside its anchor measured here: our N = 1000
   solve against TOPP-RA's, our build + data + solve against TOPP-RA's setup + solve, the
   first solve against a repeat, and ``capaman-opt optimise`` of every shipped timing
   problem, end to end in a fresh process, against the 1.5 s goal.

The machine may be shared: every figure is the best of a few repeats.
"""

from __future__ import annotations

import math
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from capaman_opt import timing as T
from capaman_opt.limits import Limits
from capaman_opt.model import compiled
from capaman_opt.model.model import Model
from capaman_opt.timing.cache import PATH_NLPS

DEG = math.pi / 180
PATH = np.radians([[60, 60, 60], [120, 120, 120], [60, 60, 60]])
TORQUE, SPEED = 1.5, 300.0  # N m, deg/s
REPEATS = 5
SHIPPED = ("min_torque_vertical", "min_peak_vertical", "time_optimal_vertical", "spline_all_limits")
OPTIMISE_GOAL_S = 1.5


def _overshoot(model: Model, t: np.ndarray, alpha: np.ndarray, ad: np.ndarray, add: np.ndarray) -> tuple[float, float]:
    """Largest excess over the torque and speed limits, in % of the limits."""
    tau = model.torques(alpha, ad, add)
    return 100 * (np.max(np.abs(tau)) / TORQUE - 1), 100 * (np.max(np.abs(ad)) / (SPEED * DEG) - 1)


def _solve_once(model: Model, path: T.CrankPath, lim: Limits, n: int, kind: str, solver: str = "auto") -> dict:
    """Data, first solve and repeat of one problem, in a new method object (the solver cached or not)."""
    dur = None if kind == "min_time" else (1.0, 1.0)
    pb = T.TimingProblem(path, lim, T.Objective(kind), duration=None if dur is None else 1.0, model=model)
    method = T.PathMethod(pb, T.Transcription(grid_points=n, min_time=solver))
    built = compiled.built_count()
    t0 = time.perf_counter()
    method.prepare()  # the grid and the path coefficients at its constraint points
    if kind == "min_torque_squared":
        method.energy_coefficients()
    data = time.perf_counter() - t0
    _, start = method.initial(1.0 if dur else 0.6)  # the paper's timing: the start and the scale
    sol = method.solve(kind, dur, start, None, kind)
    again = method.solve(kind, dur, start, None, kind)
    return {"data": data, "build": sol.build_s, "solve": sol.solve_s, "repeat": again.solve_s, "sol": sol,
            "compiled": compiled.built_count() - built}  # fmt: skip


def _best(model: Model, path: T.CrankPath, lim: Limits, n: int, kind: str, solver: str = "auto") -> dict:
    """The best of ``REPEATS`` runs of each figure (build: the first run's, when it built)."""
    runs = [_solve_once(model, path, lim, n, kind, solver) for _ in range(REPEATS)]
    best = {k: min(r[k] for r in runs) for k in ("data", "solve", "repeat")}
    best["build"] = runs[0]["build"]
    best["compiled"] = runs[0]["compiled"]
    best["sol"] = runs[0]["sol"]
    return best


def _table(print_line: Callable[[str], None], model: Model, path: T.CrankPath, lim: Limits, quick: bool) -> dict:
    print_line(
        f"timing: {'N':>5} | {'objective':<18} | {'solver':<17} | {'build (s)':>9} | {'data (s)':>8} | "
        f"{'solve (s)':>9} | {'repeat (s)':>10} | {'iter':>4} | result"
    )
    keep = {}
    rows = [(n, kind, "auto") for n in (50, 200) for kind in ("min_time", "min_torque_squared")]
    rows += [(1000, "min_time", "auto")]  # the targets' size, even in a quick run (the pass takes ms)
    if not quick:
        rows += [(1000, "min_torque_squared", "auto"), (1000, "min_time", "ipopt")]
    for n, kind, solver in rows:
        b = _best(model, path, lim, n, kind, solver)
        sol = b["sol"]
        res = f"T = {sol.schedule.duration:.6f} s" if kind == "min_time" else f"int tau^2 dt = {sol.f:.6f} N^2 m^2 s"
        status = "" if sol.success else f" ({sol.return_status})"
        print_line(
            f"timing: {n:>5} | {kind:<18} | {sol.solver:<17} | {b['build']:>9.3f} | {b['data']:>8.3f} | "
            f"{b['solve']:>9.4f} | {b['repeat']:>10.4f} | {sol.iterations:>4} | {res}{status}"
        )
        keep[(n, kind, solver)] = b
    return keep


def _toppra_run(model: Model, parametrizer: str) -> tuple[float, float, list] | None:
    import toppra
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    def inv_dyn(q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        return model.torques(q[None], qd[None], qdd[None])[0]

    t0 = time.perf_counter()
    # Two straight segments with a stop between: one TOPP-RA problem per segment.
    halves = [toppra.SplineInterpolator([0.0, 1.0], PATH[j : j + 2]) for j in range(2)]
    vlim = np.array([[-SPEED * DEG, SPEED * DEG]] * 3)
    tlim = np.array([[-TORQUE, TORQUE]] * 3)
    insts = []
    for h in halves:
        cs = [
            constraint.JointVelocityConstraint(vlim),
            constraint.JointTorqueConstraint(
                inv_dyn, tlim, np.zeros(3), discretization_scheme=constraint.DiscretizationType.Interpolation
            ),
        ]
        insts.append(algo.TOPPRA(cs, h, gridpoints=np.linspace(0, 1, 1001), parametrizer=parametrizer))
    setup = time.perf_counter() - t0
    t0 = time.perf_counter()
    trajs = [inst.compute_trajectory(0, 0) for inst in insts]
    solve = time.perf_counter() - t0
    return None if any(tr is None for tr in trajs) else (setup, solve, trajs)


def _toppra(print_line: Callable[[str], None], model: Model, ours: float) -> dict | None:
    try:
        import toppra
    except ImportError:
        print_line("timing: TOPP-RA not installed (pip install toppra, in the test extra): comparison skipped")
        return None
    toppra.setup_logging("WARNING")
    best = None
    for parametrizer in ("ParametrizeConstAccel", "ParametrizeSpline"):
        runs = [_toppra_run(model, parametrizer) for _ in range(REPEATS)]
        if any(r is None for r in runs):
            print_line(f"timing: TOPP-RA ({parametrizer}) found no parameterisation")
            continue
        setup, solve = min(r[0] for r in runs), min(r[1] for r in runs)
        trajs = runs[0][2]
        total = sum(tr.duration for tr in trajs)
        worst_tau = worst_v = -math.inf
        for tr in trajs:
            tt = np.linspace(0.0, tr.duration, 25001)
            o = _overshoot(model, tt, tr(tt), tr(tt, 1), tr(tt, 2))
            worst_tau, worst_v = max(worst_tau, o[0]), max(worst_v, o[1])
        print_line(
            f"timing: TOPP-RA 1001 gridpoints, Interpolation, {parametrizer}: setup {setup:.3f} s, "
            f"solve {solve:.4f} s; T = {total:.6f} s ({100 * (total / ours - 1):+.3f} % vs capaman_opt); "
            f"dense resampling: torque {worst_tau:+.3f} %, speed {worst_v:+.3f} % vs the limits"
        )
        if best is None:
            best = {"setup": setup, "solve": solve}
    return best


def _optimise_wall(name: str, repeats: int) -> float:
    """Best wall time of ``capaman-opt optimise problems/<name>.toml`` in a fresh process (s)."""
    root = Path(__file__).resolve().parents[2]
    problem = root / "problems" / f"{name}.toml"
    best = math.inf
    with tempfile.TemporaryDirectory() as out:
        for _ in range(repeats):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "capaman_opt.cli", "optimise", str(problem), "--out", out],
                           check=True, capture_output=True)  # fmt: skip
            best = min(best, time.perf_counter() - t0)
    return best


def _screening(print_line: Callable[[str], None], repeats: int) -> None:
    """The shipped all-limits spline solved in this process on screened NLPs and on the whole NLP, side by side."""
    import dataclasses

    from capaman_opt.io import problem_file
    from capaman_opt.io.timing_problem import from_problem

    root = Path(__file__).resolve().parents[2]
    pb, tr = from_problem(problem_file.load(root / "problems" / "spline_all_limits.toml"))
    out = {}
    for screen in (True, False):
        best, res = math.inf, None
        for _ in range(repeats):
            PATH_NLPS.clear()  # every run builds its NLPs, as a fresh process does
            t0 = time.perf_counter()
            res = T.solve(pb, dataclasses.replace(tr, screen=screen))
            best = min(best, time.perf_counter() - t0)
        out[screen] = (best, res)
    (ts, rs), (tw, rw) = out[True], out[False]
    print_line(
        f"timing: problems/spline_all_limits.toml in one process (NLPs built each run): screened NLPs {ts:.2f} s "
        f"({rs.stats.get('rows_solved')} of {rw.stats.get('rows_solved')} rows, rounds "
        f"{rs.stats.get('screen_rounds')}) "
        f"vs the whole NLP {tw:.2f} s (ratio {ts / tw:.2f}); least time {rs.duration:.7f} vs {rw.duration:.7f} s"
    )


def _targets(print_line: Callable[[str], None], keep: dict, topp: dict | None, quick: bool) -> None:
    """Each target of the timing work beside its anchor (ratio < 1: ours faster)."""
    n = max(k[0] for k in keep)
    mt = keep[(n, "min_time", "auto")]
    first = keep[(min(k[0] for k in keep), "min_time", "auto")]
    load = first["build"]  # the sweeps, loaded at first use
    # compiled in this run: the machine's cache was cold (a second bench loads them in milliseconds)
    loading = ("compiling the sweeps: the cache was cold, once per machine" if first["compiled"]
               else "loading the compiled sweeps, once per process")  # fmt: skip
    ipopt = keep.get((n, "min_time", "ipopt"))
    if topp is not None:
        ours, theirs = 1e3 * mt["solve"], 1e3 * topp["solve"]
        print_line(
            f"timing: target solve N = {n}: capaman_opt {ours:.1f} ms vs TOPP-RA {theirs:.1f} ms "
            f"(ratio {ours / theirs:.2f}, goal <= 1 and <= 50 ms)"
            + (f"; IPOPT on the same NLP {1e3 * ipopt['solve']:.0f} ms" if ipopt else "")
        )
        ours = 1e3 * (load + mt["data"] + mt["solve"])
        theirs = 1e3 * (topp["setup"] + topp["solve"])
        print_line(
            f"timing: target build + data + solve N = {n}: capaman_opt {ours:.1f} ms ({1e3 * load:.1f} {loading}"
            f" + {1e3 * mt['data']:.1f} + {1e3 * mt['solve']:.1f}) vs TOPP-RA "
            f"setup + solve {theirs:.1f} ms (ratio {ours / theirs:.2f}, goal <= 1 and <= 200 ms)"
        )
    for kind in ("min_time", "min_torque_squared"):
        if (n, kind, "auto") not in keep:
            continue
        b = keep[(n, kind, "auto")]
        print_line(
            f"timing: target repeat solve N = {n}, {kind}: first {1e3 * b['solve']:.1f} ms, repeat "
            f"{1e3 * b['repeat']:.1f} ms (ratio {b['repeat'] / b['solve']:.2f}, goal <= 1)"
        )
    for name in SHIPPED[:1] if quick else SHIPPED:
        wall = _optimise_wall(name, 1 if quick else 3)
        print_line(
            f"timing: target capaman-opt optimise problems/{name}.toml: {wall:.2f} s wall, fresh process "
            f"(goal <= {OPTIMISE_GOAL_S} s: ratio {wall / OPTIMISE_GOAL_S:.2f})"
        )


def run(print_line: Callable[[str], None] = print, quick: bool = False) -> None:
    """Print the timing benchmark lines (``quick``: IPOPT at 50 and 200 grid intervals only, one optimise run)."""
    model = Model()
    lim = Limits(torque=TORQUE, speed=SPEED * DEG)
    path = T.LinearPath(PATH)
    print_line(
        f"timing: paper's path 60-120-60 deg, |tau| <= {TORQUE} N m, |alpha_dot| <= {SPEED:g} deg/s; build = the "
        "solver made ready (once per structure and process, then cached), data = path coefficients through the "
        f"model; best of {REPEATS} runs"
    )
    keep = _table(print_line, model, path, lim, quick)
    ours = T.solve(T.TimingProblem(path, lim, model=model), T.Transcription(grid_points=1000))
    tt = np.linspace(0.0, ours.duration, 50001)
    tr = ours.sample(tt)
    o_tau, o_v = _overshoot(model, tt, tr.alpha, tr.alpha_dot, tr.alpha_ddot)
    print_line(
        f"timing: capaman_opt min_time N = 1000: T = {ours.duration:.6f} s; dense resampling (50 per interval): "
        f"torque {o_tau:+.3f} %, speed {o_v:+.3f} % vs the limits"
    )
    topp = _toppra(print_line, model, ours.duration)
    _screening(print_line, 1 if quick else 3)
    _targets(print_line, keep, topp, quick)
