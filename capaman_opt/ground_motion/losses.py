"""What processing removed from each record component, and the step that removed it.

"Before" is the record as read (SI, sign applied, the record window kept), integrated from
rest by the trapezoid rule with no demean, baseline, taper or filter; "after" is the
processed motion the table is asked to reproduce. When processing removes more than
:data:`LOSS_WARN` of the peak acceleration or velocity, the record is processed again with
each step off in turn: the step whose removal gives back the most names the setting to
change. The displacement is reported but not warned about: the plain double integral of a
record drifts, and removing that drift is what the baseline corrections are for.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np

from capaman_opt.ground_motion.processing import Ground, ProcessingSettings, integrate, process

#: Share of a peak (PGA, PGV) whose removal by processing is said on screen, with its cause.
LOSS_WARN = 0.05
#: How "before" is computed (a key of each component's entry in report.json).
BEFORE = (
    "the record as read (SI, sign applied, window kept), integrated from rest by the trapezoid rule, "
    "with no demean, baseline, taper or filter"
)
_QTY = (("pga", "PGA", "mps2", "m/s^2", 1.0), ("pgv", "PGV", "mps", "m/s", 1.0), ("pgd", "PGD", "m", "mm", 1e3))
_WARNED = ("pga", "pgv")  # in the order of the series (accel, vel) integrated from the record
_KEEPS = {"displacement_baseline_order": " (it brings the motion's end back to rest near home)"}


def _peaks(accel: np.ndarray, vel: np.ndarray, disp: np.ndarray) -> dict[str, float]:
    return {"pga": float(np.max(np.abs(accel))), "pgv": float(np.max(np.abs(vel))), "pgd": float(np.max(np.abs(disp)))}


def component_losses(raw: np.ndarray, dt: float, settings: ProcessingSettings, ground: Ground) -> dict:
    """Peaks before and after processing of one component, the share removed, and the cause above LOSS_WARN.

    Parameters
    ----------
    raw : (n,) the component as read, in m/s^2 (sign applied, window kept).
    dt : sample step (s).
    settings : the processing settings ``ground`` was made with.
    ground : the processed component (``processing.process(raw, dt, settings)``).

    Returns
    -------
    dict with ``pga_before_mps2``, ``pga_after_mps2``, ``pgv_before_mps``, ``pgv_after_mps``,
    ``pgd_before_m``, ``pgd_after_m``, ``removed_rel`` (per quantity, 1 - after / before),
    ``causes`` (per warned quantity above LOSS_WARN: the step, its problem-file key, the share
    left removed without it, the advice) and ``before`` (how "before" is computed).
    """
    raw = np.asarray(raw, float)
    series = (raw, *integrate(raw, dt))
    before = _peaks(*series)
    after = _peaks(ground.accel, ground.vel, ground.disp)
    out: dict = {}
    for q, _, unit, _, _ in _QTY:
        out[f"{q}_before_{unit}"] = before[q]
        out[f"{q}_after_{unit}"] = after[q]
    removed = {q: (1.0 - after[q] / before[q]) if before[q] > 0 else 0.0 for q in before}
    out["removed_rel"] = removed
    warned = [q for q in _WARNED if removed[q] > LOSS_WARN]
    t_pk = {q: int(np.argmax(np.abs(series[j]))) * dt for j, q in enumerate(_WARNED)}
    out["causes"] = _causes(raw, dt, settings, warned, before, removed, t_pk) if warned else {}
    out["before"] = BEFORE
    return out


def _causes(
    raw: np.ndarray,
    dt: float,
    s: ProcessingSettings,
    warned: list[str],
    before: dict[str, float],
    removed: dict[str, float],
    t_pk: dict[str, float],
) -> dict[str, dict]:
    """Per warned quantity, the step whose switching off gives back the most of it (the record processed
    again with each step off in turn; the steps interact, so the shares need not add up)."""
    best: dict[str, dict] = {}
    for q in warned:
        for label, key, off, advice in _steps(s, dt, raw.size * dt, t_pk[q]):
            g = process(raw, dt, off)
            left = 1.0 - _peaks(g.accel, g.vel, g.disp)[q] / before[q]
            if q not in best or removed[q] - left > best[q]["share_rel"]:
                best[q] = {"step": label, "key": key, "value": _value(s, key), "removed_rel_without": left,
                           "share_rel": removed[q] - left, "advice": advice}  # fmt: skip
    return best


def _value(s: ProcessingSettings, key: str) -> object:
    return s.to_dict()[key]


def _steps(
    s: ProcessingSettings, dt: float, duration: float, t_pk: float
) -> list[tuple[str, str, ProcessingSettings, str]]:
    """(label, ``[processing]`` key, the settings with that step off, advice) of each step that is on."""
    out = []
    nyq = 0.5 / dt
    if s.bandpass_hz is not None:
        lo, hi = s.bandpass_hz
        if hi is not None:
            keep = "[processing] bandpass_hz" + (f' = [{lo:g}, "off"]' if lo is not None else ' = "off"')
            out.append((
                f"low-pass at {hi:g} Hz", "bandpass_hz", replace(s, bandpass_hz=None if lo is None else (lo, None)),
                f"raise the low-pass corner, the second entry of [processing] bandpass_hz (now {hi:g} Hz; "
                f"below the record's Nyquist {nyq:g} Hz), or switch it off with {keep}",
            ))  # fmt: skip
        if lo is not None:
            out.append((
                f"high-pass at {lo:g} Hz", "bandpass_hz", replace(s, bandpass_hz=None if hi is None else (None, hi)),
                f"lower the high-pass corner, the first entry of [processing] bandpass_hz (now {lo:g} Hz)",
            ))  # fmt: skip
    if s.taper_fraction > 0:
        out.append((
            f"end taper on {100 * s.taper_fraction:g} % of the record at each end", "taper_fraction",
            replace(s, taper_fraction=0.0),
            f"lower [processing] taper_fraction (now {s.taper_fraction:g}: the first and last "
            f"{s.taper_fraction * duration:.3g} s are tapered, its peak is at {t_pk:.3g} s "
            "of the window; 0 = off)",
        ))  # fmt: skip
    for key, label in (("baseline_order", "acceleration baseline"), ("displacement_baseline_order",
                                                                      "displacement baseline")):  # fmt: skip
        order = getattr(s, key)
        if order is not None:
            out.append((f"{label} of order {order}", key, replace(s, **{key: None}),
                        f'lower [processing] {key} (now {order}) or set it to "off"{_KEEPS.get(key, "")}'))  # fmt: skip
    if s.demean:
        out.append(("demean", "demean", replace(s, demean=False), "set [processing] demean = false"))
    return out


def _num(v: float | None, fmt: str, f: float = 1.0) -> str:
    return "-" if v is None or not math.isfinite(v) else format(v * f, fmt)


def _pct(before: float, after: float) -> str:
    return f"{100 * (after / before - 1):+.1f} %" if before > 0 else "-"


def loss_lines(losses: dict[str, dict]) -> list[str]:
    """Screen lines of report.json ``processing.losses``: per axis the peaks before -> after with the
    change, then a line per warned share above LOSS_WARN naming its cause and setting."""
    lines, warn = [], []
    for axis, e in losses.items():
        parts = []
        for q, name, unit, shown, f in _QTY:
            b, a = e[f"{q}_before_{unit}"], e[f"{q}_after_{unit}"]
            parts.append(f"{name} {b * f:.4g} -> {a * f:.4g} {shown} ({_pct(b, a)})")
        lines.append(f"  processing: {axis} " + ", ".join(parts))
        for q, c in e.get("causes", {}).items():
            name, unit, shown = next((n, u, s) for k, n, u, s, _ in _QTY if k == q)
            b, a = e[f"{q}_before_{unit}"], e[f"{q}_after_{unit}"]
            warn.append(
                f"  ! processing removes {100 * e['removed_rel'][q]:.1f} % of the {axis} {name} "
                f"({b:.4g} -> {a:.4g} {shown}), the most by the {c['step']} (without it {name} "
                f"{b * (1 - c['removed_rel_without']):.4g} {shown}): to keep it, {c['advice']}"
            )
    return lines + warn


def peer_lines(peer: dict[str, dict]) -> list[str]:
    """Screen lines of report.json ``processing.peer_displacement``: per axis the peak ratio and correlation."""
    lines = []
    for axis, e in peer.items():
        name = Path(e["file"]).name
        if "error" in e:
            lines.append(f"  PEER displacement, {axis} ({name}): not compared ({e['error']})")
            continue
        lines.append(
            f"  PEER displacement, {axis} ({name}): peak ratio {_num(e['peak_ratio'], '.3f')} "
            f"(ours {_num(e['peak_1'], '.1f', 1e3)} mm, PEER {_num(e['peak_2'], '.1f', 1e3)} mm), correlation "
            f"{_num(e['correlation'], '.3f')}, RMS difference {_num(e['rms_diff'], '.2f', 1e3)} mm "
            f"({_num(e['rms_diff_rel'], '.1f', 100)} %)"
        )
    return lines


def chain_lines(report: dict) -> list[str]:
    """Screen lines naming, per axis, the steps that processed the record and whose processing it came with."""
    lines = []
    per = report.get("processing", {}).get("per_component", [])
    for c, st in zip(report.get("records", []), per, strict=False):
        by = c.get("processed_by")
        kind = f"as processed by its agency ({by})" if by else "raw record"
        steps = st.get("steps") or []
        extra = [x for x in steps if x != "trapezoid integration"]
        note = "; steps from [processing]" if by and extra else ""
        lines.append(f"  processing: {c['axis']} {kind}{note}: {', '.join(steps)}")
    return lines


def processing_lines(report: dict) -> list[str]:
    """The screen summary's processing lines of a check's or fit's report.json: the steps, losses, then PEER."""
    p = report.get("processing", {})
    return chain_lines(report) + loss_lines(p.get("losses", {})) + peer_lines(p.get("peer_displacement", {}))
