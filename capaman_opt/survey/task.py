"""The survey's task: one record set read and checked on a worker, as one row (``survey.engine`` runs it).

:func:`run_set` reads the set's files through the io layer (``io.quake_problem.read``, the
``quake check`` reader), picks the set's channels and axes, runs ``quake.runs.run_check``
and turns the report into one row (:func:`check_row`: the columns of
``survey.engine.COLUMNS``). It never raises: any exception becomes a row with
``status = "failed"``, ``error_kind`` "input" (the input's fault: an answer, reused on
resume) or "exception" (computed again on resume), and the message in ``error``.

Per worker process, what does not depend on the record is made once per run key
(:func:`worker_setup`, a bounded module-level cache): the problem file as the quake
reader needs it and the ``Model`` (its compiled Functions). Everything else is the check's
own path, so that a row is ``quake check`` of its set whatever the worker did before: the
home is chosen per set as the check chooses it (its rooms may come from the rooms caches,
which hold only what is solved again bit for bit).

Extra figures beyond the report: the peaks of the record as read (integrated from rest,
unprocessed) against the processed ones; the binding limit of each scale search, by one
check just beyond the scale found; the peaks and the ``feasible_except_*`` flags of the
motor sizing (``survey.sizing``).
"""

from __future__ import annotations

import math
import os
import time
import traceback
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from capaman_opt.caching import LRU
from capaman_opt.errors import InputError
from capaman_opt.ground_motion.processing import integrate
from capaman_opt.limits import DEG
from capaman_opt.quake.home import HomeChoice
from capaman_opt.quake.mapping import to_platform
from capaman_opt.quake.ramp import checked
from capaman_opt.quake.runs import CheckRun, QuakeJob, run_check
from capaman_opt.quake.similitude import Similitude
from capaman_opt.survey.sets import AXES, RecordSet, RunSpec, base_row, event_station

_COLUMNS_BY_AXIS = [(q, u) for q, u in (("a", "mps2"), ("v", "mps"), ("d", "m"))]
_MOTOR = ("torque", "speed", "torque_speed", "continuous_torque")


@dataclass
class WorkerSetup:
    """A worker process's set-up for one run key: the problem as parsed and the Model."""

    problem: Any
    model: Any = None


_SETUPS = LRU(4)  # run keys kept per process (a worker serves one survey at a time, usually)


def worker_setup(spec: RunSpec) -> WorkerSetup:
    """This process's set-up for ``spec.key`` (made on first use, the least recent dropped beyond 4).

    The problem travels as text (a remote worker may not see the client's files) and is
    parsed here once, under its own file name, so that messages name it as the user does.
    """
    from capaman_opt.io import problem_file

    def make() -> WorkerSetup:
        problem = None
        if spec.problem_text is not None:
            problem = problem_file.loads(spec.problem_text, Path(spec.problem_file or "problem.toml"))
        return WorkerSetup(problem)

    return _SETUPS.get(spec.key, make)


@dataclass
class _SurveyJob(QuakeJob):
    """A ``QuakeJob`` that keeps the motion and home it made (``last``) for the row's figures and
    the binding-limit checks; the home itself is the check's (``QuakeJob.home_of``)."""

    last: tuple | None = None

    def home_of(self, motion: Any) -> HomeChoice:
        home = super().home_of(motion)
        self.last = (motion, home)
        return home


def _select(records: list, rset: RecordSet, job_axes: Any) -> tuple[list, Any]:
    """The set's channels (in the set's order) and their axes; the run's axes when the set gives none."""
    if not any(c.channel is not None or c.axes for c in rset.components):
        return records, job_axes
    picked, axes = [], []
    for c in rset.components:
        chans = [r for r in records if r.source == c.file]
        if c.channel is not None:
            want = c.channel.strip().lower()
            chans = [r for r in chans if r.component.strip().lower() == want]
            if not chans:
                have = ", ".join(repr(r.component) for r in records if r.source == c.file) or "none"
                raise InputError(f"{c.shown}: no channel {c.channel!r} (channels: {have})")
        if c.axes and len(c.axes) != len(chans):
            raise InputError(
                f"{c.shown}: {len(c.axes)} axes given for {len(chans)} channel(s) "
                f"({', '.join(r.component for r in chans)}); give one per channel, '-' to skip one"
            )
        picked.extend(chans)
        axes.extend(c.axes or [None] * len(chans))
    if all(a is None for a in axes):
        return picked, job_axes
    return picked, [None if a in (None, "-") else a for a in axes]


def relabel(msg: str, setup: WorkerSetup | None, spec: RunSpec, rset: RecordSet | None = None) -> str:
    """A message with the set's absolute paths named as the user gave them."""
    for c in rset.components if rset is not None else ():
        msg = msg.replace(c.file, c.shown)
    return msg


def read_job(spec: RunSpec, rset: RecordSet, setup: WorkerSetup | None = None) -> _SurveyJob:
    """The quake job of one set: its files read, its channels and axes picked, the worker's Model."""
    from capaman_opt.io import quake_problem

    setup = setup or worker_setup(spec)
    job = quake_problem.read(spec.options(rset.files, None), problem=setup.problem)
    records, axes = _select(list(job.records), rset, job.axes)
    if setup.model is None:
        setup.model = job.model  # the same problem text gives the same model: the first one serves every set
    kw = {f.name: getattr(job, f.name) for f in fields(QuakeJob)}
    # each set is processed once per survey: no disk cache of processed records (it would only churn)
    kw.update(records=records, axes=axes, model=setup.model, name=rset.id, processed=None)
    return _SurveyJob(**kw)


def run_set(spec: RunSpec, rset: RecordSet) -> dict:
    """The task: one record set checked, as one row (never raises; a failure is a row with ``error``)."""
    t0 = time.perf_counter()
    row = base_row(rset)
    setup = None
    try:
        setup = worker_setup(spec)
        job = read_job(spec, rset, setup)
        run = run_check(job)
        checked = check_row(job, run)
        notes = [n for n in (row.get("notes"), checked.pop("notes", None)) if n]
        # the catalogue's columns stand over what the record's header says (e.g. its station's name)
        row.update({k: v for k, v in checked.items() if k not in dict(rset.meta)})
        row["notes"] = "; ".join(notes) or None
        row["status"] = "ok"
    except Exception as e:  # one bad set never stops a survey: the message is the row's answer
        row["status"] = "failed"
        row["error_kind"] = "input" if isinstance(e, InputError) else "exception"
        row["error"] = relabel(str(e) or type(e).__name__, setup, spec, rset)
        if not isinstance(e, InputError):  # a bug, not the input: say where
            tb = traceback.extract_tb(e.__traceback__)[-1] if e.__traceback__ else None
            at = f" (at {Path(tb.filename).name}:{tb.lineno})" if tb else ""
            row["error"] = f"{type(e).__name__}: {row['error']}{at}"
    row["elapsed_s"] = time.perf_counter() - t0
    row["worker"] = _worker_name()
    return row


def _worker_name() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError):
        return f"pid {os.getpid()}"


# --------------------------------------------------------------------------- the row
def _fin(x: Any) -> float | None:
    return float(x) if x is not None and math.isfinite(float(x)) else None


def _pct_removed(processed: float | None, raw: float | None) -> float | None:
    if processed is None or not raw:
        return None
    return 100.0 * (1.0 - processed / raw)


def _raw_peaks(records: list, motion: Any, comps: list[dict]) -> tuple[float, float, float]:
    """Largest peak |a|, |v|, |d| over the mapped components as read (the check's window, integrated from rest)."""
    n, dt = len(motion.t), motion.dt
    i0 = int(round(motion.t0 / dt))
    pa = pv = pd = 0.0
    j = 0
    for c in comps:
        while j < len(records) and not (records[j].source == c["file"] and records[j].component == c["component"]):
            j += 1
        if j == len(records):
            break
        a = c["sign"] * np.asarray(records[j].accel[i0 : i0 + n], float)
        v, d = integrate(a, dt)
        pa, pv, pd = (max(p, float(np.max(np.abs(x)))) for p, x in ((pa, a), (pv, v), (pd, d)))
        j += 1
    return pa, pv, pd


def _binding(job: _SurveyJob, motion: Any, home: HomeChoice, sim: Similitude) -> str | None:
    """The name of the worst violated limit at ``sim`` (one check, stopped at the first IK failure)."""
    rc = checked(lambda k: to_platform(motion, sim, home, rate_hz=job.rate_hz, ramp=job.ramp, ramp_level=k,
                                       ramp_accel_fraction=job.ramp_accel_fraction),
                 job.model, job.limits, mode="verdict", ik_cond_max=job.ik_cond_max, max_failures=0)  # fmt: skip
    return rc.violations[0].check.name if rc.violations else None


def _search_figures(job: _SurveyJob, rep: dict, motion: Any, home: HomeChoice) -> dict:
    """max_length_scale, min_time_scale and the limits that bind them (one check just beyond each)."""
    out: dict[str, Any] = {k: _fin(rep[k]) if rep.get(k) is not None else None
                           for k in ("max_length_scale", "min_time_scale")}  # fmt: skip
    if not job.search:
        return out
    for k in ("max_length_scale", "min_time_scale"):
        out[f"{k}_is_bound"] = bool(rep.get(f"{k}_is_bound")) if out[k] is not None else None
    ml, mt = rep.get("max_length_scale_search") or {}, rep.get("min_time_scale_search") or {}
    if ml.get("infeasible_at") is not None:
        sim = Similitude(length_scale=ml["infeasible_at"], time_scale=job.time_rule)
        out["binding_limit"] = _binding(job, motion, home, sim)
    if mt.get("infeasible_at") is not None:
        sim = Similitude(length_scale=job.similitude.resolved_length_scale(), time_scale=mt["infeasible_at"])
        out["time_binding_limit"] = _binding(job, motion, home, sim)
    if out["max_length_scale"] is None:
        out["error"] = f"no feasible length scale: {rep.get('max_length_scale_reason')}"
    return out


def _motor_figures(run: CheckRun, limits: Any) -> dict:
    """Peaks at the given scales and which limits hold without the motor's (sizing, see ``survey.sizing``).

    The peaks are the record's demand: over the samples away from the unreachable spans and their
    approach (``QuakeCheck.demand``), given whenever the IK ran over the whole record; the RMS torques
    per crank over the record and its D5-95 window (``QuakeCheck.torque_rms``).
    """
    qc = run.check
    out: dict[str, Any] = {}
    whole = qc.evaluation is not None and bool(qc.valid.all())

    def holds(without: tuple[str, ...]) -> bool:
        return whole and all(c.ok for c in qc.checks if c.name not in without)

    out["feasible_except_torque"] = holds(("torque",))
    out["feasible_except_continuous"] = holds(("continuous_torque",))
    out["feasible_except_speed"] = holds(("speed",))
    out["feasible_any_motor"] = holds(_MOTOR)
    line = limits.stall_torque is not None and limits.no_load_speed is not None
    out["feasible_except_line"] = holds(("torque_speed",)) if line else None
    attempted = qc.attempted is None or bool(qc.attempted.all())
    if qc.evaluation is None or not attempted:
        return out
    ev = qc.evaluation
    keep = qc.demand[qc.valid]
    if keep.any():
        tau, w = np.abs(ev.tau[keep]), np.abs(ev.traj.alpha_dot[keep])
        out["peak_torque_Nm"] = float(np.max(tau))
        out["peak_speed_degps"] = float(np.max(w)) / DEG
        if line:
            u = w / limits.no_load_speed
            # |tau| <= stall (1 - |w| / no_load) at every sample: the least stall torque, at this no-load speed
            out["stall_torque_needed_Nm"] = float(np.max(tau / (1.0 - u))) if np.all(u < 1.0) else None
    out["peak_stroke_m"] = float(np.max(np.abs(ev.s)))
    out["peak_rotation_deg"] = _fin(qc.parasitic["angle_deg"]["peak"])
    for win, suffix in (("record", ""), ("d5_95", "_d5_95")):
        rms = qc.torque_rms.get(win, np.full(3, np.nan))
        for k in range(3):
            out[f"rms_torque{k + 1}{suffix}_Nm"] = _fin(rms[k])
        out[f"rms_torque{suffix}_Nm"] = _fin(np.nanmax(rms)) if np.isfinite(rms).any() else None
    if not keep.all():  # the approach to an unreachable span: its own peak, not the record's demand
        out["approach_peak_torque_Nm"] = float(np.max(np.abs(ev.tau[~keep])))
    return out


def _intensity_columns(intensity: dict) -> dict:
    """The set's intensity measures (each the larger horizontal's) as read and after processing."""
    raw, done = (intensity.get("set") or {}).get("as_read") or {}, (intensity.get("set") or {}).get("processed") or {}
    out = {k: _fin(raw[k]) if raw.get(k) is not None else None for k in ("arias_mps", "d5_75_s", "d5_95_s", "cav_mps")}
    processed = {"arias_processed_mps": "arias_mps", "d5_95_processed_s": "d5_95_s", "cav_processed_mps": "cav_mps"}
    for col, k in processed.items():
        out[col] = _fin(done[k]) if done.get(k) is not None else None
    return out


def check_row(job: _SurveyJob, run: CheckRun) -> dict:
    """The row's figures from a set's check: the record's own, the verdict, the peaks, the searches."""
    rep = run.report
    motion, home = job.last
    row: dict[str, Any] = {}
    comps = rep["records"]
    ev, st = "", ""
    for c in comps:
        ev, st = event_station(c.get("description", ""), c.get("component", ""))
        if ev or st:
            break
    row.update(event=ev, station=st, components=";".join(c["component"] for c in comps),
               axes=";".join(c["axis"] for c in comps), npts=len(motion.t), dt_s=motion.dt,
               duration_s=float(motion.t[-1]))  # fmt: skip
    peaks = motion.peaks()
    for q, u in _COLUMNS_BY_AXIS:
        key = {"a": "accel_mps2", "v": "vel_mps", "d": "disp_m"}[q]
        vals = {a: p[key] for a, p in peaks.items()}
        for a in AXES:
            row[f"pg{q}_{a}_{u}"] = _fin(vals[a]) if a in vals else None
        row[f"pg{q}_{u}"] = _fin(max(vals.values()))
    raw = _raw_peaks(job.records, motion, comps)
    for (q, u), r in zip(_COLUMNS_BY_AXIS, raw, strict=True):
        row[f"pg{q}_raw_{u}"] = r
        row[f"pg{q}_removed_pct"] = _pct_removed(row[f"pg{q}_{u}"], r)
    sim = rep["similitude"]
    row.update(length_scale=sim["length_scale"], time_scale=sim["time_scale"], feasible=bool(rep["feasible"]))
    viol = run.check.violations or (run.table.violations if run.table is not None else [])
    row["worst_limit"] = viol[0].check.name if viol else None
    row.update(_motor_figures(run, job.limits))
    row.update(_search_figures(job, rep, motion, home))
    row.update(_intensity_columns(rep.get("intensity") or {}))
    flipped = [c["component"] for c in comps if c.get("sign", 1.0) < 0]
    if flipped:
        note = f"{', '.join(flipped)} flipped to positive up"
        row["notes"] = "; ".join(n for n in (row.get("notes"), note) if n)
    row["details"] = {"home_alpha_deg": home.to_dict()["alpha_deg"], "home_how": home.how,
                      "verdict": rep.get("verdict", []),
                      "max_length_scale_reason": rep.get("max_length_scale_reason"),
                      "min_time_scale_reason": rep.get("min_time_scale_reason")}  # fmt: skip
    return row
