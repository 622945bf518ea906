"""``capaman-opt playback [TABLE.csv] [--problem P.toml] [--out DIR]``: play a crank table through the drives.

Parse (problem, ``[playback]``/``[drive]``, the table) -> ``playback.play`` -> write
``DIR/playback.json``, ``DIR/played.csv``, ``DIR/played_substeps.csv`` and ``DIR/playback.png``
(and, with ``--compare-feedforward``, ``DIR/feedforward.png``; with ``--compensate N`` or
``--measured RUN.csv``, an earthquake table's ``DIR/compensated_table.csv`` and
``DIR/compensation.png``, by ``playback.compensate``). The table is TABLE, else the
problem's ``[playback] table``, else its ``[motion]`` sampled at ``[export] rate_hz``
(the table ``simulate`` would write). Default DIR: ``results/playback_<name>/``.
Exit 0, 2 (bad input), 3 (the played motion breaks a limit, passes ``max_error_deg``,
diverges, or the loop is unstable at the servo period; with compensation: the compensated
table breaks a limit, then it is not written, or its play fails).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

from capaman_opt.errors import InfeasibleError, InputError
from capaman_opt.io import export, playback_problem, problem_file
from capaman_opt.io.crank_table import read_crank_table, write_crank_table
from capaman_opt.io.result_dir import result_dir
from capaman_opt.limits import Limits, checked_summary
from capaman_opt.model.model import Model
from capaman_opt.playback import CrankTable, PlaybackResult, PlaybackSettings, play
from capaman_opt.playback.compensate import Compensation
from capaman_opt.playback.run import played_columns, substep_columns, table_from_motion

from . import out_dir
from .progress import ProgressLine

_GENERIC_STEMS = ("trajectory", "crank_table", "played")


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Declare the verb's options."""
    p = sub.add_parser("playback", help="play a crank table through PID drives with feed-forward: tracking error")
    p.add_argument("table", nargs="?", metavar="TABLE.csv",
                   help="crank table (default: [playback] table, else the problem's [motion])")  # fmt: skip
    p.add_argument("--problem", metavar="P.toml", help="problem file: [robot], [limits], [playback], [drive], ...")
    p.add_argument("--out", metavar="DIR", help="output folder (default: results/playback_<name>/)")
    p.add_argument("--servo-period", type=float, metavar="S", help="servo period in s (default: [playback])")
    p.add_argument("--feedforward", choices=("on", "off"), help="override [playback] feedforward")
    p.add_argument("--mass-error", type=float, metavar="E", help="plant mass error, e.g. 0.2 (default: [playback])")
    p.add_argument("--compare-feedforward", action="store_true",
                   help="also play with the opposite feed-forward setting; writes feedforward.png")  # fmt: skip
    p.add_argument("--compensate", type=int, metavar="N",
                   help="earthquake tables: iterate the drive table N times on the plant model until the played "
                        "platform acceleration matches the table's target; writes compensated_table.csv")  # fmt: skip
    p.add_argument("--measured", metavar="RUN.csv",
                   help="earthquake tables: one correction step from a measured run of TABLE (t_s, alpha{k}_deg) "
                        "in place of the model's play; writes compensated_table.csv")  # fmt: skip
    p.set_defaults(func=run)


def _overrides(st: PlaybackSettings, args: argparse.Namespace) -> PlaybackSettings:
    for flag, key, value in (
        ("--servo-period", "servo_period_s", args.servo_period),
        ("--feedforward", "feedforward", None if args.feedforward is None else args.feedforward == "on"),
        ("--mass-error", "mass_error", args.mass_error),
    ):
        if value is None:
            continue
        try:
            st = replace(st, **{key: value})
        except InputError as e:
            raise InputError(e.message, key=flag) from None
    return st


def _table(
    args: argparse.Namespace, problem: problem_file.Problem | None, named: Path | None, model: Model
) -> CrankTable:
    if args.table:
        return read_crank_table(args.table)
    if named is not None:
        return read_crank_table(named)
    if problem is not None and problem.motion is not None:
        if problem.motion_options.get("optimise_times"):
            raise problem.source.error("motion", "times_s", 'the times are to be optimised ("optimise"): run '
                                       "capaman-opt optimise first and play its crank_table.csv")  # fmt: skip
        return table_from_motion(problem.motion, model, problem.export.rate_hz,
                                 source=f"{problem.source.label} [motion]")  # fmt: skip
    where = f"{problem.source.label}: " if problem is not None else ""
    raise InputError(f"{where}no crank table to play: give TABLE.csv, [playback] table, or a [motion] table")


def _name(args: argparse.Namespace, problem: problem_file.Problem | None) -> str:
    if problem is not None:
        return problem.name
    p = Path(args.table)
    return p.parent.name if p.stem in _GENERIC_STEMS and p.parent.name else p.stem


def _playing(line: ProgressLine) -> Callable[[dict], None]:
    """The playback's progress events on the one progress line (long playbacks only: a short one is over
    before a line would help)."""

    def told(p: dict) -> None:
        if p["total"] >= 10000:
            text = f"  playing: {p['done']}/{p['total']} servo ticks ({100 * p['done'] / p['total']:.0f} %)"
            line.show("playback", text, final=p["done"] == p["total"])

    return told


def run(args: argparse.Namespace) -> int:
    """Parse -> play -> write; returns 0 (raises for exit 2 or 3)."""
    problem = problem_file.load(Path(args.problem)) if args.problem else None
    settings, named = playback_problem.read_settings(problem)
    settings = _overrides(settings, args)
    model = Model(problem.robot, problem.payload, problem.load) if problem is not None else Model()
    table = _table(args, problem, named, model)
    limits, limits_from = playback_problem.limits_for(problem, args.table or named)
    run_log = _measured(args)
    line = ProgressLine(sys.stderr)
    told = _playing(line)
    try:
        res = play(table, model, settings, limits, progress=told)
        other = play(table, model, replace(settings, feedforward=not settings.feedforward), limits, progress=told) \
            if args.compare_feedforward else None  # fmt: skip
        comp = _compensation(args, table, run_log, model, settings, limits, res, told)
    finally:
        line.close()
    name = _name(args, problem)
    d = out_dir(args.out, f"playback_{name}")
    rec = res.to_dict(table, problem.to_dict() if problem is not None else None, other)
    if comp is not None:
        rec["compensation"] = comp.to_dict(args.measured)
    files = _write(d, name, res, other, table.source, rec | {"versions": export.versions(), "limits_from": limits_from},
                   comp)  # fmt: skip
    print("\n".join(res.lines(name, other) + (_comp_lines(comp) if comp is not None else [])))
    for msg in res.warnings:
        print(f"  warning: {msg}", file=sys.stderr)
    for msg in res.message:
        print(f"  {msg}", file=sys.stderr)
    print(f"  wrote {d}/: {', '.join(files)}")
    if comp is not None:
        return _comp_exit(comp)
    if not res.ok:
        raise InfeasibleError(res.failure)
    return 0


def _measured(args: argparse.Namespace) -> CrankTable | None:
    """The measured run of ``--measured`` (read before anything is played), checked against the options."""
    if args.compensate is not None and args.measured:
        raise InputError("give --compensate N (iterate on the model) or --measured RUN.csv (one step), not both",
                         key="--measured")  # fmt: skip
    if args.compensate is not None and not 1 <= args.compensate <= 20:
        raise InputError(f"expected a number of iterations from 1 to 20, got {args.compensate}", key="--compensate")
    return read_crank_table(args.measured) if args.measured else None


def _compensation(args: argparse.Namespace, table: CrankTable, run_log: CrankTable | None, model: Model,
                  settings: PlaybackSettings, limits: Limits, res: PlaybackResult,
                  told: Callable[[dict], None]) -> Compensation | None:  # fmt: skip
    from capaman_opt.playback.compensate import compensate, correct_measured

    if run_log is not None:
        return correct_measured(table, run_log, model, settings, limits, told)
    if args.compensate is not None:
        return compensate(table, model, settings, limits, args.compensate, first=res, progress=told)
    return None


def _comp_lines(comp: Compensation) -> list[str]:
    out = ["  compensation (played: every substep):"]
    for e in comp.iterations:
        if "pga_ratio" in e:
            out.append(f"    {e['iteration']}: PGA ratio {e['pga_ratio']:.4f}, correlation {e['correlation']:.4f}, "
                       f"RMS error {100 * e['rms_error_rel']:.1f} %, {100 * e['sa_within_10pct']:.0f} % of Sa "
                       f"within 10 % ({e['source']})")  # fmt: skip
    out.append(f"    compensated table checked: {checked_summary(comp.checks)}")
    return out


def _comp_exit(comp: Compensation) -> int:
    if not comp.within_limits:
        bad = [c for c in comp.checks if not c.ok]
        c = bad[0]
        raise InfeasibleError(f"the compensated table breaks its limits ({c.label}: {c.peak:.6g} {c.unit} against "
                              f"{c.limit:.6g} {c.unit} at t = {c.t_s:.6g} s); compensated_table.csv not written")
    if not comp.last.ok:
        raise InfeasibleError(f"the compensated table plays with: {comp.last.failure}")
    return 0


def _write(d: Path, name: str, res: PlaybackResult, other: PlaybackResult | None, source: str, rec: dict,
           comp: Compensation | None = None) -> list[str]:  # fmt: skip
    """playback.png (feedforward.png), played.csv, played_substeps.csv and playback.json (compensation.png and
    compensated_table.csv) as one result; returns the files' names."""
    from capaman_opt.plots import playback as plots

    files = ["playback.json", "played.csv", "played_substeps.csv", "playback.png"]
    with result_dir(d) as staged:  # a failure part way leaves DIR's previous result as it was
        export.save_figure(staged / "playback.png", lambda: plots.playback_figure(res, f"{name}: playback of {source}"))
        if other is not None:
            on, off = (res, other) if res.settings.feedforward else (other, res)
            export.save_figure(staged / "feedforward.png",
                               lambda: plots.feedforward_figure(on, off, f"{name}: feed-forward"))  # fmt: skip
            files.append("feedforward.png")
        export.write_csv(staged / "played.csv", played_columns(res), blank_nan=("t_record_s",))
        export.write_csv(staged / "played_substeps.csv", substep_columns(res), blank_nan=("t_record_s",))
        if comp is not None:
            export.save_figure(staged / "compensation.png",
                               lambda: plots.compensation_figure(comp, f"{name}: compensation of {source}"))
            files.append("compensation.png")
            if comp.within_limits:
                write_crank_table(staged / "compensated_table.csv", comp.columns)
                files.append("compensated_table.csv")
        export.write_json(staged / "playback.json", rec)
    return files
