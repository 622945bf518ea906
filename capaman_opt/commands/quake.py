"""``capaman-opt quake check|fit RECORD... [--axes ...] [--length-scale L] [--time-scale T] [--problem P] [--out DIR]``.

``check``: can the table reproduce the record at this scale? IK along the whole
record, inverse dynamics, every limit and the DK validity margin on every sample,
plus the largest feasible length scale and the fastest feasible time scale.
Writes ``DIR/report.json``, the figures, and ``DIR/crank_table.csv`` when feasible.
Exit 0 feasible, 3 infeasible, 2 bad input.

``fit``: the best feasible reproduction (the optimal-control core is
``capaman_opt.quake_fit``); writes the fitted crank table, report.json with the
fidelity figures, and the figures including target vs reproduced spectra.
Exit 0 when the fit converged within every limit, 3 otherwise, 2 bad input.

Problem-file tables read here (besides [robot], [payload], [load], [limits], [export]):

``[quake]``
    ``records`` (list of paths, relative to the problem file), ``units`` (for CSV
    records without units), ``axes`` (list or "x,y,z"; "-" skips a component),
    ``length_scale`` (1.0), ``time_scale`` (sqrt(length_scale)), ``amplitude_scale``
    (instead of length_scale), ``home_alpha_deg`` (one or three numbers; default:
    chosen), ``rate_hz`` (solve rate; default the record's samples), ``record_window_s``
    ([start, end] of record time), ``ik_cond_max`` (1000), ``search`` (true: compute
    max_length_scale and min_time_scale), ``scale_tol`` (1e-3), ``ramp`` (true), and a
    ``[quake.fit]`` sub-table for ``fit``.
``[processing]``
    The fields of ``processing.ProcessingSettings``; ``"off"`` for a step that is off.
"""

from __future__ import annotations

import argparse
import math
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from capaman_opt import quake
from capaman_opt.errors import InputError
from capaman_opt.io import export, problem_file
from capaman_opt.io.records import Record, read_peer_series, read_record
from capaman_opt.limits import Limits
from capaman_opt.limits import check as check_limits
from capaman_opt.model.model import Model
from capaman_opt.model.params import Robot
from capaman_opt.quake.processing import ProcessingSettings, Similitude, compare_displacement

from . import out_dir

QUAKE_KEYS = (
    "records", "units", "axes", "length_scale", "time_scale", "amplitude_scale", "home_alpha_deg",
    "rate_hz", "record_window_s", "ik_cond_max", "search", "scale_tol", "ramp", "fit",
)  # fmt: skip
_OFF = ("off", "none", "null")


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


# --------------------------------------------------------------------------- setup
@dataclass
class Setup:
    """Everything a quake run needs, resolved from the CLI, the problem file and defaults."""

    name: str
    records: list[Record]
    record_files: list[str]
    axes: str | list | None
    similitude: Similitude
    time_rule: float | None  # None: time scale = sqrt(L); else the fixed time scale
    processing: dict
    home: np.ndarray | None
    rate_hz: float | None
    window: tuple[float, float] | None
    ramp: bool
    ik_cond_max: float
    search: bool
    tol: float
    model: Model
    limits: Limits
    limits_source: str
    export_rate_hz: float
    problem: problem_file.Problem | None
    fit_section: Any = None
    options: dict = field(default_factory=dict)


def _number(text: str | None, what: str, positive: bool = True) -> float | None:
    if text is None:
        return None
    try:
        v = float(text)
    except ValueError:
        raise InputError(f"{what}: expected a number, got {text!r}") from None
    if not math.isfinite(v) or (positive and v <= 0):
        raise InputError(f"{what}: expected a finite number > 0, got {text!r}")
    return v


def _numbers(text: str, what: str, n: tuple[int, ...]) -> list[float]:
    parts = [s for s in re.split(r"[,\s]+", text.strip()) if s]
    if len(parts) not in n:
        raise InputError(f"{what}: expected {' or '.join(map(str, n))} number(s), got {text!r}")
    return [_number(p, what, positive=False) for p in parts]  # type: ignore[misc]


def _processing(problem: problem_file.Problem | None) -> dict:
    if problem is None or not problem.has("processing"):
        return {}
    from dataclasses import fields

    names = [f.name for f in fields(ProcessingSettings)]
    sec = problem.section("processing", allowed=names)
    d: dict[str, Any] = {}
    for key in list(sec.data):
        if key not in names:
            continue
        v = sec.raw(key)
        if isinstance(v, str) and v.lower() in _OFF:
            v = None
        elif isinstance(v, list):
            v = [None if isinstance(x, str) and x.lower() in _OFF else x for x in v]
        d[key] = v
    sec.finish()
    try:
        ProcessingSettings.from_dict(d)
    except InputError as e:
        msg = str(e)
        key = msg.split(":")[0].removeprefix("processing.")
        raise sec.error(key if key in d else None, msg.split(": ", 1)[-1]) from None
    except TypeError as e:
        raise sec.error(None, f"bad value ({e})") from None
    return d


def setup(args: argparse.Namespace) -> Setup:
    """Resolve CLI options, the problem file and defaults (CLI wins over [quake])."""
    problem = problem_file.load(args.problem) if args.problem else None
    q = problem.section("quake", allowed=QUAKE_KEYS) if problem is not None else None
    base = problem.path.parent if problem is not None and problem.path is not None else Path.cwd()

    def get(key: str, cli: Any, reader: str, **kw: Any) -> Any:
        if cli is not None:
            return cli
        if q is None or key not in q:
            return None
        return getattr(q, reader)(key, **kw)

    # records
    files: list[str] = list(args.records or [])
    if not files and q is not None and "records" in q:
        raw = q.raw("records")
        items = [raw] if isinstance(raw, str) else raw
        if not isinstance(items, list) or not items or not all(isinstance(x, str) for x in items):
            raise q.error("records", f"expected a list of record file paths, got {raw!r}")
        files = [str(p if Path(p).is_absolute() else base / p) for p in items]
    if not files:
        raise InputError("no RECORD given (name record files, or give --problem with [quake] records)")
    units = get("units", args.units, "string")
    records: list[Record] = []
    for f in files:
        records.extend(read_record(f, units=units))
    # axes
    axes: Any = args.axes
    if axes is None and q is not None and "axes" in q:
        raw = q.raw("axes")
        if not (isinstance(raw, str) or (isinstance(raw, list) and all(isinstance(x, str) for x in raw))):
            raise q.error("axes", f'expected a list of axis names or "x,y,z", got {raw!r}')
        axes = raw
    # scales
    L = _number(args.length_scale, "--length-scale")
    if L is None and q is not None and "length_scale" in q:
        L = q.number("length_scale", positive=True)
    T = _number(args.time_scale, "--time-scale")
    if T is None and q is not None and "time_scale" in q:
        T = q.number("time_scale", positive=True)
    A = _number(args.amplitude_scale, "--amplitude-scale")
    if A is None and q is not None and "amplitude_scale" in q:
        A = q.number("amplitude_scale", positive=True)
    if A is not None and L is not None:
        raise InputError("give either a length scale or an amplitude scale, not both")
    sim = Similitude(length_scale=1.0 if L is None else L, time_scale=T, amplitude_scale=A)
    sim.validate()
    time_rule = None if (T is None and A is None) else sim.resolved_time_scale()
    # home
    home = None
    if args.home_alpha_deg is not None:
        v = _numbers(args.home_alpha_deg, "--home-alpha-deg", (1, 3))
        home = np.radians(np.broadcast_to(np.array(v, float), (3,)).copy())
    elif q is not None and "home_alpha_deg" in q:
        home = np.radians(q.vec3("home_alpha_deg"))
    rate = _number(args.rate, "--rate")
    if rate is None and q is not None and "rate_hz" in q:
        rate = q.number("rate_hz", positive=True)
    window = None
    if args.record_window is not None:
        w = _numbers(args.record_window, "--record-window", (2,))
        window = (w[0], w[1])
    elif q is not None and "record_window_s" in q:
        w = q.array("record_window_s", shape=(2,))
        window = (float(w[0]), float(w[1]))
    ramp = True if q is None or "ramp" not in q else q.boolean("ramp")
    ik_cond = quake.IK_COND_MAX if q is None or "ik_cond_max" not in q else q.number("ik_cond_max", positive=True)
    search = True if q is None or "search" not in q else q.boolean("search")
    if getattr(args, "no_search", False):
        search = False
    tol = quake.SCALE_TOL if q is None or "scale_tol" not in q else q.number("scale_tol", positive=True, hi=0.5)
    fit_section = None
    if q is not None and "fit" in q:
        fit_section = problem_file.Section(problem.source, "quake.fit", q.raw("fit"))
    if q is not None:
        q.finish()
    processing = _processing(problem)
    if problem is not None:
        model = Model(problem.robot, problem.payload, problem.load)
        if problem.limits is not None:
            limits, source = problem.limits, "problem"
        else:
            limits, source = quake.DEFAULT_LIMITS, "default"
        export_rate = problem.export.rate_hz
        name = problem.name
    else:
        model = Model(Robot())
        limits, source = quake.DEFAULT_LIMITS, "default"
        export_rate = problem_file.ExportSettings().rate_hz
        stem = re.sub(r"[^A-Za-z0-9_.\-]+", "_", Path(files[0]).stem)
        name = f"quake_{stem}"
    return Setup(
        name, records, files, axes, sim, time_rule, processing, home, rate, window, ramp, ik_cond, search, tol,
        model, limits, source, export_rate, problem, fit_section,
    )  # fmt: skip


def _prepare(s: Setup) -> tuple[quake.RecordMotion, quake.HomeChoice]:
    motion = quake.prepare(s.records, s.axes, s.processing, s.window)
    home = quake.resolve_home(motion, s.model, s.limits, s.home, s.ik_cond_max)
    return motion, home


def _base_report(s: Setup, motion: quake.RecordMotion, home: quake.HomeChoice, target: Any) -> dict:
    f = s.similitude.factors()
    return {
        "name": s.name,
        "records": motion.components,
        "axes": {c["axis"]: c["component"] for c in motion.components},
        "similitude": {
            "length_scale": f["length"],
            "time_scale": f["time"],
            "rule": (
                "time_scale = sqrt(length_scale)" if s.time_rule is None
                else "amplitude scale (length_scale = amplitude_scale * time_scale^2)"
                if s.similitude.amplitude_scale is not None else "explicit time scale"
            ),  # fmt: skip
            "factors": f,
        },
        "home": home.to_dict(),
        "processing": {
            "settings": motion.settings[0]["processing"],
            "per_component": motion.settings,
            "record_window_s": [motion.t0, motion.t0 + float(motion.t[-1])],
            "record_peaks": motion.peaks(),
            "peer_displacement": _peer_displacement(motion),
        },
        "ramp": target.info["ramp"],
        "grid": {"solve": target.info["grid"], "rate_hz": target.info["rate_hz"]},
        "limits_used": {"source": s.limits_source, "values": s.limits.to_file_dict(), "ik_cond_max": s.ik_cond_max},
        "problem": s.problem.to_dict() if s.problem is not None else None,
    }


def _peer_displacement(motion: quake.RecordMotion) -> dict:
    """Our processed displacement against PEER's own (a ``.DT2`` file beside an ``.AT2`` record), per axis.

    PEER NGA ships its processed displacement (cm) beside some records; the package's
    integrated displacement should resemble it (``processing.compare_displacement``,
    PEER's as the reference, record time, the same window).
    """
    out = {}
    for j, c in enumerate(motion.components):
        src = Path(c["file"])
        if src.suffix.lower() != ".at2":
            continue
        cands = [src.with_suffix(s) for s in (".DT2", ".dt2")]
        dt2 = next((p for p in cands if p.is_file()), None)
        if dt2 is None:
            continue
        try:
            d2, dt, _ = read_peer_series(dt2)
        except InputError as e:
            out[c["axis"]] = {"file": str(dt2), "error": str(e)}
            continue
        i0 = int(round(motion.t0 / motion.dt))
        n = min(len(motion.t), len(d2) - i0)
        if abs(dt - motion.dt) > 1e-9 * dt or n < 4:
            out[c["axis"]] = {"file": str(dt2), "error": "sample step or length differs from the record"}
            continue
        cmp = compare_displacement(motion.disp[:n, j], c["sign"] * d2[i0 : i0 + n])
        out[c["axis"]] = {"file": str(dt2), "samples": n, **cmp, "units": "m (peaks, rms_diff)"}
    return out


# --------------------------------------------------------------------------- check
def run_check(args: argparse.Namespace) -> int:
    """``quake check``: parse -> check (+ scale searches) -> write; returns the exit code."""
    from capaman_opt.plots import quake as quake_plots

    s = setup(args)
    if s.fit_section is not None:  # refuse a mistyped [quake.fit] key now, not at the next `quake fit`
        try:
            from capaman_opt.quake import fit as quake_fit
        except ModuleNotFoundError:
            pass
        else:
            quake_fit.FitSettings.from_section(s.fit_section)
    t_start = time.perf_counter()
    motion, home = _prepare(s)
    target = quake.to_platform(motion, s.similitude, home, rate_hz=s.rate_hz, ramp=s.ramp)
    qc = quake.check(target, s.model, s.limits, ik_cond_max=s.ik_cond_max)
    report = _base_report(s, motion, home, target)
    report.update(quake.check_report(qc))
    # The exported table is solved again on the export grid (exact IK there), and checked again.
    table_qc = None
    if qc.feasible:
        if s.rate_hz is not None and abs(s.rate_hz - s.export_rate_hz) < 1e-9:
            table_qc = qc
        else:
            tt = quake.to_platform(motion, s.similitude, home, rate_hz=s.export_rate_hz, ramp=s.ramp)
            table_qc = quake.check(tt, s.model, s.limits, ik_cond_max=s.ik_cond_max)
        if not table_qc.feasible:
            report["feasible"] = False
            report["verdict"] = [f"at the export rate {s.export_rate_hz:g} Hz: {v}" for v in table_qc.verdict]
    L = s.similitude.resolved_length_scale()
    if s.search:
        ml = quake.max_length_scale(
            motion, s.model, s.limits, home, time_scale=s.time_rule, rate_hz=s.rate_hz, ramp=s.ramp, tol=s.tol,
            ik_cond_max=s.ik_cond_max,
        )  # fmt: skip
        mt = quake.min_time_scale(
            motion, s.model, s.limits, home, length_scale=L, rate_hz=s.rate_hz, ramp=s.ramp, tol=s.tol,
            ik_cond_max=s.ik_cond_max,
        )  # fmt: skip
        report["max_length_scale"] = ml.value
        report["max_length_scale_reason"] = ml.reason
        report["max_length_scale_search"] = ml.to_dict()
        report["min_time_scale"] = mt.value
        report["min_time_scale_reason"] = mt.reason
        report["min_time_scale_search"] = mt.to_dict()
    else:
        for k in ("max_length_scale", "min_time_scale"):
            report[k] = None
            report[f"{k}_reason"] = "not searched (--no-search or [quake] search = false)"
    report["elapsed_s"] = time.perf_counter() - t_start
    d = out_dir(args.out, s.name)
    title = f"{s.name}: L = {L:.4g}, T = {target.time_scale:.4g}"
    figs = {
        "tracking.png": lambda: quake_plots.tracking(target, qc.evaluation, qc.valid, qc.violations, title),
        "torque_speed.png": lambda: quake_plots.torque_speed(qc, title),
        "parasitic_rotation.png": lambda: quake_plots.rotation(qc, title),
    }
    # Figures first: a plotting failure then leaves DIR untouched.
    for fname, draw in figs.items():
        export.save_figure(d / fname, draw)
    written = list(figs)
    if report["feasible"] and table_qc is not None:
        cols = export.trajectory_columns(table_qc.evaluation)
        cols["t_record_s"] = table_qc.target.t_record
        export.write_csv(d / "crank_table.csv", cols, blank_nan=("t_record_s",))
        report["crank_table"] = {
            "file": "crank_table.csv",
            "rate_hz": s.export_rate_hz,
            "rows": int(len(table_qc.target.t)),
            "ramp_rows": int(np.count_nonzero(~np.isfinite(table_qc.target.t_record))),
            "limits_ok": table_qc.feasible,
            "max_ik_residual_m": float(np.max(table_qc.ik.residual)),
        }
        written.append("crank_table.csv")
    else:
        report["crank_table"] = None
        (d / "crank_table.csv").unlink(missing_ok=True)  # a stale table must not look like this run's
    report["files"] = ["report.json", *written]
    report["versions"] = export.versions()
    export.write_json(d / "report.json", report)
    _print_check(s, report, d, written)
    return 0 if report["feasible"] else 3


def _fmt(v: Any, unit: str = "") -> str:
    if v is None:
        return "-"
    if isinstance(v, float) and not math.isfinite(v):
        return "inf"
    u = f" {unit}" if unit else ""
    return f"{v:.4g}{u}"


def _print_check(s: Setup, r: dict, d: Path, written: list[str]) -> None:
    sim = r["similitude"]
    axes = ", ".join(f"{a} <- {c}" for a, c in r["axes"].items())
    word = "FEASIBLE" if r["feasible"] else "NOT FEASIBLE"
    print(
        f"{s.name}: {word} at length scale {sim['length_scale']:.4g}, time scale {sim['time_scale']:.4g} "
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


# --------------------------------------------------------------------------- fit
def run_fit(args: argparse.Namespace) -> int:
    """``quake fit``: parse -> best feasible reproduction (quake_fit) -> write; returns the exit code."""
    try:
        from capaman_opt.quake import fit as quake_fit
    except ModuleNotFoundError as e:
        if e.name and e.name.endswith("quake_fit"):
            raise InputError("quake fit: the optimal-control core (capaman_opt.quake_fit) is not installed") from None
        raise
    from capaman_opt.plots import quake as quake_plots

    s = setup(args)
    t_start = time.perf_counter()
    motion, home = _prepare(s)
    target = quake.to_platform(motion, s.similitude, home, rate_hz=s.rate_hz, ramp=s.ramp)
    settings = quake_fit.FitSettings.from_section(s.fit_section) if s.fit_section is not None else None
    if s.fit_section is not None:
        s.fit_section.finish()

    def progress(w: Any) -> None:
        if isinstance(w, dict):
            print(
                f"  window {int(w.get('window', 0)) + 1}/{w.get('n_windows')}: t = {_fmt(w.get('t_start_s'))} .. "
                f"{_fmt(w.get('t_end_s'))} s, {w.get('iterations')} iterations, {w.get('return_status')}",
                file=sys.stderr,
            )
        else:
            print(f"  {w}", file=sys.stderr)

    res = quake_fit.fit(target, s.model, s.limits, settings=settings, progress=progress)
    ev = res.evaluation
    checks = list(res.checks)
    ok = bool(res.optimal) and all(c.ok for c in checks)
    report = _base_report(s, motion, home, target)
    t_rec = _record_time(target, ev.t)
    viol = quake.evaluation_violations(ev, checks, s.limits, t_rec)
    report.update(
        {
            "status": res.status,
            "optimal": bool(res.optimal),
            "message": res.message,
            "within_limits": all(c.ok for c in checks),
            "limits": _fit_limits(checks, ev.t, t_rec),
            "verdict": [v.sentence for v in viol],
            "fidelity": res.fidelity,
            "stats": res.stats,
            "fit_settings": res.settings,
            "parasitic_rotation": _parasitic(ev, target),
            "target": {
                "axes": list(target.axes),
                "samples": int(len(target.t)),
                "duration_s": float(target.t[-1]),
                "time_scale": target.time_scale,
                "length_scale": target.length_scale,
            },
        }
    )
    report["elapsed_s"] = time.perf_counter() - t_start
    d = out_dir(args.out, f"{s.name}_fit" if not args.out else s.name)
    L = target.length_scale
    title = f"{s.name} fit: L = {L:.4g}, T = {target.time_scale:.4g}"
    periods = _fit_periods(res, target)
    figs = {
        "tracking.png": lambda: quake_plots.tracking(target, ev, None, [], title),
        "torque_speed.png": lambda: quake_plots.torque_speed_ev(ev, checks, s.limits, target, title),
        "spectra.png": lambda: quake_plots.spectra(target, ev, periods, title),
        "parasitic_rotation.png": lambda: quake_plots.rotation_ev(ev, target, title),
    }
    for fname, draw in figs.items():
        export.save_figure(d / fname, draw)
    # The table at [export] rate_hz: the fit's exact piecewise-cubic motion sampled there, checked again.
    _, ev_x = res.resample(s.export_rate_hz)
    checks_x = check_limits(ev_x, s.limits)
    cols = export.trajectory_columns(ev_x)
    cols["t_record_s"] = _record_time(target, ev_x.t)
    export.write_csv(d / "crank_table.csv", cols, blank_nan=("t_record_s",))
    report["crank_table"] = {
        "file": "crank_table.csv",
        "rate_hz": s.export_rate_hz,
        "rows": int(len(ev_x.t)),
        "within_limits": all(c.ok for c in checks_x),
        "violations": [v.sentence for v in quake.evaluation_violations(ev_x, checks_x, s.limits, cols["t_record_s"])],
    }
    report["files"] = ["report.json", "crank_table.csv", *figs]
    report["versions"] = export.versions()
    export.write_json(d / "report.json", report)
    print(f"{s.name}: fit {res.status} ({'optimal' if res.optimal else 'not optimal'}): {res.message}")
    for ax, fd in (res.fidelity or {}).items():
        if isinstance(fd, dict):
            print(
                f"  {ax}: PGA ratio {_fmt(fd.get('pga_ratio'))}, RMS error {_fmt(fd.get('rms_error'), 'm/s^2')} "
                f"({_fmt(100 * fd['rms_error_rel'] if fd.get('rms_error_rel') is not None else None)} %), "
                f"correlation {_fmt(fd.get('correlation'))}"
            )
    for v in report["verdict"]:
        print(f"  - {v}")
    print(f"  wrote {d}/: {', '.join(report['files'])}")
    return 0 if ok else 3


def _record_time(target: Any, t: np.ndarray) -> np.ndarray:
    """Record time of table times t: t0 + t / T on the record part, NaN on ramps."""
    tr = target.t_record
    rec = np.isfinite(tr)
    t_end = float(target.t[rec][-1]) if rec.any() else -math.inf
    t0 = float(tr[rec][0] - target.t[rec][0] / target.time_scale) if rec.any() else 0.0
    out = t0 + np.asarray(t, float) / target.time_scale
    return np.where(np.asarray(t) <= t_end + 1e-9, out, np.nan)


def _fit_limits(checks: list, t: np.ndarray, t_rec: np.ndarray) -> dict:
    by: dict[str, list] = {}
    for c in checks:
        by.setdefault(c.name, []).append(c)
    out = {}
    for name, cs in by.items():
        w = min(cs, key=lambda c: c.margin_rel)
        i = int(np.argmin(np.abs(t - w.t_s)))
        out[name] = {
            "checked": True, "peak": w.peak, "limit": w.limit, "margin": w.margin, "margin_rel": w.margin_rel,
            "t_s": w.t_s, "t_record_s": float(t_rec[i]) if math.isfinite(t_rec[i]) else None, "crank": w.crank,
            "unit": w.unit, "label": w.label, "ok": w.ok,
        }  # fmt: skip
    return out


def _parasitic(ev: Any, target: Any) -> dict:
    out = {}
    for j, n in enumerate(("theta", "phi", "psi")):
        dev = np.degrees(ev.pose[:, 3 + j] - target.home_pose[3 + j])
        i = int(np.argmax(np.abs(dev)))
        out[f"{n}_deg"] = {
            "home": math.degrees(target.home_pose[3 + j]),
            "peak": float(abs(dev[i])),
            "rms": float(np.sqrt(np.mean(dev**2))),
            "t_s": float(ev.t[i]),
        }
    return out


def _fit_periods(res: Any, target: Any) -> np.ndarray:
    """Spectrum periods (table time): those of the fit's fidelity figures when given, else a band."""
    for fd in (res.fidelity or {}).values():
        if isinstance(fd, dict):
            for key in ("spectrum", "spectrum_ratio"):
                sp = fd.get(key)
                if isinstance(sp, dict) and sp.get("periods_s") is not None:
                    return np.asarray(sp["periods_s"], float)
    T = target.time_scale
    return np.geomspace(max(0.05 * T, 10 * target.dt), min(4.0 * T, target.t[-1] / 4), 30)

