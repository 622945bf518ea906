"""Benchmark lines of the timing module (printed, never asserted), for ``capaman-opt bench``.

On the paper's path (60 -> 120 -> 60 deg, straight in crank space) under a torque and a
speed limit:

1. for 50, 200 and 1000 grid intervals (IPOPT at 1000 not in a quick run), the time to build
   the solver (once per structure and process: the NLP for IPOPT, the compiled pass for
   the reachability pass), to
   compute the path data (the (a, b) coefficients, through the compiled model), to solve,
   and to solve again, for ``min_time`` (the reachability pass) and ``min_torque_squared``
   in 1 s (IPOPT); min_time at N = 1000 through IPOPT as well (``[solver] min_time =
   "ipopt"``, the method before the pass);
2. TOPP-RA (PyPI ``toppra``, if installed) on the same path, limits and inverse dynamics,
   measured in the same run: its setup (constraints, path, algorithm object) and its solve
   (parameterisation and trajectory), and how far its outputs go beyond the torque limit
   on a dense resampling, next to ours;
3. least time beside TOPP-RA on the paths of ``problems/``, of the tests and of issue 23, at N = 200
   and N = 1000: the pass with its finish against TOPP-RA's solve on the same grid and rows
   (``toppra_ref``), each least time and their difference, best of ``REPEATS``; then random
   problems (``toppra_ref.random_problem``, seeded), the worst of each figure;
4. ``timing.solve``'s steps (``stats["phases_s"]``) on the issue's path at N = 1000, against the
   pass's own time, and ``capaman-opt optimise`` of that least-time problem in a fresh process;
5. the targets of the timing work, each beside its anchor measured here: our N = 1000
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
    load = first["build"]  # the compiled pass, loaded at first use
    # compiled in this run: the machine's cache was cold (a second bench loads it in milliseconds)
    loading = ("compiling the pass: the cache was cold, once per machine" if first["compiled"]
               else "loading the compiled pass, once per process")  # fmt: skip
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


# ---------------------------------------------------------------------- least time beside TOPP-RA
ISSUE_PATH = np.radians([[60, 80, 100], [110, 120, 70]])  # issue 23: speed binds on crank 1
ISSUE_LIMITS = Limits(torque=1.0, speed=6.0)
SPLINE = np.radians([[62, 58, 66], [95, 75, 112], [118, 104, 84], [70, 64, 60]])


def least_time_cases() -> dict[str, tuple[T.CrankPath, Limits]]:
    """The least-time problems of the comparison: ``problems/`` (the spline with its torque, speed and
    acceleration limits only: the others are not the pass's), the tests' and issue 23's."""
    return {
        "issue 23 (speed binds)": (T.LinearPath(ISSUE_PATH), ISSUE_LIMITS),
        "paper's path (time_optimal_vertical)": (T.LinearPath(PATH), Limits(torque=TORQUE, speed=SPEED * DEG)),
        "spline (spline_all_limits' torque, speed, accel)": (
            T.SplinePath(SPLINE), Limits(torque=1.2, speed=250 * DEG, accel=4000 * DEG)),
        "diagonal (tests: speed + accel)": (
            T.LinearPath(np.radians([[60, 60, 60], [110, 80, 70]])), Limits(speed=200 * DEG, accel=2000 * DEG)),
        "cranks apart (tests: TOPP-RA)": (
            T.LinearPath(np.radians([[55, 70, 65], [100, 80, 120]])), Limits(torque=1.2, speed=200 * DEG)),
    }  # fmt: skip


def compare(model: Model, path: T.CrankPath, lim: Limits, n: int, repeats: int) -> dict:
    """Our least time (pass + finish) and TOPP-RA's on the same grid and rows, each the best of ``repeats``."""
    from capaman_opt.bench import toppra_ref
    from capaman_opt.timing import path_pass, reach

    method = T.PathMethod(T.TimingProblem(path, lim, model=model), T.Transcription(grid_points=n))
    method.prepare()
    method.initial(1.0)
    pg = method.pass_grid()
    path_pass.least_time(pg)  # the compiled pass loaded
    ours, lt = math.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        lt = path_pass.least_time(pg)
        ours = min(ours, time.perf_counter() - t0)
    ref = toppra_ref.Problem(model, path, method.grid.sigma, method.grid.stop, lim, method.tight)
    theirs, res = math.inf, None
    for _ in range(repeats):
        res = ref.solve()
        theirs = min(theirs, res.solve_s)
    z = np.zeros(method.grid.n)
    greedy = reach.reach(reach.stages(lt.fams, method.pts.ip, method.grid.n, pg.node_lb, pg.node_ub)).b
    t_greedy = T.GridSchedule(path, method.grid, greedy, z, z).duration  # the pass's profile before its finish
    return {"ours": ours, "theirs": theirs, "T": lt.duration, "T_ref": res.time, "T_greedy": t_greedy,
            "iterations": lt.iterations, "retries": res.retries, "b": lt.schedule.b, "ref": ref,
            "res": res}  # fmt: skip


def _least_time_table(print_line: Callable[[str], None], model: Model, quick: bool) -> None:
    print_line("timing: least time, pass + finish vs TOPP-RA 0.6 (seidel) on the same grid, rows and node bounds "
               f"(capaman_opt.bench.toppra_ref), best of {REPEATS}")  # fmt: skip
    worst = 0.0
    for n in (200, 1000):
        for name, (path, lim) in least_time_cases().items():
            c = compare(model, path, lim, n, REPEATS)
            ratio = c["ours"] / c["theirs"]
            worst = max(worst, ratio)
            print_line(
                f"timing: least time N = {n:>4} {name}: capaman_opt {1e3 * c['ours']:.2f} ms "
                f"({c['iterations']} interior-point iterations) vs TOPP-RA {1e3 * c['theirs']:.2f} ms "
                f"(ratio {ratio:.2f}, goal <= 1); T = {c['T']:.9f} s vs {c['T_ref']:.9f} s "
                f"({100 * (c['T'] / c['T_ref'] - 1):+.5f} %)"
            )
    print_line(f"timing: least time, worst ratio to TOPP-RA over those paths: {worst:.2f} (goal <= 1)")
    _random_worst(print_line, model, 40 if quick else 1000, n=40)  # the grid of test_random_paths
    if not quick:
        _random_worst(print_line, model, 200, n=200)


def _random_worst(print_line: Callable[[str], None], model: Model, count: int, n: int = 100) -> None:
    """Random least-time problems (seeded): the worst ratio of solve times (and how many are above 1),
    the worst least-time difference, the worst dense excess."""
    from capaman_opt.bench import toppra_ref

    rng = np.random.default_rng(23)
    ratio = gap = excess = (-math.inf, None)
    done = slower = 0
    ratios = []
    while done < count:
        path, lim = toppra_ref.random_problem(rng, model)
        try:
            c = compare(model, path, lim, n, 3)
        except Exception:  # noqa: BLE001 - a drawn path out of reach: drawn again (the test counts them)
            continue
        r = T.solve(T.TimingProblem(path, lim, model=model), T.Transcription(grid_points=n))
        over = max((-ch.margin_rel for ch in r.checks if ch.name in ("torque", "speed", "accel")), default=-1.0)
        done += 1
        ratios.append(c["ours"] / c["theirs"])
        slower += ratios[-1] > 1
        ratio = max(ratio, (ratios[-1], done))
        gap = max(gap, (abs(c["T"] / c["T_ref"] - 1), done))
        excess = max(excess, (over, done))
    print_line(
        f"timing: {count} random least-time problems (seed 23, N = {n}, 2-6 waypoints, linear and spline): "
        f"time ratio to TOPP-RA median {np.median(ratios):.2f}, worst {ratio[0]:.2f} (problem {ratio[1]}), "
        f"{slower} above 1; worst |least time / TOPP-RA's - 1| {gap[0]:.2e} (problem {gap[1]}, never above "
        f"TOPP-RA's: test_random_paths), worst dense excess {excess[0]:+.2e} of a limit (problem {excess[1]})"
    )


def _solve_steps(print_line: Callable[[str], None], model: Model) -> None:
    """``timing.solve`` of the issue's least-time problem at N = 1000, step by step, against the pass alone."""
    pb = T.TimingProblem(T.LinearPath(ISSUE_PATH), ISSUE_LIMITS, model=model)
    tr = T.Transcription(grid_points=1000)
    T.solve(pb, tr)
    best, res = math.inf, None
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        r = T.solve(pb, tr)
        wall = time.perf_counter() - t0
        if wall < best:
            best, res = wall, r
    steps = ", ".join(f"{k} {1e3 * v:.1f}" for k, v in res.stats["phases_s"].items())
    pass_s = res.stats["min_time_solve_s"]
    print_line(
        f"timing: timing.solve, issue 23's least time at N = 1000: {1e3 * best:.1f} ms ({steps} ms); the pass "
        f"{1e3 * pass_s:.1f} ms (ratio {best / pass_s:.2f}, goal <= 3); the rest is the model on the grid "
        "(checks), on the dense check's 10 samples an interval (dense) and the binding limits' words (result)"
    )
    wall = _optimise_wall_toml(ISSUE_TOML, 3)
    floor = _fresh_import_s("import capaman_opt.cli, capaman_opt.commands.optimise", 3)
    plots = _fresh_import_s("import matplotlib; matplotlib.use('Agg'); import matplotlib.figure", 3)
    print_line(f"timing: capaman-opt optimise of issue 23's least time at N = 1000 with its figures: {wall:.2f} s "
               f"wall, fresh process (goal <= 1 s); of it, Python with the verb's imports {floor:.2f} s and "
               f"matplotlib's import {plots:.2f} s, each in a fresh process")  # fmt: skip


def _fresh_import_s(code: str, repeats: int) -> float:
    """Best wall time of ``python -c code`` in a fresh process (s): the start-up floor of a verb."""
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)
        best = min(best, time.perf_counter() - t0)
    return best


ISSUE_TOML = """name = "issue23_least_time"
description = "issue 23: (60, 80, 100) -> (110, 120, 70) deg, straight, least time"
[path]
waypoints_deg = [[60, 80, 100], [110, 120, 70]]
shape = "linear"
[objective]
kind = "min_time"
[timing]
grid_points = 1000
[limits]
torque_Nm = 1.0
speed_degps = 343.77467707849394  # 6 rad/s
"""


def _optimise_wall_toml(text: str, repeats: int) -> float:
    """Best wall time of ``capaman-opt optimise`` of a problem given as TOML text, in a fresh process (s)."""
    best = math.inf
    with tempfile.TemporaryDirectory() as out:
        problem = Path(out) / "problem.toml"
        problem.write_text(text)
        for _ in range(repeats):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "capaman_opt.cli", "optimise", str(problem), "--out", out + "/r"],
                           check=True, capture_output=True)  # fmt: skip
            best = min(best, time.perf_counter() - t0)
    return best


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
    if topp is not None:
        _least_time_table(print_line, model, quick)
    _solve_steps(print_line, model)
    _screening(print_line, 1 if quick else 3)
    _targets(print_line, keep, topp, quick)
