"""``capaman-opt optimise PROBLEM.toml [--out DIR] [--force]``: optimal timing of a crank motion.

Parse the problem -> ``timing.solve`` (IPOPT's progress on one updating line of stderr)
-> a table of every limit (peak, limit, margin, time) -> atomic writes into DIR
(default ``results/<problem name>/``):

- ``crank_table.csv``: the simulate columns (angle, rate, acceleration, torque feed-forward,
  pose, strokes) sampled at ``[export] rate_hz`` (default 1000 Hz);
- ``crank_table.json``: the problem as parsed, objective and value, solver status,
  iterations and time, duration, every limit's peak/limit/margin/time, the initial
  timing's figures, package and CasADi versions;
- ``timing.png`` (angles, speeds, torques with limit lines, optimal vs initial) and
  ``phase_plane.png`` (b(sigma) with the maximum velocity curve).

A problem that is infeasible, or a solve that did not converge or failed the dense
check, exits with code 3 and says which constraints bind; no crank table is written
unless ``--force``, and then the JSON says ``"optimal": false``. A duration (bound) below the
least feasible one leaves no schedule at all: nothing is written, even with ``--force``, and the
output says why (the least feasible duration and the limits that bind at it).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from capaman_opt import timing
from capaman_opt.commands.progress import ProgressLine
from capaman_opt.errors import InfeasibleError, SolverError
from capaman_opt.io import excitation_problem, export, problem_file
from capaman_opt.io.result_dir import result_dir
from capaman_opt.io.timing_problem import from_problem
from capaman_opt.plots import png_bytes
from capaman_opt.timing import OBJECTIVE_UNITS as UNITS

from . import out_dir


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Declare the verb's options."""
    p = sub.add_parser("optimise", help="optimal timing of a crank motion under limits; writes a crank table")
    p.add_argument("problem", help="problem file (TOML)")
    p.add_argument("--out", metavar="DIR", help="output folder (default: results/<problem name>/)")
    p.add_argument("--force", action="store_true", help="write the crank table even when the result is not optimal")
    p.set_defaults(func=run)


def limit_table(checks: list) -> list[str]:
    """The limits as text rows: name, peak, limit, margin (and %), time of the peak."""
    rows = [f"  {'limit':<40} {'peak':>12} {'limit':>12} {'margin':>12} {'margin %':>9} {'t (s)':>9}"]
    for c in checks:
        unit = f" {c.unit}" if c.unit else ""
        rows.append(
            f"  {c.label + (f' ({c.unit})' if unit else ''):<40} {c.peak:>12.5g} {c.limit:>12.5g} {c.margin:>12.4g} "
            f"{100 * c.margin_rel:>8.3g}% {c.t_s:>9.4g}" + ("" if c.ok else "  <- exceeded")
        )
    return rows


def solver_words(stats: dict) -> str:
    """How the final solve went: IPOPT's iterations, or the reachability pass (with its interior point)."""
    t = stats.get("solve_s", 0)
    if stats.get("solver", "IPOPT") == "IPOPT":
        return f"{stats.get('iterations')} IPOPT iterations in {t:.3g} s"
    return f"{stats.get('solver')} and {stats.get('iterations')} interior-point iterations in {1e3 * t:.3g} ms"


def no_schedule_words(res: timing.TimingResult) -> str:
    """Why a result has no schedule to write: the least feasible duration and what binds there, else its message."""
    if res.min_duration is None or "least_time_binding" not in res.stats:
        return f"there is no schedule to write ({res.message})"
    limits = [w.split(" at the limit")[0] for w in res.stats["least_time_binding"]]
    at = f"; at that duration {', '.join(limits)} {'bind' if len(limits) > 1 else 'binds'}" if limits else ""
    return f"there is no schedule to write: the least feasible duration is {res.min_duration:.6g} s{at}"


def record(problem: problem_file.Problem, res: timing.TimingResult, rate_hz: float, samples: int | None) -> dict:
    """The JSON record of a timing result."""
    d = res.to_dict()
    unit = UNITS[res.objective]
    ini = d.get("initial")
    reduction = None
    if ini and res.objective_value is not None and ini["objective_value"]:
        reduction = 100 * (1 - res.objective_value / ini["objective_value"])
    d["objective"] = {
        "kind": res.objective,
        "value": res.objective_value,
        "unit": unit,
        "initial_value": ini["objective_value"] if ini else None,
        "reduction_vs_initial_percent": reduction,
    }
    d["problem"] = problem.to_dict()
    d["crank_table"] = None if samples is None else {"file": "crank_table.csv", "rate_hz": rate_hz, "rows": samples}
    d["versions"] = export.versions()
    return d


def render_figures(res: timing.TimingResult, limits: Any, label: str) -> dict[str, bytes]:
    """The two figures of a result as PNG bytes (``plots.timing``, at its DPI)."""
    from capaman_opt.plots import timing as timing_plots

    return {
        "timing.png": png_bytes(timing_plots.timing_figure(res, limits, label), timing_plots.DPI),
        "phase_plane.png": png_bytes(timing_plots.phase_figure(res, f"{label}: phase plane"), timing_plots.DPI),
    }


def run(args: argparse.Namespace) -> int:
    """Parse -> solve -> print -> write; returns the exit code (raises for exit 3)."""
    problem = problem_file.load(Path(args.problem))
    if excitation_problem.is_excitation(problem):
        return run_excitation(args, problem)
    tp, tr = from_problem(problem)
    line = ProgressLine(sys.stderr)
    try:
        res = timing.solve(tp, tr, progress=line)
    finally:
        line.close()
    name = problem.name
    if res.checks:
        print(f"{name}: limits on the dense resampling ({res.evaluation.traj.n} samples):")
        print("\n".join(limit_table(res.checks)))
    d = out_dir(args.out, name)
    write = res.schedule is not None and (res.optimal or args.force)
    if write:
        label = f"{name}: {res.objective}" + ("" if res.optimal else " (NOT OPTIMAL)")
        rate = problem.export.rate_hz
        ev = tp.model.evaluate(res.sample_rate(rate))
        images = render_figures(res, tp.limits, label)
        with result_dir(d) as staged:  # the table, its record and the figures: one result
            for fname, png in images.items():
                export.write_bytes(staged / fname, png)
            export.write_csv(staged / "crank_table.csv", export.trajectory_columns(ev))
            export.write_json(staged / "crank_table.json", record(problem, res, rate, ev.traj.n))
    if res.optimal:
        unit = f" {UNITS[res.objective]}" if UNITS[res.objective] else ""
        ini = res.initial
        cmp = ""
        if ini is not None and ini.objective_value:
            cmp = (
                f" (initial, {ini.label}: {ini.objective_value:.6g}{unit}, "
                f"{100 * (res.objective_value / ini.objective_value - 1):+.2f} %)"
            )
        print(f"{name}: {res.objective} = {res.objective_value:.6g}{unit}{cmp}; duration {res.duration:.6g} s; "
              + solver_words(res.stats))  # fmt: skip
        if res.binding:
            print("  binding: " + "; ".join(res.binding))
        print(f"  wrote {d / 'crank_table.csv'}, crank_table.json, timing.png, phase_plane.png")
        return 0
    if write:
        print(f'  --force: wrote {d / "crank_table.csv"} and crank_table.json marked "optimal": false')
    elif res.schedule is None:
        print(f"  no crank table written{', even with --force' if args.force else ''}: " + no_schedule_words(res))
    else:
        print("  no crank table written (use --force to write it anyway)")
    err = InfeasibleError if res.status is timing.Status.INFEASIBLE else SolverError
    raise err(res.message)


def run_excitation(args: argparse.Namespace, problem: problem_file.Problem) -> int:
    """``[objective] kind = "excitation"``: the Fourier motion best conditioned for identification -> crank table."""
    from capaman_opt.model.model import Model
    from capaman_opt.playback.excitation import optimise_excitation

    spec = excitation_problem.read_spec(problem)
    limits = problem.limits
    model = Model(problem.robot, problem.payload, problem.load)
    rate = problem.export.rate_hz
    res = optimise_excitation(model, limits, spec, rate)
    name = problem.name
    print(f"{name}: limits on the dense resampling ({res.evaluation.traj.n} samples):")
    print("\n".join(limit_table(res.checks)))
    d = out_dir(args.out, name)
    rec = {
        "objective": {"kind": "excitation", "value": res.condition_number, "unit": "",
                      "meaning": "condition number of the identification regressor on the table's samples, "
                      "columns scaled to unit Euclidean norm (capaman-opt identify's)",
                      "nlp": "max log det of the column-scaled information matrix (IPOPT)"},
        "motion": res.motion.to_dict() | {"law": "finite Fourier series per crank (Swevers et al. 1997), "
                                          "starts and ends at rest", "periods": spec.periods},
        "optimal": True, "duration_s": res.evaluation.traj.duration,
        "limits": [c.to_dict() for c in res.checks], "within_limits": res.ok,
        "starts": res.starts, "stats": res.stats, "settings": spec.__dict__,
        "crank_table": {"file": "crank_table.csv", "rate_hz": rate, "rows": res.evaluation.traj.n},
        "problem": problem.to_dict(), "versions": export.versions(),
    }  # fmt: skip
    with result_dir(d) as staged:  # the table and its record: one result
        export.write_csv(staged / "crank_table.csv", export.trajectory_columns(res.evaluation))
        export.write_json(staged / "crank_table.json", rec)
    print(f"{name}: excitation: condition number {res.condition_number:.4g} (columns scaled); duration "
          f"{res.evaluation.traj.duration:.6g} s; {spec.starts} starts in {res.stats['solve_s']:.3g} s")
    print(f"  wrote {d / 'crank_table.csv'}, crank_table.json")
    return 0
