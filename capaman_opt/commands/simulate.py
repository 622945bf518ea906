"""``capaman-opt simulate [PROBLEM.toml] [--out DIR]``: evaluate a crank motion and write it out.

Writes ``DIR/trajectory.csv`` (the model issue's columns), ``DIR/summary.json``
(the problem as parsed, peaks of every column, limit margins, versions) and
``DIR/fig4.png`` (the paper's Fig. 4 layout). Default DIR: ``results/<name>/``.
Without PROBLEM it runs the packaged default, the paper's example.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from capaman_opt.commands import default_problem_path, out_dir
from capaman_opt.errors import InputError

if TYPE_CHECKING:  # problem_file loads in ``run`` only (``--help`` stays light)
    from capaman_opt.io import problem_file


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Declare the verb's options."""
    p = sub.add_parser("simulate", help="evaluate a crank motion: torques, pose, strokes, Fig. 4")
    p.add_argument("problem", nargs="?", help="problem file (default: the paper's example, packaged)")
    p.add_argument("--out", metavar="DIR", help="output folder (default: results/<problem name>/)")
    p.add_argument("--rate", type=float, metavar="HZ", help="sampling rate (default: [export] rate_hz)")
    p.set_defaults(func=run)


def _problem(args: argparse.Namespace) -> problem_file.Problem:
    """The problem file (or the packaged default), checked for what ``simulate`` needs."""
    from capaman_opt.io import problem_file

    problem = problem_file.load(Path(args.problem) if args.problem else default_problem_path())
    if args.rate is not None and not args.rate > 0:
        raise InputError(f"expected a positive rate in Hz, got {args.rate}", key="--rate")
    if problem.motion is None:
        raise problem.source.error(None, None, "no [motion] table: nothing to simulate")
    if problem.motion_options.get("optimise_times"):
        raise problem.source.error(
            "motion", "times_s", '"optimise" asks for an optimisation: use `capaman-opt optimise`'
        )
    return problem


def run(args: argparse.Namespace) -> int:
    """Parse -> simulate -> write; returns the exit code."""
    # The heavy modules load here, not at import: `capaman-opt --help` must start fast.
    from capaman_opt.io import export
    from capaman_opt.io.result_dir import result_dir
    from capaman_opt.limits import checked_summary, describe_violation, violations
    from capaman_opt.model import Model
    from capaman_opt.plots import simulate as plots
    from capaman_opt.simulate import simulate

    problem = _problem(args)
    model = Model(problem.robot, problem.payload, problem.load)
    # Without [limits], the machine's structural limits are still checked, at their defaults.
    limits = problem.limits  # the problem's [limits] over the package's defaults (Limits.resolved)
    rate = args.rate or problem.export.rate_hz
    sim = simulate(problem.motion, model, limits, rate_hz=rate)
    ev = sim.evaluation
    cols = export.trajectory_columns(ev)
    summary = sim.to_dict(problem.to_dict(), rate, export.peaks(cols)) | {"versions": export.versions()}
    d = out_dir(args.out, problem.name)
    with result_dir(d) as staged:  # a failure part way leaves DIR's previous result as it was
        export.save_figure(staged / "fig4.png", lambda: plots.fig4(ev, f"{problem.name}: crank motion", problem.limits))
        export.write_csv(staged / "trajectory.csv", cols)
        export.write_json(staged / "summary.json", summary)
    print(
        f"{problem.name}: {ev.traj.n} samples over {ev.traj.duration:g} s; peak |tau| = "
        f"{abs(ev.tau).max():.4f} N m; wrote {d / 'trajectory.csv'}, summary.json, fig4.png"
    )
    print(f"  checked: {checked_summary(sim.checks)}")
    for c in violations(sim.checks):
        print(f"  warning: {describe_violation(c)}", file=sys.stderr)
    return 0
