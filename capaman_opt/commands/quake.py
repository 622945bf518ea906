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

from capaman_opt.plots import png_bytes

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


def _draw(figs: dict[str, Callable[[], Any]]) -> dict[str, bytes]:
    """Each figure drawn to PNG bytes (matplotlib Figures, no pyplot state to close), in order."""
    return {fname: png_bytes(make(), 110) for fname, make in figs.items()}


def _save(d: Path, images: dict[str, bytes]) -> list[str]:
    """Write PNG bytes into ``d`` (a result's staging folder), each file atomically; returns their names."""
    from capaman_opt.io import export

    for fname, data in images.items():
        export.write_bytes(d / fname, data)
    return list(images)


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


def run_check(args: argparse.Namespace) -> int:
    """``quake check``: parse -> check (+ scale searches) -> figures -> write; returns the exit code.

    The check, the export grid's check and both searches run here, one after the other
    (``runs.run_check``); then the figures are drawn and the crank table (when feasible), the
    figures and report.json written as one result (``result_dir``).
    """
    from capaman_opt.io import export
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
    report = run.report
    title = f"{job.name}: L = {job.similitude.resolved_length_scale():.4g}, T = {run.target.time_scale:.4g}"
    images = _check_figures(run.target, run.check, report, title)
    report["elapsed_s"] = time.perf_counter() - t_start
    with result_dir(d) as staged:
        written = _save(staged, images)
        if report["feasible"] and run.table is not None:
            report["crank_table"] = runs.table_report(run.table, job.export_rate_hz)
            cols = export.trajectory_columns(run.table.evaluation)
            cols["t_record_s"] = run.table.target.t_record
            export.write_csv(staged / "crank_table.csv", cols, blank_nan=("t_record_s",))
            written.append("crank_table.csv")
        else:
            report["crank_table"] = None
        report["files"] = ["report.json", *written]
        report["versions"] = export.versions()
        export.write_json(staged / "report.json", report)
    _print_check(job.name, report, d, checked=_checked(run.check.checks))
    return 0 if report["feasible"] else 3


FIT_FIGURES = ("tracking.png", "torque_speed.png", "spectra.png", "parasitic_rotation.png", "peer_displacement.png")


def _check_figures(target: Any, qc: Any, report: dict, title: str) -> dict[str, bytes]:
    """The check's figures as PNG bytes."""
    from capaman_opt.plots import peer as peer_plots
    from capaman_opt.plots import quake as quake_plots

    return _draw({
        "tracking.png": lambda: quake_plots.tracking(target, qc.evaluation, qc.valid, qc.violations, title),
        "torque_speed.png": lambda: quake_plots.torque_speed(qc, title),
        "parasitic_rotation.png": lambda: quake_plots.rotation(qc, title),
        **peer_plots.figures(target, peer_plots.read(report), title),
    })  # fmt: skip


def _fmt(v: Any, unit: str = "") -> str:
    if v is None:
        return "-"
    if isinstance(v, float) and not math.isfinite(v):
        return "inf"
    u = f" {unit}" if unit else ""
    return f"{v:.4g}{u}"


def _checked(checks: list) -> str:
    """What was checked, as ``simulate`` says it (``limits.checked_summary``)."""
    from capaman_opt.limits import checked_summary

    return checked_summary(checks)


def _print_check(name: str, r: dict, d: Path, checked: str | None = None) -> None:
    from capaman_opt.ground_motion.losses import processing_lines

    sim = r["similitude"]
    axes = ", ".join(f"{a} <- {c}" for a, c in r["axes"].items())
    word = "FEASIBLE" if r["feasible"] else "NOT FEASIBLE"
    print(
        f"{name}: {word} at length scale {sim['length_scale']:.4g}, time scale {sim['time_scale']:.4g} "
        f"({axes}; {r['target']['samples']} samples, {r['target']['duration_s']:.4g} s of table time)"
    )
    h = r["home"]
    print(
        f"  home: alpha = {h['alpha_deg'][0]:.2f}, {h['alpha_deg'][1]:.2f}, {h['alpha_deg'][2]:.2f} deg ({h['how']}), "
        f"z = {h['pose']['z_m'] * 1e3:.2f} mm, theta = {h['pose']['theta_deg']:.2f} deg"
    )
    for v in r["verdict"]:
        print(f"  - {v}")
    if checked is not None:
        print(f"  checked: {checked}")
    print(f"  {'limit':<13}{'crank':>6}{'peak':>14}{'limit':>14}{'margin':>13}{'t (s)':>10}{'record t (s)':>14}")
    for name, e in r["limits"].items():
        if not e.get("checked"):
            continue
        rel = e.get("margin_rel")
        if rel is None or not math.isfinite(rel):
            rel_s = "-"
        else:
            rel_s = "ample" if rel >= 100 else (f"{rel * 100:.3g} %" if rel > -100 else f"{rel * 100:.2e} %")
        print(
            f"  {name:<13}{e['crank'] if e['crank'] else '-':>6}{_fmt(e['peak'], e['unit']):>14}"
            f"{_fmt(e['limit'], e['unit']):>14}{rel_s:>13}{_fmt(e['t_s']):>10}{_fmt(e['t_record_s']):>14}"
            f"{'' if e['ok'] else '  VIOLATED'}"
        )
    p = r["parasitic_rotation"]
    print(
        "  parasitic rotation (from home): "
        + "; ".join(f"{k[:-4]} peak {_fmt(v['peak'], 'deg')}, RMS {_fmt(v['rms'], 'deg')}" for k, v in p.items())
    )
    for ln in processing_lines(r):
        print(ln)
    for k, label in (("max_length_scale", "max length scale"), ("min_time_scale", "min time scale")):
        v = r.get(k)
        why = r.get(f"{k}_reason")
        print(f"  {label}: {_fmt(v)}" + (f" ({why})" if why else ""))
    print(f"  wrote {d}/: {', '.join(r['files'])}")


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
    """``quake fit``: parse -> best feasible reproduction -> figures -> write; returns the exit code.

    The crank table (unless the fit may not be played and no ``--force``), the figures and
    report.json are written as one result (``result_dir``).
    """
    from capaman_opt.ground_motion.losses import processing_lines
    from capaman_opt.io import export
    from capaman_opt.io.result_dir import result_dir
    from capaman_opt.quake import fit as quake_fit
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
    res, target, report = run.result, run.target, run.report
    ev = res.evaluation
    report["elapsed_s"] = time.perf_counter() - t_start
    d = out_dir(args.out, f"{job.name}_fit" if not args.out else job.name)
    title = f"{job.name} fit: L = {target.length_scale:.4g}, T = {target.time_scale:.4g}"
    periods = quake_fit.spectrum_periods(res, target)
    from capaman_opt.plots import peer as peer_plots
    from capaman_opt.plots import quake as quake_plots

    images = _draw({
        "torque_speed.png": lambda: quake_plots.torque_speed_ev(ev, res.checks, job.limits, target, title),
        "tracking.png": lambda: quake_plots.tracking(target, ev, None, [], title),
        "parasitic_rotation.png": lambda: quake_plots.rotation_ev(ev, target, title),
        "spectra.png": lambda: quake_plots.spectra(target, ev, periods, title),
        **peer_plots.figures(target, job.peer, title),
    })  # fmt: skip
    why = _fit_unfit(res, report)
    with result_dir(d) as staged:
        table = _fit_table(staged, run, why, args.force)
        figs = _save(staged, {k: images[k] for k in FIT_FIGURES if k in images})
        report["files"] = ["report.json", *table, *figs]
        report["versions"] = export.versions()
        export.write_json(staged / "report.json", report)
    print(f"{job.name}: fit {res.status} ({'optimal' if res.optimal else 'not optimal'}): {res.message}")
    for ax, fd in (res.fidelity or {}).items():
        rel = fd.get("rms_error_rel")
        print(
            f"  {ax}: PGA ratio {_fmt(fd.get('pga_ratio'))}, RMS error {_fmt(fd.get('rms_error'), 'm/s^2')} "
            f"({_fmt(100 * rel if rel is not None else None)} %), correlation {_fmt(fd.get('correlation'))}"
        )
    for v in report["verdict"]:
        print(f"  - {v}")
    print(f"  checked: {_checked(res.checks)}")
    for ln in processing_lines(report):
        print(ln)
    if why and table:
        print(f"  --force: wrote crank_table.csv although {why} (report.json crank_table.forced = true)")
    elif why:
        print(f"  no crank table written: {why}; --force writes it anyway, marked in report.json")
    print(f"  wrote {d}/: {', '.join(report['files'])}")
    return 0 if res.optimal and report["within_limits"] else 3


def _fit_table(d: Path, run: runs.FitRun, why: str, force: bool) -> list[str]:
    """Write the fit's crank table into ``d`` (the result's staging folder) unless ``why`` (and no
    ``force``). Returns the file written (or none) and says so in the report's ``crank_table``."""
    from capaman_opt.io import export

    table = ["crank_table.csv"] if not why or force else []
    if table:
        cols = export.trajectory_columns(run.table)
        cols["t_record_s"] = run.table_t_record
        export.write_csv(d / "crank_table.csv", cols, blank_nan=("t_record_s",))
    run.report["crank_table"].update({"written": bool(table), "not_written_because": why or None})
    if why and table:
        run.report["crank_table"]["forced"] = True
    return table


def _fit_unfit(res: Any, report: dict) -> str:
    """Why the fit's table must not be played as it is ("" when it may): not converged, or a limit broken."""
    why = []
    if not res.optimal:
        why.append(f"the fit did not converge ({res.status})")
    if not report["within_limits"]:
        why.append("the fitted motion breaks a limit")
    elif not report["crank_table"].get("within_limits", True):
        why.append(f"the table at {report['crank_table']['rate_hz']:g} Hz breaks a limit")
    return " and ".join(why)
