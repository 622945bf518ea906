"""``capaman-opt quake check|fit RECORD... [--axes ...] [--length-scale L] [--time-scale T] [--problem P] [--out DIR]``.

``check``: can the table reproduce the record at this scale? IK along the whole
record, inverse dynamics, every limit and the DK validity margin on every sample,
plus the largest feasible length scale and the fastest feasible time scale.
Writes ``DIR/report.json``, the figures, and ``DIR/crank_table.csv`` when feasible.
Exit 0 feasible, 3 infeasible, 2 bad input.

``fit``: the best feasible reproduction (``capaman_opt.quake.fit``); writes the fitted
crank table, report.json with the fidelity figures, and the figures including target
vs reproduced spectra. Exit 0 when the fit converged within every limit, 3 otherwise,
2 bad input.

Each verb is parse -> ``io.quake_problem.read`` -> ``quake.runs`` -> ``io.export``; the
problem-file tables read ([quake], [quake.fit], [processing]) are described in
``io.quake_problem``.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from typing import Any

from capaman_opt.io import export, quake_problem
from capaman_opt.plots import quake as quake_plots
from capaman_opt.quake import fit as quake_fit
from capaman_opt.quake import runs

from . import out_dir, quake_survey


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
    f.set_defaults(func=run_fit)
    quake_survey.add_parser(qs)
    p.set_defaults(func=_missing_subverb, quake_parser=p)


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("records", nargs="*", metavar="RECORD", help="record files (AT2, V2, CSV); default: [quake] records")
    p.add_argument("--axes", help="axis of each component, e.g. x,y,z ('-' skips one); default: by component name")
    p.add_argument("--length-scale", metavar="L", help="table length / ground length (default 1)")
    p.add_argument("--time-scale", metavar="T", help="table time / record time (default sqrt(L))")
    p.add_argument("--amplitude-scale", metavar="A", help="acceleration factor instead of L (L = A T^2, T = 1)")
    p.add_argument("--problem", metavar="P.toml", help="problem file: [robot], [limits], [export], [quake], ...")
    p.add_argument("--out", metavar="DIR", help="output folder (default results/<name>/)")
    p.add_argument("--units", help="acceleration unit of CSV records without one (g, m/s^2, cm/s^2)")
    p.add_argument("--rate", metavar="HZ", help="solve rate in table time (default: the record's own samples)")
    p.add_argument("--home-alpha-deg", metavar="A", help="home crank angle(s), one or a1,a2,a3 (default: chosen)")
    p.add_argument("--record-window", metavar="T0,T1", help="keep record time T0..T1 s only")


def _missing_subverb(args: argparse.Namespace) -> int:
    args.quake_parser.print_help(sys.stderr)
    return 2


def _job(args: argparse.Namespace) -> runs.QuakeJob:
    opts = quake_problem.Options(
        records=list(args.records or []), problem=args.problem, axes=args.axes, length_scale=args.length_scale,
        time_scale=args.time_scale, amplitude_scale=args.amplitude_scale, units=args.units, rate=args.rate,
        home_alpha_deg=args.home_alpha_deg, record_window=args.record_window,
        no_search=bool(getattr(args, "no_search", False)),
    )  # fmt: skip
    return quake_problem.read(opts)


def _figures(d: Path, figs: dict) -> list[str]:
    # Figures first: a plotting failure then leaves DIR untouched.
    for fname, draw in figs.items():
        export.save_figure(d / fname, draw)
    return list(figs)


def run_check(args: argparse.Namespace) -> int:
    """``quake check``: parse -> check (+ scale searches) -> write; returns the exit code."""
    job = _job(args)
    t_start = time.perf_counter()
    run = runs.run_check(job)
    report, qc, target = run.report, run.check, run.target
    report["elapsed_s"] = time.perf_counter() - t_start
    d = out_dir(args.out, job.name)
    title = f"{job.name}: L = {job.similitude.resolved_length_scale():.4g}, T = {target.time_scale:.4g}"
    written = _figures(d, {
        "tracking.png": lambda: quake_plots.tracking(target, qc.evaluation, qc.valid, qc.violations, title),
        "torque_speed.png": lambda: quake_plots.torque_speed(qc, title),
        "parasitic_rotation.png": lambda: quake_plots.rotation(qc, title),
    })  # fmt: skip
    if report["feasible"] and run.table is not None:
        cols = export.trajectory_columns(run.table.evaluation)
        cols["t_record_s"] = run.table.target.t_record
        export.write_csv(d / "crank_table.csv", cols, blank_nan=("t_record_s",))
        report["crank_table"] = runs.table_report(run.table, job.export_rate_hz)
        written.append("crank_table.csv")
    else:
        report["crank_table"] = None
        (d / "crank_table.csv").unlink(missing_ok=True)  # a stale table must not look like this run's
    report["files"] = ["report.json", *written]
    report["versions"] = export.versions()
    export.write_json(d / "report.json", report)
    _print_check(job.name, report, d)
    return 0 if report["feasible"] else 3


def _fmt(v: Any, unit: str = "") -> str:
    if v is None:
        return "-"
    if isinstance(v, float) and not math.isfinite(v):
        return "inf"
    u = f" {unit}" if unit else ""
    return f"{v:.4g}{u}"


def _print_check(name: str, r: dict, d: Path) -> None:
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
    for k, label in (("max_length_scale", "max length scale"), ("min_time_scale", "min time scale")):
        v = r.get(k)
        why = r.get(f"{k}_reason")
        print(f"  {label}: {_fmt(v)}" + (f" ({why})" if why else ""))
    print(f"  wrote {d}/: {', '.join(r['files'])}")


def _progress(w: dict) -> None:
    print(
        f"  window {int(w.get('window', 0)) + 1}/{w.get('n_windows')}: t = {_fmt(w.get('t_start_s'))} .. "
        f"{_fmt(w.get('t_end_s'))} s, {w.get('iterations')} iterations, {w.get('return_status')}",
        file=sys.stderr,
    )


def run_fit(args: argparse.Namespace) -> int:
    """``quake fit``: parse -> best feasible reproduction -> write; returns the exit code."""
    job = _job(args)
    t_start = time.perf_counter()
    run = runs.run_fit(job, progress=_progress)
    res, target, report = run.result, run.target, run.report
    ev = res.evaluation
    report["elapsed_s"] = time.perf_counter() - t_start
    d = out_dir(args.out, f"{job.name}_fit" if not args.out else job.name)
    title = f"{job.name} fit: L = {target.length_scale:.4g}, T = {target.time_scale:.4g}"
    periods = quake_fit.spectrum_periods(res, target)
    figs = _figures(d, {
        "tracking.png": lambda: quake_plots.tracking(target, ev, None, [], title),
        "torque_speed.png": lambda: quake_plots.torque_speed_ev(ev, res.checks, job.limits, target, title),
        "spectra.png": lambda: quake_plots.spectra(target, ev, periods, title),
        "parasitic_rotation.png": lambda: quake_plots.rotation_ev(ev, target, title),
    })  # fmt: skip
    cols = export.trajectory_columns(run.table)
    cols["t_record_s"] = run.table_t_record
    export.write_csv(d / "crank_table.csv", cols, blank_nan=("t_record_s",))
    report["files"] = ["report.json", "crank_table.csv", *figs]
    report["versions"] = export.versions()
    export.write_json(d / "report.json", report)
    print(f"{job.name}: fit {res.status} ({'optimal' if res.optimal else 'not optimal'}): {res.message}")
    for ax, fd in (res.fidelity or {}).items():
        rel = fd.get("rms_error_rel")
        print(
            f"  {ax}: PGA ratio {_fmt(fd.get('pga_ratio'))}, RMS error {_fmt(fd.get('rms_error'), 'm/s^2')} "
            f"({_fmt(100 * rel if rel is not None else None)} %), correlation {_fmt(fd.get('correlation'))}"
        )
    for v in report["verdict"]:
        print(f"  - {v}")
    print(f"  wrote {d}/: {', '.join(report['files'])}")
    return 0 if res.optimal and report["within_limits"] else 3
