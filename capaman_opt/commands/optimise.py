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
from collections.abc import Callable
from pathlib import Path
from typing import Any

from capaman_opt import timing
from capaman_opt.commands.progress import ProgressLine
from capaman_opt.errors import InfeasibleError, SolverError
from capaman_opt.io import excitation_problem, export, problem_file
from capaman_opt.io.crank_table import crank_table_columns, write_crank_table
from capaman_opt.io.result_dir import result_dir
from capaman_opt.io.timing_problem import from_problem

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


def figures(res: timing.TimingResult, limits: Any, label: str) -> dict[str, Callable[[], Any]]:
    """The two figures of a result, each by its file name (``plots.timing``)."""
    from capaman_opt.plots import timing as timing_plots

    return {"timing.png": lambda: timing_plots.timing_figure(res, limits, label),
            "phase_plane.png": lambda: timing_plots.phase_figure(res, f"{label}: phase plane")}  # fmt: skip


def reserved(problem: problem_file.Problem) -> dict:
    """The record's ``feedback_reserve`` (and its screen line) when the problem keeps one; {} otherwise."""
    rec = problem.limits.reserve_record()
    if rec:
        planned = ", ".join(f"{k} {v:.4g}" for k, v in rec["planned"].items())
        print(f"{problem.name}: planned within {planned} (feedback_reserve {rec['fraction']:g})")
    return {"feedback_reserve": rec} if rec else {}


def run(args: argparse.Namespace) -> int:
    """Parse -> solve -> print -> write; returns the exit code (raises for exit 3)."""
    problem = problem_file.load(Path(args.problem))
    if excitation_problem.is_excitation(problem):
        return run_excitation(args, problem)
    tp, tr = from_problem(problem)
    reserve = reserved(problem)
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
    if res.writable(args.force):
        label = f"{name}: {res.objective}" + ("" if res.optimal else " (NOT OPTIMAL)")
        rate = problem.export.rate_hz
        ev = tp.model.evaluate(res.sample_rate(rate))
        rec = res.to_record(problem.to_dict(), rate, ev.traj.n) | reserve | {"versions": export.versions()}
        from capaman_opt.plots.timing import DPI  # matplotlib loads only when there is something to draw

        with result_dir(d) as staged:  # the table, its record and the figures: one result
            for fname, draw in figures(res, tp.limits, label).items():
                export.save_figure(staged / fname, draw, DPI)
            write_crank_table(staged / "crank_table.csv", crank_table_columns(ev))
            export.write_json(staged / "crank_table.json", rec)
    if res.optimal:
        print("\n".join(res.lines(name)))
        print(f"  wrote {d / 'crank_table.csv'}, crank_table.json, timing.png, phase_plane.png")
        return 0
    if res.writable(args.force):
        print(f'  --force: wrote {d / "crank_table.csv"} and crank_table.json marked "optimal": false')
    else:
        print("  " + res.why_not(args.force))
    err = InfeasibleError if res.status is timing.Status.INFEASIBLE else SolverError
    raise err(res.message)


def run_excitation(args: argparse.Namespace, problem: problem_file.Problem) -> int:
    """``[objective] kind = "excitation"``: the Fourier motion best conditioned for identification -> crank table."""
    from capaman_opt.model.model import Model
    from capaman_opt.playback.excitation import optimise_excitation

    spec = excitation_problem.read_spec(problem)
    limits = problem.limits.planned()  # the feedback reserve is kept free of the plan
    reserve = reserved(problem)
    model = Model(problem.robot, problem.payload, problem.load)
    rate = problem.export.rate_hz
    res = optimise_excitation(model, limits, spec, rate)
    name = problem.name
    print(f"{name}: limits on the dense resampling ({res.evaluation.traj.n} samples):")
    print("\n".join(limit_table(res.checks)))
    d = out_dir(args.out, name)
    rec = res.to_dict(spec, rate, problem.to_dict()) | reserve | {"versions": export.versions()}
    with result_dir(d) as staged:  # the table and its record: one result
        write_crank_table(staged / "crank_table.csv", crank_table_columns(res.evaluation))
        export.write_json(staged / "crank_table.json", rec)
    print(f"{name}: excitation: condition number {res.condition_number:.4g} (columns scaled); duration "
          f"{res.evaluation.traj.duration:.6g} s; {spec.starts} starts in {res.stats['solve_s']:.3g} s")
    print(f"  wrote {d / 'crank_table.csv'}, crank_table.json")
    return 0
