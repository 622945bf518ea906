"""The report dictionaries of a quake run (report.json), each built once here.

- :func:`limits_report`: per limit, the worst crank's entry (peak, limit, margin, times)
  with ``per_crank``, and the peaks of quantities no limit bounds; :func:`fit_limits_report`
  the same entries for a fit's dense check.
- :func:`parasitic`: the rotation of the platform away from home (theta, phi, psi).
- :func:`check_report`, :func:`run_report`: the check's part and the common part;
  :func:`unreachable_report` the check's unreachable spans.
- :func:`peer_displacement`: our processed displacement against PEER's own.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from capaman_opt.ground_motion.spectra import compare_displacement
from capaman_opt.limits import DEG, LimitCheck, Limits
from capaman_opt.limits import limits_report as limits_report_of
from capaman_opt.model.model import Evaluation, pose_rotation, rotation_angle
from capaman_opt.quake.defaults import IK_TOL
from capaman_opt.quake.verdict import runs

if TYPE_CHECKING:  # types only: the check imports this module
    from capaman_opt.quake.feasibility import QuakeCheck
    from capaman_opt.quake.ground import RecordMotion
    from capaman_opt.quake.home import HomeChoice
    from capaman_opt.quake.similitude import Similitude
    from capaman_opt.quake.target import PlatformTarget


def finite_or_none(x: float) -> float | None:
    """x as a float, or None when it is not finite (JSON has no NaN)."""
    return float(x) if math.isfinite(x) else None


def parasitic(ev: Evaluation | None, home_pose: np.ndarray, t_record: np.ndarray | None = None) -> dict:
    """Per rotation angle (theta, phi, psi): home value, peak and RMS deviation from home (deg), and when;
    ``angle_deg``: the same of the whole rotation from home (the angle of R_home^T R, ``model.rotation_angle``:
    what ``[limits] parasitic_rotation_deg`` bounds).

    ``t_record`` : (N,) record time of the evaluation's samples, to say when in record time too.
    """
    out = {}
    devs = {}
    if ev is not None:
        devs = {f"{n}_deg": np.degrees(ev.pose[:, 3 + j] - home_pose[3 + j]) for j, n in enumerate(("theta", "phi",
                                                                                                   "psi"))}  # fmt: skip
        devs["angle_deg"] = np.degrees(rotation_angle(ev.R, pose_rotation(home_pose)))
    homes = {f"{n}_deg": math.degrees(home_pose[3 + j]) for j, n in enumerate(("theta", "phi", "psi"))}
    homes["angle_deg"] = 0.0
    for key, home in homes.items():
        if ev is None:
            out[key] = {"home": home, "peak": math.nan, "rms": math.nan, "t_s": math.nan}
            continue
        dev = devs[key]
        i = int(np.argmax(np.abs(dev)))
        e = {"home": home, "peak": float(abs(dev[i])), "rms": float(np.sqrt(np.mean(dev**2))), "t_s": float(ev.t[i])}
        if t_record is not None:
            e["t_record_s"] = float(t_record[i])
        out[key] = e
    return out


def limits_report(qc: QuakeCheck) -> dict[str, dict]:
    """Per limit name: the worst crank's entry (peak, limit, margin, t_s, t_record_s, crank) plus ``per_crank``.

    The dynamic limits' peaks are the record's demand, away from the unreachable spans (``QuakeCheck.demand``);
    next to a span, ``approach_peak`` and its times give the approach's own (``feasibility``). Limits that are
    not set are listed with ``checked: false`` and the peak the motion reaches, so the report shows every
    quantity a limit could bound.
    """
    idx = np.flatnonzero(qc.valid)
    tr = qc.target.t_record

    def t_rec(c: LimitCheck) -> float:
        i = c.index if c.name in ("ik", "ik_cond") else int(idx[c.index])
        return float(tr[i]) if 0 <= i < len(tr) else math.nan

    out = limits_report_of(qc.checks, t_rec, qc.approach_checks)
    if qc.evaluation is not None:
        extra = unlimited_peaks(qc.evaluation, tr[idx], qc.demand[idx])
        extra["parasitic_rotation"] = {"checked": False, "peak": qc.parasitic["angle_deg"]["peak"], "limit": None,
                                       "margin": None, "t_s": qc.parasitic["angle_deg"]["t_s"],
                                       "t_record_s": finite_or_none(qc.parasitic["angle_deg"].get("t_record_s",
                                                                                                  math.nan)),
                                       "crank": None, "unit": "deg"}  # fmt: skip
        rms = np.fmax(qc.torque_rms["record"], qc.torque_rms["d5_95"])
        if np.isfinite(rms).any():
            k = int(np.nanargmax(rms))
            extra["continuous_torque"] = {"checked": False, "peak": float(rms[k]), "limit": None, "margin": None,
                                          "t_s": None, "t_record_s": None, "crank": k + 1, "unit": "N m",
                                          "window": "the larger of torque_rms record_Nm and d5_95_Nm"}  # fmt: skip
        out.update({k: v for k, v in extra.items() if k not in out})
    return out


def unlimited_peaks(ev: Evaluation, t_record: np.ndarray, demand: np.ndarray | None = None) -> dict[str, dict]:
    """The peak of every quantity a limit could bound, as ``checked: false`` entries; the dynamic ones
    (torque, speed, acceleration) over the ``demand`` samples only (default all), when there is one."""
    dyn = np.ones(len(ev.t), bool) if demand is None or not np.any(demand) else np.asarray(demand, bool)
    peaks = {
        "torque": (np.abs(ev.tau), "N m", 1.0, dyn),
        "speed": (np.abs(ev.traj.alpha_dot), "deg/s", DEG, dyn),
        "accel": (np.abs(ev.traj.alpha_ddot), "deg/s^2", DEG, dyn),
        "stroke": (np.abs(ev.s), "m", 1.0, None),
        "cone": (ev.cone[:, None], "deg", DEG, None),
        "cond": (ev.cond[:, None], "", 1.0, None),
    }
    out: dict[str, dict] = {}
    for name, (v, unit, f, keep) in peaks.items():
        if keep is not None:
            v = np.where(keep[:, None], v, -np.inf)
        i, k = np.unravel_index(int(np.argmax(v)), v.shape)
        out[name] = {
            "checked": False,
            "peak": float(v[i, k] / f),
            "limit": None,
            "margin": None,
            "t_s": float(ev.t[i]),
            "t_record_s": finite_or_none(t_record[i]),
            "crank": int(k) + 1 if v.shape[1] == 3 else None,
            "unit": unit,
        }
    a = np.degrees(ev.traj.alpha)
    out["crank_range"] = {"checked": False, "limit": None, "min_deg": float(a.min()), "max_deg": float(a.max())}
    return out


def fit_limits_report(checks: list[LimitCheck], t: np.ndarray, t_record: np.ndarray) -> dict[str, dict]:
    """The fit's dense check in the one limits shape (``t``, ``t_record`` its samples)."""
    return limits_report_of(checks, lambda c: float(t_record[int(np.argmin(np.abs(t - c.t_s)))]))


def check_report(qc: QuakeCheck) -> dict:
    """The check's part of report.json: feasible, verdict, limits, parasitic rotation, target summary."""
    tg = qc.target
    rec = np.isfinite(tg.t_record)
    return {
        "feasible": qc.feasible,
        "verdict": qc.verdict,
        "violations": [
            {
                "limit": v.check.name,
                "crank": v.check.crank,
                "sentence": v.sentence,
                "intervals_s": [[float(tg.t[a]), float(tg.t[b])] for a, b in v.intervals],
                "intervals_record_s": [
                    [finite_or_none(tg.t_record[a]), finite_or_none(tg.t_record[b])] for a, b in v.intervals
                ],
            }
            for v in qc.violations
        ],
        "unreachable": unreachable_report(qc),
        "approach": approach_report(qc),
        "limits": limits_report(qc),
        "torque_rms": torque_rms_report(qc),
        "ik": {
            "samples": int(len(tg.t)),
            "converged": int(np.count_nonzero(qc.ik.converged)),
            "max_residual_m": float(np.max(qc.ik.residual)),
            "max_cond": float(np.nanmax(np.where(qc.ik.converged, qc.ik.cond, np.nan)))
            if qc.ik.converged.any()
            else None,
            "cond_max": qc.ik_cond_max,
            "tol_m": IK_TOL,
        },
        "parasitic_rotation": qc.parasitic,
        "target": {
            "axes": list(tg.axes),
            "samples": int(len(tg.t)),
            "duration_s": float(tg.t[-1]),
            "record_samples": int(np.count_nonzero(rec)),
            "dt_s": tg.dt,
            "time_scale": tg.time_scale,
            "length_scale": tg.length_scale,
            "peaks_table": tg.peaks(),
        },
    }


def approach_report(qc: QuakeCheck) -> dict:
    """The approach windows of a check's unreachable spans: the rule and each window.

    ``rule`` in words, ``cond_ratio``, ``home_ik_cond``, ``cond_threshold`` (the IK condition above which a
    reachable sample next to a span is its approach), ``samples`` left out of the demand, and ``windows``:
    each contiguous window's ``t_s``, ``t_record_s`` [start, end] and ``samples`` (empty without spans).
    """
    t, tr = qc.target.t, qc.target.t_record
    near = qc.approach if qc.approach is not None else np.zeros(len(t), bool)
    windows = [{"t_s": [float(t[a]), float(t[b])], "t_record_s": [finite_or_none(tr[a]), finite_or_none(tr[b])],
                "samples": b - a + 1} for a, b in runs(near)]  # fmt: skip
    return {
        "rule": "the reachable samples next to an unreachable span whose IK condition exceeds cond_ratio times "
        "its value at home; the dynamic limits' peaks leave them out (approach_peak gives theirs)",
        **qc.approach_rule,
        "samples": int(np.count_nonzero(near)),
        "windows": windows,
    }


def torque_rms_report(qc: QuakeCheck) -> dict:
    """The RMS torque per crank over the record's rows (``record_Nm``) and over its D5-95 window
    (``d5_95_Nm``), both over the demand samples (away from the unreachable spans and their approach),
    with the D5-95 window in table and record time (``d5_95_t_s``, ``d5_95_t_record_s``)."""
    r = {k: [finite_or_none(float(x)) for x in v] for k, v in qc.torque_rms.items()}
    w = qc.d5_95_s
    return {
        "record_Nm": r.get("record"),
        "d5_95_Nm": r.get("d5_95"),
        "d5_95_t_s": list(w) if w is not None else None,
        "d5_95_t_record_s": [finite_or_none(float(x)) for x in qc.target.record_time(np.array(w))] if w else None,
        "method": "sqrt of the trapezoid integral of tau^2 over the window's demand samples / their duration; "
        "D5-95 from the Husid curve of the target's acceleration (every mapped axis)",
        "unit": "N m",
    }


def unreachable_report(qc: QuakeCheck) -> list[dict]:
    """The unreachable spans of a check, in time order (empty when every attempted sample is reachable).

    Each: ``t_s``, ``t_record_s`` [start, end] (record time None on ramp rows), ``miss_mm`` (the
    distance from the target to the nearest reachable position, largest over the span),
    ``samples``, ``axis`` (the axis the target leaves on), ``offset_mm`` (nearest reachable
    position minus the target, x, y, z) and ``cause`` ("no pose" or "IK condition").
    """
    t, tr = qc.target.t, qc.target.t_record
    out = []
    for sp in qc.unreachable:
        off = sp.offset_m if sp.offset_m is not None else np.zeros(3)
        out.append({
            "t_s": [float(t[sp.start]), float(t[sp.end])],
            "t_record_s": [finite_or_none(tr[sp.start]), finite_or_none(tr[sp.end])],
            "miss_mm": sp.miss_m * 1e3,
            "samples": sp.samples,
            "axis": sp.axis,
            "offset_mm": [float(x) * 1e3 for x in off],
            "cause": "IK condition" if sp.cond_only else "no pose",
        })  # fmt: skip
    return out


def run_report(
    name: str,
    motion: RecordMotion,
    home: HomeChoice,
    target: PlatformTarget,
    similitude: Similitude,
    *,
    time_rule: float | None,
    limits: Limits,
    limits_source: str,
    ik_cond_max: float,
    problem: dict | None,
    peer: dict | None = None,
) -> dict:
    """The part of report.json common to ``quake check`` and ``quake fit``.

    ``time_rule`` None: time scale sqrt(L); ``peer``: PEER's displacement series by
    record file (see :func:`peer_displacement`); ``problem``: the problem file as a dict.
    """
    f = similitude.factors()
    if time_rule is None:
        rule = "time_scale = sqrt(length_scale)"
    elif similitude.amplitude_scale is not None:
        rule = "amplitude scale (length_scale = amplitude_scale * time_scale^2)"
    else:
        rule = "explicit time scale"
    return {
        "name": name,
        "records": motion.components,
        "axes": {c["axis"]: c["component"] for c in motion.components},
        "similitude": {"length_scale": f["length"], "time_scale": f["time"], "rule": rule, "factors": f},
        "home": home.to_dict(),
        "processing": {
            "settings": motion.settings[0]["processing"],
            "per_component": motion.settings,
            "record_window_s": [motion.t0, motion.t0 + float(motion.t[-1])],
            "record_peaks": motion.peaks(),
            "losses": {c["axis"]: motion.losses[j] for j, c in enumerate(motion.components) if j < len(motion.losses)},
            "peer_displacement": peer_displacement(motion, peer or {}),
        },
        "ramp": target.info["ramp"],
        "grid": {"solve": target.info["grid"], "rate_hz": target.info["rate_hz"]},
        "limits_used": {"source": limits_source, "values": limits.to_file_dict(), "ik_cond_max": ik_cond_max},
        "problem": problem,
    }


def peer_displacement(motion: RecordMotion, peer: dict[str, dict]) -> dict:
    """Our processed displacement against PEER's own, per axis (``spectra.compare_displacement``,
    PEER's as the reference, record time, the same window).

    ``peer`` : by record file, PEER's displacement beside it as read by the io layer:
    ``{"file", "disp" (m), "dt" (s)}``, or ``{"file", "error"}`` when it could not be read.
    """
    out: dict[str, Any] = {}
    for j, c in enumerate(motion.components):
        p = peer.get(c["file"])
        if p is None:
            continue
        if "error" in p:
            out[c["axis"]] = {"file": p["file"], "error": p["error"]}
            continue
        d2, dt = p["disp"], p["dt"]
        i0 = int(round(motion.t0 / motion.dt))
        n = min(len(motion.t), len(d2) - i0)
        if abs(dt - motion.dt) > 1e-9 * dt or n < 4:
            out[c["axis"]] = {"file": p["file"], "error": "sample step or length differs from the record"}
            continue
        cmp = compare_displacement(motion.disp[:n, j], c["sign"] * d2[i0 : i0 + n])
        out[c["axis"]] = {"file": p["file"], "samples": n, **cmp, "units": "m (peaks, rms_diff)"}
    return out
