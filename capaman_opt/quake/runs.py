"""A whole ``quake check`` or ``quake fit`` run as one library call: job in, report and results out.

The io layer reads a ``QuakeJob`` (problem file, CLI options, records); these functions
compute everything the CLI writes (report dictionaries included), without touching a file.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from capaman_opt.ground_motion.losses import processing_lines
from capaman_opt.limits import WINDOWED, LimitCheck, Limits, checked_summary, evaluation_margins
from capaman_opt.limits import check as check_limits
from capaman_opt.model.model import Evaluation, Model
from capaman_opt.nlp import Progress
from capaman_opt.quake import fit as quake_fit
from capaman_opt.quake.defaults import IK_COND_MAX, SCALE_TOL
from capaman_opt.quake.feasibility import IKBase, QuakeCheck
from capaman_opt.quake.ground import RecordMotion, intensity_report, prepare
from capaman_opt.quake.home import HomeChoice, resolve_home
from capaman_opt.quake.mapping import to_platform
from capaman_opt.quake.ramp import MAX_ACCEL_FRACTION, RampedCheck, checked, ramp_lines
from capaman_opt.quake.report import check_report, fit_limits_report, parasitic, run_report
from capaman_opt.quake.search import max_length_scale, min_time_scale
from capaman_opt.quake.similitude import Similitude
from capaman_opt.quake.target import PlatformTarget
from capaman_opt.quake.verdict import evaluation_violations


@dataclass
class QuakeJob:
    """Everything a quake run needs, resolved from the CLI, the problem file and defaults.

    Attributes
    ----------
    name : the run's name (output folder, report).
    records : the record components (``io.records.Record``), in order.
    axes : axis per component (see ``ground.prepare``), or None for the default.
    similitude : the scales; ``time_rule`` None when the time scale is sqrt(L).
    processing : user processing settings (``ProcessingSettings`` field names).
    home : (3,) home crank angles (rad), or None to choose it.
    rate_hz, window, ramp, ramp_accel_fraction, ik_cond_max : see ``to_platform``, ``prepare``, ``check``.
    allow_singular_home : accept a home at or beyond the alpha = 90 deg singularity (``home_from_alpha``).
    processed : ``ground.prepare`` or a cached twin of it (the io layer's ``io.processed.prepare``).
    home_resolver : ``home.resolve_home`` or a twin that keeps the rooms on disk (``io.rooms.resolve_home``).
    search, tol : run the scale searches, their relative tolerance.
    model, limits, limits_source : the model, the limits and where they come from.
    export_rate_hz : rate of the exported crank table (Hz).
    problem : the problem file as a dict (for the report), or None.
    fit : the fit's settings, or None for the defaults.
    peer : PEER's displacement beside each record file (``report.peer_displacement``).
    """

    name: str
    records: list
    axes: str | list | None
    similitude: Similitude
    time_rule: float | None
    processing: dict
    home: np.ndarray | None
    rate_hz: float | None
    window: tuple[float, float] | None
    model: Model
    limits: Limits
    limits_source: str = "default"
    export_rate_hz: float = 100.0
    ramp: bool = True
    ramp_accel_fraction: float = MAX_ACCEL_FRACTION
    ik_cond_max: float = IK_COND_MAX
    search: bool = True
    tol: float = SCALE_TOL
    problem: dict | None = None
    fit: quake_fit.FitSettings | None = None
    peer: dict = field(default_factory=dict)
    allow_singular_home: bool = False
    processed: Callable[..., RecordMotion] | None = None
    home_resolver: Callable[..., HomeChoice] | None = None

    def prepare(self) -> tuple[RecordMotion, HomeChoice, PlatformTarget]:
        """Processed record, home pose and platform target on the solve grid."""
        motion = (self.processed or prepare)(self.records, self.axes, self.processing, self.window)
        home = self.home_of(motion)
        return motion, home, self.target(motion, home, self.rate_hz)

    def home_of(self, motion: RecordMotion) -> HomeChoice:
        """The home pose for ``motion``: the user's, checked, or the default (``home.resolve_home``)."""
        resolve = self.home_resolver or resolve_home
        return resolve(motion, self.model, self.limits, self.home, self.ik_cond_max, self.allow_singular_home)

    def target(
        self, motion: RecordMotion, home: HomeChoice, rate_hz: float | None, ramp_level: int = 0
    ) -> PlatformTarget:
        """The platform target at ``rate_hz`` (None: the record's samples), its return ramp of plan ``ramp_level``."""
        return to_platform(motion, self.similitude, home, rate_hz=rate_hz, ramp=self.ramp, ramp_level=ramp_level,
                           ramp_accel_fraction=self.ramp_accel_fraction)  # fmt: skip

    def ramped(
        self, motion: RecordMotion, home: HomeChoice, rate_hz: float | None, mode: str, start: int = 0,
        progress: Progress | None = None,
    ) -> RampedCheck:  # fmt: skip
        """The check at ``rate_hz`` with its return ramp planned under the limits (``ramp.checked``)."""
        return checked(lambda k: self.target(motion, home, rate_hz, k), self.model, self.limits, mode=mode,
                       start=start, ik_cond_max=self.ik_cond_max, progress=progress)  # fmt: skip

    def report(self, motion: RecordMotion, home: HomeChoice, target: PlatformTarget) -> dict:
        """The part of report.json common to check and fit."""
        return run_report(
            self.name, motion, home, target, self.similitude, time_rule=self.time_rule, limits=self.limits,
            limits_source=self.limits_source, ik_cond_max=self.ik_cond_max, problem=self.problem, peer=self.peer,
        )  # fmt: skip


@dataclass
class CheckRun:
    """A ``quake check``: the report (without files, times, versions), the check and the table's check.

    ``table`` is the check on the export grid when the record is feasible at the job's scales
    (None when it is not: no table to export).
    """

    report: dict
    target: PlatformTarget
    check: QuakeCheck
    table: QuakeCheck | None

    @property
    def table_written(self) -> bool:
        """Whether the crank table is written: only when the record is feasible, on the export grid too."""
        return bool(self.report["feasible"]) and self.table is not None

    @property
    def exit_code(self) -> int:
        """0 feasible, 3 not."""
        return 0 if self.report["feasible"] else 3

    def complete(self, elapsed_s: float, figures: list[str], rate_hz: float) -> None:
        """Complete the report with the run's time, the crank table's entry and the files written."""
        self.report["elapsed_s"] = elapsed_s
        self.report["crank_table"] = table_report(self.table, rate_hz) if self.table_written else None
        self.report["files"] = ["report.json", *figures, *(["crank_table.csv"] if self.table_written else [])]

    def lines(self, name: str, d: Path) -> list[str]:
        """The summary printed on stdout (verdict, ``checked:``, the limits' table, the searches, the files)."""
        return check_lines(name, self.report, d, checked_summary(self.check.checks))


def run_check(job: QuakeJob, progress: Progress | None = None) -> CheckRun:
    """Check the record at the job's scales, the exported table's grid again, and search the scales.

    ``progress`` hears of the IK over the record and over the export grid (``feasibility.check``)
    and of every search step (``search._search``). The steps run one after the other, here.
    """
    motion, home, _ = job.prepare()
    # The return ramp (when the record ends in motion) is planned under the same limits.
    rc = job.ramped(motion, home, job.rate_hz, "check", progress=progress)
    qc, target = rc.check, rc.target
    report = job.report(motion, home, target)
    report.update(check_report(qc))
    report["intensity"] = intensity_report(job.records, motion)
    table = None
    if qc.feasible:
        # The exported table is solved again on the export grid (exact IK there), and checked again,
        # its ramp planned the same way (from the plan the solve grid chose).
        if job.rate_hz is not None and abs(job.rate_hz - job.export_rate_hz) < 1e-9:
            table = qc
        else:
            table_progress = None if progress is None else (lambda d: progress({**d, "phase": "table"}))
            table = job.ramped(motion, home, job.export_rate_hz, "check", rc.level, table_progress).check
        if not table.feasible:
            report["feasible"] = False
            report["verdict"] = [f"at the export rate {job.export_rate_hz:g} Hz: {v}" for v in table.verdict]
    report.update(_searches(job, motion, home, IKBase.of(qc), progress, check=qc))
    return CheckRun(report, target, qc, table)


def _searches(
    job: QuakeJob,
    motion: RecordMotion,
    home: HomeChoice,
    base: IKBase | None = None,
    progress: Progress | None = None,
    check: QuakeCheck | None = None,
) -> dict:
    """Both scale searches: the report's entries.

    ``base``: the check's converged IK (the time-scale steps start from it); ``check``: the run's
    own check: when it passed, each search starts at the run's scales, with this check as its
    first step.
    """
    feasible = check is not None and check.feasible
    out: dict = {}
    if not job.search:
        for k in ("max_length_scale", "min_time_scale"):
            out[k] = None
            out[f"{k}_reason"] = "not searched (--no-search or [quake] search = false)"
        return out
    kw = {"rate_hz": job.rate_hz, "ramp": job.ramp, "ramp_accel_fraction": job.ramp_accel_fraction, "tol": job.tol,
          "ik_cond_max": job.ik_cond_max}  # fmt: skip
    L = job.similitude.resolved_length_scale()
    T = job.similitude.factors()["time"]
    # the run's own L holds with the job's time rule only (e.g. not under an amplitude scale)
    L0 = L if feasible and (job.time_rule is None or abs(job.time_rule - T) <= 1e-12 * T) else None
    ml = max_length_scale(motion, job.model, job.limits, home, time_scale=job.time_rule, progress=progress,
                          start=L0, start_check=check, **kw)  # fmt: skip
    mt = min_time_scale(motion, job.model, job.limits, home, length_scale=L, reuse=base, progress=progress,
                        start=T if feasible else None, start_check=check, **kw)  # fmt: skip
    for k, s in (("max_length_scale", ml), ("min_time_scale", mt)):
        out[k] = s.value
        out[f"{k}_is_bound"] = s.is_bound  # the search's bound, not an answer: "at least" (L) / "at most" (T)
        out[f"{k}_reason"] = s.reason
        out[f"{k}_search"] = s.to_dict()
    return out


def table_report(table: QuakeCheck, rate_hz: float) -> dict:
    """The ``crank_table`` entry of a check's report."""
    return {
        "file": "crank_table.csv",
        "rate_hz": rate_hz,
        "rows": int(len(table.target.t)),
        "ramp_rows": int(np.count_nonzero(~np.isfinite(table.target.t_record))),
        "limits_ok": table.feasible,
        "max_ik_residual_m": float(np.max(table.ik.residual)),
    }


@dataclass
class FitRun:
    """A ``quake fit``: the report, the result, and the exported table's evaluation and checks."""

    report: dict
    target: PlatformTarget
    result: quake_fit.FitResult
    table: Evaluation  # the fitted motion at the export rate
    table_checks: list[LimitCheck]
    table_t_record: np.ndarray

    @property
    def why_not(self) -> str:
        """Why the fit's table must not be played as it is ("" when it may): not converged, or a limit broken."""
        res, report, why = self.result, self.report, []
        if not res.optimal:
            why.append(f"the fit did not converge ({res.status})")
        if not report["within_limits"]:
            why.append("the fitted motion breaks a limit")
        elif not report["crank_table"].get("within_limits", True):
            why.append(f"the table at {report['crank_table']['rate_hz']:g} Hz breaks a limit")
        return " and ".join(why)

    def writable(self, force: bool) -> bool:
        """Whether the crank table is written: when it may be played, or when ``force``d."""
        return not self.why_not or force

    @property
    def exit_code(self) -> int:
        """0 when the fit converged within every limit, 3 otherwise."""
        return 0 if self.result.optimal and self.report["within_limits"] else 3

    def complete(self, elapsed_s: float, figures: list[str], force: bool) -> None:
        """Complete the report: the run's time, whether (and why not) the table is written, the files."""
        why, table = self.why_not, self.writable(force)
        self.report["elapsed_s"] = elapsed_s
        self.report["crank_table"].update({"written": table, "not_written_because": why or None})
        if why and table:
            self.report["crank_table"]["forced"] = True
        self.report["files"] = ["report.json", *(["crank_table.csv"] if table else []), *figures]

    def lines(self, name: str, d: Path) -> list[str]:
        """The summary printed on stdout (status, fidelity, verdict, ``checked:``, the table's fate, the files)."""
        res, report, why = self.result, self.report, self.why_not
        out = [f"{name}: fit {res.status} ({'optimal' if res.optimal else 'not optimal'}): {res.message}"]
        for ax, fd in (res.fidelity or {}).items():
            rel = fd.get("rms_error_rel")
            out.append(f"  {ax}: PGA ratio {_fmt(fd.get('pga_ratio'))}, RMS error {_fmt(fd.get('rms_error'), 'm/s^2')} "
                       f"({_fmt(100 * rel if rel is not None else None)} %), correlation {_fmt(fd.get('correlation'))}")
        out += [f"  - {v}" for v in report["verdict"]]
        out += [f"  checked: {checked_summary(res.checks)}", *processing_lines(report), *ramp_lines(report["ramp"])]
        if why and report["crank_table"]["written"]:
            out.append(f"  --force: wrote crank_table.csv although {why} (report.json crank_table.forced = true)")
        elif why:
            out.append(f"  no crank table written: {why}; --force writes it anyway, marked in report.json")
        return [*out, f"  wrote {d}/: {', '.join(report['files'])}"]


def ramp_rows_within(ev: Evaluation, limits: Limits, t_record: np.ndarray) -> bool:
    """Every limit holds (within the checks' tolerance) on the rows of ``ev`` with no record time (the ramp)."""
    rows = ~np.isfinite(t_record)
    # the RMS torque is a figure of the whole motion, not of the ramp's rows
    return not any(m.exceeded()[rows].any() for m in evaluation_margins(ev, limits) if m.name not in WINDOWED)


def run_fit(
    job: QuakeJob,
    progress: Progress | None = None,
    iterations: Progress | None = None,
    notify: Progress | None = None,
) -> FitRun:
    """The best feasible reproduction at the job's scales, and its table at the export rate, checked again.

    ``progress``, ``iterations`` and ``notify`` are ``fit``'s: each window, each IPOPT
    iteration, each stage.
    """
    motion, home, target = job.prepare()
    if target.info["ramp"].get("added"):
        # The fit follows the target's return ramp: plan it under the limits first.
        target = job.ramped(motion, home, job.rate_hz, "plan").target
    res = quake_fit.fit(target, job.model, job.limits, settings=job.fit, progress=progress, iterations=iterations,
                        notify=notify)  # fmt: skip
    ev = res.evaluation
    checks = list(res.checks)
    t_rec = target.record_time(ev.t)
    report = job.report(motion, home, target)
    report.update(
        {
            "status": res.status,
            "optimal": bool(res.optimal),
            "message": res.message,
            "within_limits": all(c.ok for c in checks),
            "limits": fit_limits_report(checks, ev.t, t_rec),
            "verdict": [v.sentence for v in evaluation_violations(ev, checks, job.limits, t_rec)],
            "fidelity": res.fidelity,
            "stats": res.stats,
            "fit_settings": res.settings,
            "parasitic_rotation": parasitic(ev, target.home_pose),
            "target": {
                "axes": list(target.axes),
                "samples": int(len(target.t)),
                "duration_s": float(target.t[-1]),
                "time_scale": target.time_scale,
                "length_scale": target.length_scale,
            },
        }
    )
    # The table at [export] rate_hz: the fit's exact piecewise-cubic motion sampled there, checked again.
    _, ev_x = res.resample(job.export_rate_hz)
    checks_x = check_limits(ev_x, job.limits)
    t_rec_x = target.record_time(ev_x.t)
    report["crank_table"] = {
        "file": "crank_table.csv",
        "rate_hz": job.export_rate_hz,
        "rows": int(len(ev_x.t)),
        "within_limits": all(c.ok for c in checks_x),
        "violations": [v.sentence for v in evaluation_violations(ev_x, checks_x, job.limits, t_rec_x)],
    }
    if report["ramp"].get("added"):
        report["ramp"] = {**report["ramp"], "table_within_limits": ramp_rows_within(ev_x, job.limits, t_rec_x)}
    return FitRun(report, target, res, ev_x, checks_x, t_rec_x)


def _fmt(v: Any, unit: str = "") -> str:
    if v is None:
        return "-"
    if isinstance(v, float) and not math.isfinite(v):
        return "inf"
    u = f" {unit}" if unit else ""
    return f"{v:.4g}{u}"


def _margin_words(rel: float | None) -> str:
    if rel is None or not math.isfinite(rel):
        return "-"
    return "ample" if rel >= 100 else (f"{rel * 100:.3g} %" if rel > -100 else f"{rel * 100:.2e} %")


def _limit_rows(r: dict) -> list[str]:
    """The check's table of limits: peak, limit, margin and when, the violated ones marked."""
    w = max([13, *(len(n) + 1 for n, e in r["limits"].items() if e.get("checked"))])  # the names' column
    out = [f"  {'limit':<{w}}{'crank':>6}{'peak':>14}{'limit':>14}{'margin':>13}{'t (s)':>10}{'record t (s)':>14}"]
    for name, e in r["limits"].items():
        if not e.get("checked"):
            continue
        out.append(
            f"  {name:<{w}}{e['crank'] if e['crank'] else '-':>6}{_fmt(e['peak'], e['unit']):>14}"
            f"{_fmt(e['limit'], e['unit']):>14}{_margin_words(e.get('margin_rel')):>13}{_fmt(e['t_s']):>10}"
            f"{_fmt(e['t_record_s']):>14}{'' if e['ok'] else '  VIOLATED'}"
        )
    return out


def _approach_lines(r: dict) -> list[str]:
    """The approach to the unreachable spans, left out of the peaks above, with its own peaks (none without)."""
    ap = r.get("approach") or {}
    if not ap.get("samples"):
        return []
    peaks = [f"{name} up to {_fmt(e['approach_peak'], e['unit'])} (t = {_fmt(e['approach_t_s'])} s)"
             for name, e in r["limits"].items() if e.get("approach_peak") is not None]  # fmt: skip
    return [f"  approach to the out-of-reach spans ({ap['samples']} samples where the IK condition exceeds "
            f"{_fmt(ap['cond_threshold'])}, left out of the peaks above)" + (f": {', '.join(peaks)}" if peaks else "")]


def _rms_lines(rms: dict | None) -> list[str]:
    """The RMS torque per crank over the record and its D5-95 window (what a motor's continuous rating meets)."""
    if not rms or rms.get("record_Nm") is None:
        return []
    words = [f"record {', '.join(_fmt(v, 'N m') for v in rms['record_Nm'])}"]
    if rms.get("d5_95_Nm") is not None and rms.get("d5_95_t_record_s"):
        a, b = rms["d5_95_t_record_s"]
        span = f" (record t {a:.3g}-{b:.3g} s)" if a is not None and b is not None else ""
        words.append(f"D5-95{span} {', '.join(_fmt(v, 'N m') for v in rms['d5_95_Nm'])}")
    return ["  RMS torque per crank: " + "; ".join(words)]


def check_lines(name: str, r: dict, d: Path, checked: str | None = None) -> list[str]:
    """The lines ``quake check`` prints of its report ``r`` (written into ``d``)."""
    sim, h, p = r["similitude"], r["home"], r["parasitic_rotation"]
    axes = ", ".join(f"{a} <- {c}" for a, c in r["axes"].items())
    word = "FEASIBLE" if r["feasible"] else "NOT FEASIBLE"
    out = [
        f"{name}: {word} at length scale {sim['length_scale']:.4g}, time scale {sim['time_scale']:.4g} "
        f"({axes}; {r['target']['samples']} samples, {r['target']['duration_s']:.4g} s of table time)",
        f"  home: alpha = {h['alpha_deg'][0]:.2f}, {h['alpha_deg'][1]:.2f}, {h['alpha_deg'][2]:.2f} deg ({h['how']}), "
        f"z = {h['pose']['z_m'] * 1e3:.2f} mm, theta = {h['pose']['theta_deg']:.2f} deg",
        *(f"  - {v}" for v in r["verdict"]),
        *([f"  checked: {checked}"] if checked is not None else []),
        *_limit_rows(r),
        *_approach_lines(r),
        "  parasitic rotation (from home): "
        + "; ".join(f"{k[:-4]} peak {_fmt(v['peak'], 'deg')}, RMS {_fmt(v['rms'], 'deg')}" for k, v in p.items()),
        *_rms_lines(r.get("torque_rms")),
        *processing_lines(r),
        *ramp_lines(r.get("ramp", {})),
    ]
    for k, label in (("max_length_scale", "max length scale"), ("min_time_scale", "min time scale")):
        why = r.get(f"{k}_reason")
        value = _fmt(r.get(k))
        if r.get(f"{k}_is_bound"):
            value = f"{'≥' if k == 'max_length_scale' else '≤'} {value}, the search's bound"
        out.append(f"  {label}: {value}" + (f" ({why})" if why else ""))
    return [*out, f"  wrote {d}/: {', '.join(r['files'])}"]
