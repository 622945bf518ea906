"""``capaman-opt identify LOG.csv [--problem P.toml] [--validate LOG2.csv] [--out DIR]``: learn the machine's
moving mass, its inertia and the cranks' friction from a logged run.

Read the log (``t_s, alpha{k}_deg, tau{k}_Nm``; playback's ``played.csv`` too) -> smooth the angles
(``playback.identify.smooth``) -> least squares on the AD regressor (``playback.identify.identify``) ->
write ``DIR/identification.json``, ``DIR/identified.toml`` (``[robot]``, ``[payload]``,
``[playback.friction]`` that every verb reads) and ``DIR/torque_fit.png``. Default DIR:
``results/<log stem>_identify/``. Exit 0, 2 (bad input: file, line and column named), 3 (the data
excite nothing identifiable).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from capaman_opt.io import export, playback_problem, problem_file
from capaman_opt.io.result_dir import result_dir
from capaman_opt.model.params import Robot
from capaman_opt.playback import identify as idf

from . import out_dir


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Declare the verb's options."""
    p = sub.add_parser("identify", help="identify moving mass, inertia and friction from a logged run")
    p.add_argument("log", metavar="LOG.csv", help="log: t_s, alpha{k}_deg, tau{k}_Nm (or playback's played.csv)")
    p.add_argument("--problem", metavar="P.toml", help="problem file: [robot], [payload], [load], [playback.friction]")
    p.add_argument("--validate", metavar="LOG2.csv", help="a second log to check the identified model's torque on")
    p.add_argument("--out", metavar="DIR", help="output folder (default: results/<log stem>_identify/)")
    p.add_argument("--window", type=float, default=idf.DEFAULT_WINDOW_S, metavar="S",
                   help=f"Savitzky-Golay window in s (default {idf.DEFAULT_WINDOW_S:g})")  # fmt: skip
    p.set_defaults(func=run)


def _stem(path: str) -> str:
    p = Path(path)
    return p.parent.name if p.stem in ("played", "log") and p.parent.name else p.stem


def run(args: argparse.Namespace) -> int:
    """Parse -> ``playback.identify.identify_run`` -> write; returns 0 (raises for exit 2 or 3)."""
    problem = problem_file.load(Path(args.problem)) if args.problem else None
    settings, _ = playback_problem.read_settings(problem)
    robot = problem.robot if problem is not None else Robot()
    payload = problem.payload if problem is not None else None
    load = problem.load if problem is not None else None
    res = idf.identify_run(args.log, args.validate, robot, payload, load, settings.friction, args.window,
                           problem.to_dict() if problem is not None else None)  # fmt: skip
    d = out_dir(args.out, f"{_stem(args.log)}_identify")
    from capaman_opt.plots import identify as plots

    with result_dir(d) as staged:  # the three files: one result
        export.save_figure(
            staged / "torque_fit.png", lambda: plots.torque_fit_figure(res.fits, "identified model: torque fit")
        )
        with export.atomic_open(staged / "identified.toml") as fh:
            fh.write(res.toml())
        export.write_json(staged / "identification.json", res.to_dict() | {"versions": export.versions()})
    print("\n".join(res.lines(_stem(args.log))))
    print(f"  wrote {d}/: identification.json, identified.toml, torque_fit.png")
    return 0
