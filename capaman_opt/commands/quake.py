"""``capaman-opt quake check|fit RECORD... [--axes ...] [--length-scale L] [--time-scale T] [--problem P] [--out DIR]``.

``check``: can the table reproduce the record at this scale? IK along the whole
record, inverse dynamics, every limit and the DK validity margin on every sample,
plus the largest feasible length scale and the fastest feasible time scale.
Writes ``DIR/report.json``, the figures, and ``DIR/crank_table.csv`` when feasible.
Exit 0 feasible, 3 infeasible, 2 bad input.

``fit``: the best feasible reproduction (``capaman_opt.quake.fit``); writes the fitted
crank table, report.json with the fidelity figures, and the figures including target
vs reproduced spectra. Exit 0 when the fit converged within every limit, 3 otherwise,
2 bad input. A fit that did not converge, or whose table breaks a limit, writes no
crank table (it says why) unless ``--force``, which marks it in report.json.

Each verb is parse -> ``io.quake_problem.read`` -> ``quake.runs`` -> ``io.export``; the
problem-file tables read ([quake], [quake.fit], [processing]) are described in
``io.quake_problem``. The long steps say how far they are on stderr (``progress``: the
IK over the record, each search step with its bracket; the fit's build, window k of n,
IPOPT's iteration, objective, infeasibility and an ETA). Each runs its steps one after the
other in this process, then draws the figures and writes every file as one result
(``io.result_dir``: a failure part way leaves the folder's previous result as it was).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from . import out_dir, quake_survey
from .progress import ProgressLine, ipopt_text
from .quake_options import add_record_options, option_values

if TYPE_CHECKING:  # the cores are imported by the verbs that run them (``--help`` stays light)
    from capaman_opt.quake import runs


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Declare the verb, its sub-verbs and their options."""
    p = sub.add_parser("quake", help="earthquake records on the table: feasibility check, best feasible fit")
    qs = p.add_subparsers(dest="quake_verb", metavar="SUBVERB")
    c = qs.add_parser("check", help="can the table reproduce the record? every limit on every sample")
    _common(c)
    c.add_argument("--no-search", action="store_true", help="skip the max_length_scale / min_time_scale searches")
    c.set_defaults(func=run_check)
    f = qs.add_parser("fit", help="best feasible reproduction (optimal control) when the record is not feasible")
    _common(f)
    f.add_argument("--force", action="store_true",
                   help="write the crank table even when the fit did not converge or breaks a limit")  # fmt: skip
    f.set_defaults(func=run_fit)
    quake_survey.add_parser(qs)
    p.set_defaults(func=_missing_subverb, quake_parser=p)


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("records", nargs="*", metavar="RECORD", help="record files (AT2, V2, CSV); default: [quake] records")
    p.add_argument("--problem", metavar="P.toml", help="problem file: [robot], [limits], [export], [quake], ...")
    p.add_argument("--out", metavar="DIR", help="output folder (default results/<name>/)")
    add_record_options(p)


def _missing_subverb(args: argparse.Namespace) -> int:
    args.quake_parser.print_help(sys.stderr)
    return 2


def _job(args: argparse.Namespace) -> runs.QuakeJob:
    from capaman_opt.io import quake_problem

    opts = quake_problem.Options(records=list(args.records or []), problem=args.problem, **option_values(args))
    return quake_problem.read(opts)


def _save(d: Path, figs: dict[str, Callable[[], Any]]) -> None:
    """Draw each figure into ``d`` (a result's staging folder) as PNG, by its file name."""
    from capaman_opt.io import export

    for fname, draw in figs.items():
        export.save_figure(d / fname, draw)


def _check_text(info: dict) -> tuple[str, str, bool]:
    """(phase, text, final) of a ``quake check`` progress dict (IK over the record, a search step)."""
    phase = info.get("phase", "")
    if phase in ("check", "table"):
        where = "the record" if phase == "check" else "the export grid"
        done, total = info["done"], info["total"]
        return phase, f"  IK over {where}: {done}/{total} samples", done >= total
    word = "max length scale" if phase == "length_scale" else "min time scale"
    if info.get("final"):
        return phase, f"  {word}: {_fmt(info.get('value'))} after {info['trials']} steps", True
    br = info.get("bracket")
    bracket = f", bracket {br[0]:.6g} .. {br[1]:.6g}" if br else ""
    verdict = "feasible" if info["feasible"] else "infeasible"
    return phase, f"  {word}: step {info['trial']}, {info['scale']:.6g} {verdict}{bracket}", False


def _write_table(path: Path, ev: Any, t_record: Any) -> None:
    """The crank table: the simulate columns of ``ev`` and the record time of each row (blank on the ramp)."""
    from capaman_opt.io.crank_table import crank_table_columns, write_crank_table

    write_crank_table(path, crank_table_columns(ev, t_record))


def _write_report(path: Path, report: dict) -> None:
    from capaman_opt.io import export

    export.write_json(path, report | {"versions": export.versions()})


def run_check(args: argparse.Namespace) -> int:
    """``quake check``: parse -> ``runs.run_check`` (check, export grid, searches) -> figures -> write.

    The crank table (when feasible), the figures and report.json are written as one result (``result_dir``).
    """
    from capaman_opt.io.result_dir import result_dir
    from capaman_opt.quake import runs

    job = _job(args)
    t_start = time.perf_counter()
    d = out_dir(args.out, job.name)
    line = ProgressLine(sys.stderr)

    def show(info: dict) -> None:
        phase, text, final = _check_text(info)
        line.show(phase, text, final=final)

    try:
        run = runs.run_check(job, progress=show)
    finally:
        line.close()
    title = f"{job.name}: L = {job.similitude.resolved_length_scale():.4g}, T = {run.target.time_scale:.4g}"
    images = _check_figures(run.target, run.check, run.report, title)
    run.complete(time.perf_counter() - t_start, list(images), job.export_rate_hz)
    with result_dir(d) as staged:
        _save(staged, images)
        if run.table_written:
            _write_table(staged / "crank_table.csv", run.table.evaluation, run.table.target.t_record)
        _write_report(staged / "report.json", run.report)
    print("\n".join(run.lines(job.name, d)))
    return run.exit_code


FIT_FIGURES = ("tracking.png", "torque_speed.png", "spectra.png", "parasitic_rotation.png", "peer_displacement.png")


def _check_figures(target: Any, qc: Any, report: dict, title: str) -> dict[str, Callable[[], Any]]:
    """The check's figures, each by its file name."""
    from capaman_opt.plots import peer as peer_plots
    from capaman_opt.plots import quake as quake_plots

    return {
        "tracking.png": lambda: quake_plots.tracking(target, qc.evaluation, qc.valid, qc.violations, title),
        "torque_speed.png": lambda: quake_plots.torque_speed(qc, title),
        "parasitic_rotation.png": lambda: quake_plots.rotation(qc, title),
        **peer_plots.figures(target, peer_plots.read(report), title),
    }  # fmt: skip


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    return "inf" if isinstance(v, float) and not math.isfinite(v) else f"{v:.4g}"


class _FitProgress:
    """``quake fit`` progress: the build, then window k of n with IPOPT's iteration, objective,
    infeasibility and an ETA from the windows done so far; one plain line per window off a terminal."""

    def __init__(self, line: ProgressLine, clock: Callable[[], float] = time.monotonic) -> None:
        self.line, self.clock = line, clock
        self.t0: float | None = None
        self.t_win = clock()
        self.done = 0

    def eta(self, n: int) -> str:
        """The time left: the windows done so far at their mean time, less this window's time so far."""
        if self.t0 is None or not self.done:
            return ""
        per = (self.t_win - self.t0) / self.done
        return f"  ETA {max(0.0, per * (n - self.done) - (self.clock() - self.t_win)):.0f} s"

    def notify(self, info: dict) -> None:
        """A stage of the fit (``fit(notify=...)``)."""
        if info.get("stage") == "build":
            text = f"  building the window NLP ({info['n_windows']} window(s) of {info['nodes']} nodes)"
            self.line.show("build", text, final=True)
        elif info.get("stage") == "solve":
            self.t0 = self.t_win = self.clock()
        elif info.get("stage") == "check":
            self.line.show("check", f"  dense check of the fitted motion ({info['samples']} samples)", final=True)

    def iteration(self, info: dict) -> None:
        """An IPOPT iteration (``phase``: "window k/n")."""
        n = int(str(info["phase"]).rsplit("/", 1)[-1]) if "/" in str(info["phase"]) else 1
        self.line.show(str(info["phase"]), ipopt_text(info) + self.eta(n))

    def window(self, w: dict) -> None:
        """A window done (``fit(progress=...)``)."""
        self.done = int(w.get("window", 0)) + 1
        n = int(w.get("n_windows") or 1)
        text = (
            f"  window {self.done}/{n}: t = {_fmt(w.get('t_start_s'))} .. {_fmt(w.get('t_end_s'))} s, "
            f"{w.get('iterations')} iterations, {w.get('return_status')}, {w.get('solve_time_s', 0.0):.2f} s"
        )
        self.t_win = self.clock()
        self.line.show(f"window {self.done}/{n}", text + self.eta(n), final=True)


def run_fit(args: argparse.Namespace) -> int:
    """``quake fit``: parse -> ``runs.run_fit`` (best feasible reproduction) -> figures -> write.

    The crank table (unless ``run.writable(--force)`` says no), the figures and report.json are
    written as one result (``result_dir``).
    """
    from capaman_opt.io.result_dir import result_dir
    from capaman_opt.quake import runs
    from capaman_opt.quake.fit.kernel import allow_background_compile

    allow_background_compile()  # the next fit on this machine finds the faster Hessian kernel
    job = _job(args)
    t_start = time.perf_counter()
    line = ProgressLine(sys.stderr)
    fp = _FitProgress(line)
    try:
        run = runs.run_fit(job, progress=fp.window, iterations=fp.iteration, notify=fp.notify)
    finally:
        line.close()
    elapsed = time.perf_counter() - t_start
    d = out_dir(args.out, f"{job.name}_fit" if not args.out else job.name)
    images = _fit_figures(job, run)
    run.complete(elapsed, list(images), args.force)
    with result_dir(d) as staged:
        if run.writable(args.force):
            _write_table(staged / "crank_table.csv", run.table, run.table_t_record)
        _save(staged, images)
        _write_report(staged / "report.json", run.report)
    print("\n".join(run.lines(job.name, d)))
    return run.exit_code


def _fit_figures(job: runs.QuakeJob, run: runs.FitRun) -> dict[str, Callable[[], Any]]:
    """The fit's figures, each by its file name, in the order of ``FIT_FIGURES``."""
    from capaman_opt.plots import peer as peer_plots
    from capaman_opt.plots import quake as quake_plots
    from capaman_opt.quake import fit as quake_fit

    res, target, ev = run.result, run.target, run.result.evaluation
    title = f"{job.name} fit: L = {target.length_scale:.4g}, T = {target.time_scale:.4g}"
    periods = quake_fit.spectrum_periods(res, target)
    images = {
        "torque_speed.png": lambda: quake_plots.torque_speed_ev(ev, res.checks, job.limits, target, title),
        "tracking.png": lambda: quake_plots.tracking(target, ev, None, [], title),
        "parasitic_rotation.png": lambda: quake_plots.rotation_ev(ev, target, title),
        "spectra.png": lambda: quake_plots.spectra(target, ev, periods, title),
        **peer_plots.figures(target, job.peer, title),
    }  # fmt: skip
    return {k: images[k] for k in FIT_FIGURES if k in images}
