"""The return ramp to rest at home after a record that ends in motion, planned under the limits.

**Law.** Two parts, per axis, on the target's own grid, both jerk-limited and gentle: the
platform's acceleration on the ramp stays within ``max_accel_fraction`` (default
:data:`MAX_ACCEL_FRACTION`, 10 %) of the record's own peak |accel| on that axis, and its jerk
within that bound per :data:`JERK_RISE_RECORD_S` of record time (the acceleration takes at least
that long to reach its bound), so that a specimen does not feel the ramp as a jolt:

1. *Brake*: the velocity falls from the record's last (v, a) to rest along a cubic Hermite
   (v and a continuous at the join, v = a = 0 at the end), a quartic in displacement. Its
   duration is the shortest whose peak |accel| and |jerk| stay within those bounds on every
   axis (the record's own last |accel| when larger: the brake starts from it); the shortest
   travels least.
2. *Return*: a rest-to-rest quintic from where the brake stopped to home. It is monotone,
   so it never goes beyond its start; its duration is the shortest (at least 0.5 s of record
   time) whose peak |accel| and |jerk| are within the same bounds and whose peak |vel| is within
   100 % of the record's, lengthened so that the whole ramp lasts a multiple of 0.5 s of record
   time (when that is a whole number of samples: tables then end on a round time).

The return never goes beyond where the brake stopped; the brake goes beyond the record's end by its
stopping distance under those bounds, which for a window cut while the table moves fast can carry
it beyond the record's own extremes (the limits are checked there, see below). Every bound scales
with the record, so the ramp's length in samples does not change with the scales.

**Under the limits.** :func:`checked` checks the target; when a violation falls on the ramp
rows, it plans other ramps and checks the ramp rows alone (with the record's crank angles at
its last sample as the start): slower ones when only dynamic limits break (``level`` 1, 2, ...
up to :data:`MAX_LEVEL`: the return twice as long each time, the brake too while it stays
within the record's extremes), ones braking harder when a kinematic limit breaks (the ramp
travels too far: ``level`` -1, -2, ... up to :data:`MAX_HARD`; these leave the ramp's
acceleration bound, as ``accel_vs_record`` in the report shows, since the limits come first):
level -1 brakes just hard enough to stay within the record's own extreme displacement on each side
of home (the room differs on either side), within :data:`BRAKE_ACCEL_CAP` times the record's peak
|accel|; levels -2, -3 brake as short as twice and four times that cap allow. A ramp that
cannot be made feasible is named as the cause in the verdict.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from capaman_opt.limits import DYNAMIC, Limits
from capaman_opt.model.model import Model
from capaman_opt.nlp import Progress
from capaman_opt.quake.defaults import IK_COND_MAX
from capaman_opt.quake.feasibility import IKBase, QuakeCheck, check
from capaman_opt.quake.target import PlatformTarget, axis_peaks
from capaman_opt.quake.verdict import Violation, fmt_t

LAW = (
    "brake to rest (cubic velocity), then a rest-to-rest quintic to home; acceleration within "
    "max_accel_fraction of the record's peak acceleration per axis, jerk within that per 0.1 s of record time"
)
MAX_LEVEL = 4  # slower plans tried after the first: the last one's return is 16 times as long
MAX_HARD = 3  # harder-braking plans tried after the first (-1: within the record's extremes; -2, -3: shorter)
BRAKE_ACCEL_CAP = 2.0  # the harder-braking plan of level -1 may reach this times the record's peak |accel|
#: Default bound on the ramp's platform acceleration per axis / the record's own peak |accel| on that
#: axis (``[quake] ramp_max_accel_fraction``). Issue 21 measured the old brake (within 100 % of the PGA,
#: 0.04 s long) at 75-90 % of the y and z PGA of a three-component set: a step a specimen feels.
MAX_ACCEL_FRACTION = 0.1
#: The ramp's jerk bound is its acceleration bound per this much record time (s): the acceleration
#: takes at least this long to rise to its bound (a 0.04 s brake was a jolt).
JERK_RISE_RECORD_S = 0.1
QUINTIC_JERK = 60.0  # peak |d3/ds3| of the rest-to-rest quintic (at s = 0 and 1)
MIN_RETURN_RECORD_S = 0.5  # shortest return, in record time (s)
QUINTIC_ACCEL = 10.0 / math.sqrt(3.0)  # peak |d2/ds2| of the rest-to-rest quintic 10 s^3 - 15 s^4 + 6 s^5
QUINTIC_VEL = 1.875  # its peak |d/ds|
_S = np.linspace(0.0, 1.0, 201)  # where a brake's peaks are sought (s = tau / duration)
_BRAKE_SAMPLES = np.unique(np.ceil(1.05 ** np.arange(0, 520)).astype(np.int64))  # candidate brake lengths


@dataclass(frozen=True)
class RampPlan:
    """A return ramp, sampled after the record's last sample.

    Attributes
    ----------
    disp, vel, accel : (k, m) displacement (m), velocity (m/s), acceleration (m/s^2) per mapped axis.
    brake_s, return_s : durations of the brake and of the return (s, table time).
    stop_m : (m,) displacement where the brake stops.
    level : 0 for the first plan, n > 0 for the n-th slower one, n < 0 for one braking harder.
    accel_bound, jerk_bound : (m,) the ramp's planned bounds per axis (m/s^2, m/s^3): the fraction of
        the record's peak |accel| (or the record's last |accel| when larger), and that per
        ``JERK_RISE_RECORD_S`` of record time.
    max_accel_fraction : the fraction asked for.
    """

    disp: np.ndarray
    vel: np.ndarray
    accel: np.ndarray
    brake_s: float
    return_s: float
    stop_m: np.ndarray
    level: int
    accel_bound: np.ndarray
    jerk_bound: np.ndarray
    max_accel_fraction: float

    @property
    def duration_s(self) -> float:
        """Brake plus return (s)."""
        return self.brake_s + self.return_s


def _brake(d: np.ndarray, v: np.ndarray, a: np.ndarray, T: float, s: np.ndarray) -> tuple[np.ndarray, ...]:
    """The brake of duration T at the fractions s (n, 1): displacement, velocity, acceleration (n, m)."""
    s2, s3, s4 = s * s, s**3, s**4
    vel = v * (1 - 3 * s2 + 2 * s3) + a * T * (s - 2 * s2 + s3)
    acc = v * (-6 * s + 6 * s2) / T + a * (1 - 4 * s + 3 * s2)
    disp = d + T * (v * (s - s3 + s4 / 2) + a * T * (s2 / 2 - 2 * s3 / 3 + s4 / 4))
    return disp, vel, acc


def _brake_jerk(v: np.ndarray, a: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Peak |jerk| of the brake of duration T: its jerk is linear in time, so the larger of its ends."""
    return np.maximum(np.abs(-6.0 * v / T - 4.0 * a), np.abs(6.0 * v / T + 2.0 * a)) / T


def _brake_samples(
    dt: float, d: np.ndarray, v: np.ndarray, a: np.ndarray, peaks: np.ndarray, span: np.ndarray, level: int,
    bounds: tuple[np.ndarray, np.ndarray],
) -> int:  # fmt: skip
    """The brake's length in samples (see the module notes); 0 when the record ends at rest.

    ``span`` (2, m): the record's lowest and highest displacement per axis (the room differs
    on either side of home: a slower plan's brake goes no further beyond them than the first plan's).
    ``bounds``: the ramp's acceleration and jerk bounds per axis (m/s^2, m/s^3).
    """
    if not (np.any(np.abs(v) > 0) or np.any(np.abs(a) > 0)):
        return 0
    a_allow, j_allow = bounds
    a_cap = np.maximum(peaks[2], np.abs(a))  # braking harder: relative to the record's own peak
    lo, hi = np.minimum(span[0], d), np.maximum(span[1], d)
    n = _BRAKE_SAMPLES
    acc_peak = np.empty((n.size, d.size))
    d_min, d_max = np.empty((n.size, d.size)), np.empty((n.size, d.size))
    for i0 in range(0, n.size, 64):
        T = dt * n[i0 : i0 + 64]
        dd, _, aa = _brake(d, v, a, T[:, None, None], _S[None, :, None])
        acc_peak[i0 : i0 + 64] = np.max(np.abs(aa), axis=1)
        d_min[i0 : i0 + 64], d_max[i0 : i0 + 64] = np.min(dd, axis=1), np.max(dd, axis=1)
    jerk_peak = _brake_jerk(v[None, :], a[None, :], dt * n[:, None])
    # how far beyond the record's extremes (0 inside), per axis
    beyond = np.maximum(np.maximum(lo - d_min, d_max - hi), 0.0)
    tol = 1e-9 * np.maximum(hi - lo, 1e-300)
    soft = np.all((acc_peak <= a_allow * (1 + 1e-9)) & (jerk_peak <= j_allow * (1 + 1e-9)), axis=1)
    # The shortest brake within the ramp's bounds travels least. It is not made harder to stay within the
    # record's extremes (the bounds are what a specimen feels); if its travel breaks a kinematic limit,
    # ``checked`` plans harder-braking ramps (level < 0).
    i_soft = int(np.argmax(soft)) if soft.any() else n.size - 1
    if level < 0:
        capped = np.all(acc_peak <= BRAKE_ACCEL_CAP * 2.0 ** (-level - 1) * a_cap * (1 + 1e-9), axis=1)
        inside = np.all(beyond <= tol, axis=1)
        ok = np.flatnonzero(capped & inside & (np.arange(n.size) <= i_soft))
        if level == -1 and ok.size:  # first: just hard enough to stay within the record's extremes
            return int(n[ok[-1]])
        # then as short as the raised cap allows (the least travel)
        return int(n[int(np.argmax(capped))]) if capped.any() else int(n[-1])
    if level == 0:
        return int(n[i_soft])
    # Slower plans: up to 2^level times as long, while within the extremes (or the first plan's excursion).
    bound = beyond[i_soft] + tol
    ok = np.flatnonzero((n >= n[i_soft]) & (n <= n[i_soft] * 2**level) & np.all(beyond <= bound, axis=1))
    return int(n[ok[-1]]) if ok.size else int(n[i_soft])


def bounds(
    peaks: np.ndarray, a_end: np.ndarray, time_scale: float, max_accel_fraction: float = MAX_ACCEL_FRACTION
) -> tuple[np.ndarray, np.ndarray]:
    """The ramp's acceleration (m/s^2) and jerk (m/s^3) bounds per axis.

    ``max_accel_fraction`` of the record's peak |accel| (``peaks[2]``), or the record's last
    |accel| ``a_end`` when larger (the brake starts from it); the jerk bound is that per
    ``JERK_RISE_RECORD_S`` of record time (``time_scale``: table time / record time).
    """
    a_allow = np.maximum(max_accel_fraction * np.asarray(peaks[2], float), np.abs(np.asarray(a_end, float)))
    return a_allow, a_allow / (JERK_RISE_RECORD_S * time_scale)


def plan(
    dt: float, d: np.ndarray, v: np.ndarray, a: np.ndarray, peaks: np.ndarray, time_scale: float, level: int = 0,
    span: np.ndarray | None = None, max_accel_fraction: float = MAX_ACCEL_FRACTION,
) -> RampPlan:  # fmt: skip
    """The return ramp from the record's last (d, v, a) to rest at home (0), on the grid of step ``dt``.

    Parameters
    ----------
    dt : the target's sample step (s, table time).
    d, v, a : (m,) the record's last displacement (m), velocity (m/s), acceleration (m/s^2).
    peaks : (3, m) the record's peak |disp|, |vel|, |accel| per axis (table units).
    time_scale : table time / record time (the return's shortest duration is in record time).
    level : 0 for the first plan, n > 0 for the n-th slower one, n < 0 for one braking harder
        (the brake's cap 2^-n times as high, the brake as short as it allows; see the module notes).
    span : (2, m) the record's lowest and highest displacement per axis (default -peak, +peak).
    max_accel_fraction : bound on the ramp's |accel| per axis / the record's peak |accel| there
        (:func:`bounds`; the jerk bound follows from it).

    Returns
    -------
    RampPlan; its last sample is exactly at rest at home.
    """
    d, v, a = (np.asarray(x, float) for x in (d, v, a))
    span = np.vstack([-peaks[0], peaks[0]]) if span is None else np.asarray(span, float)
    a_allow, j_allow = bounds(peaks, a, time_scale, max_accel_fraction)
    kb = _brake_samples(dt, d, v, a, peaks, span, level, (a_allow, j_allow))
    if kb:
        s = (np.arange(1, kb + 1) / kb)[:, None]
        bd, bv, ba = _brake(d, v, a, kb * dt, s)
        bv[-1], ba[-1] = 0.0, 0.0  # exactly at rest (round-off)
        stop = bd[-1].copy()
    else:
        bd = bv = ba = np.zeros((0, d.size))
        stop = d.copy()
    # Return: the shortest rest-to-rest quintic within the acceleration and jerk bounds and 100 % of the
    # record's peak vel.
    with np.errstate(divide="ignore", invalid="ignore"):
        t_acc = np.sqrt(QUINTIC_ACCEL * np.abs(stop) / a_allow)
        t_jerk = np.cbrt(QUINTIC_JERK * np.abs(stop) / j_allow)
        t_vel = QUINTIC_VEL * np.abs(stop) / peaks[1]
    need = np.nan_to_num(np.maximum(np.maximum(t_acc, t_jerk), t_vel), nan=0.0, posinf=0.0)
    tr = max(float(np.max(need, initial=0.0)), MIN_RETURN_RECORD_S * time_scale) * 2.0 ** max(level, 0)
    kr = max(2, int(math.ceil(tr / dt - 1e-6)))
    # The whole ramp lasts a whole number of 0.5 s of record time when that is whole samples, so that
    # a table ends on a round time (exported tables are resampled at round rates).
    unit = MIN_RETURN_RECORD_S * time_scale / dt
    if abs(unit - round(unit)) < 1e-6 * max(unit, 1.0) and round(unit) >= 1:
        u = int(round(unit))
        kr = u * int(math.ceil((kb + kr) / u - 1e-9)) - kb
    T = kr * dt
    s = (np.arange(1, kr + 1) / kr)[:, None]
    rd = stop * (1 - (10 * s**3 - 15 * s**4 + 6 * s**5))
    rv = -stop * (30 * s**2 - 60 * s**3 + 30 * s**4) / T
    ra = -stop * (60 * s - 180 * s**2 + 120 * s**3) / T**2
    rd[-1], rv[-1], ra[-1] = 0.0, 0.0, 0.0  # exactly at rest at home
    return RampPlan(np.vstack([bd, rd]), np.vstack([bv, rv]), np.vstack([ba, ra]), kb * dt, T, stop, level,
                    a_allow, j_allow, float(max_accel_fraction))  # fmt: skip


def describe(p: RampPlan, axes: tuple[str, ...], start: dict, record_peak_accel: np.ndarray | None = None) -> dict:
    """The report's ``ramp`` entry of a plan (before it is checked): law, durations, peaks, bounds.

    ``record_peak_accel`` (m,): the record's peak |accel| per axis (table units), for the ramp's
    peak beside it (``accel_vs_record``: the ramp's peak |accel| / the record's, per axis).
    """
    peaks = axis_peaks(axes, p.disp, p.vel, p.accel)
    rel = {}
    if record_peak_accel is not None:
        for j, ax in enumerate(axes):
            pk = float(record_peak_accel[j])
            rel[ax] = peaks[ax]["accel_mps2"] / pk if pk > 0 else None
    return {
        "added": True,
        "law": LAW,
        "level": p.level,
        "duration_s": p.duration_s,
        "brake_s": p.brake_s,
        "return_s": p.return_s,
        "samples": int(p.disp.shape[0]),
        "from": start,
        "stop_m": p.stop_m.tolist(),
        "peaks": peaks,
        "max_accel_fraction": p.max_accel_fraction,
        "accel_bound_mps2": dict(zip(axes, p.accel_bound.tolist(), strict=True)),
        "jerk_bound_mps3": dict(zip(axes, p.jerk_bound.tolist(), strict=True)),
        "accel_vs_record": rel,
        "within_limits": None,
        "tries": [],
    }


def ramp_lines(info: dict) -> list[str]:
    """The screen line of a report's ``ramp`` entry: its duration, and its peak platform acceleration per axis
    beside the record's (the share of the record's PGA there), against the bound asked for."""
    if not info.get("added"):
        return []
    rel = info.get("accel_vs_record") or {}
    parts = []
    for ax, pk in info["peaks"].items():
        r = rel.get(ax)
        rec = f" ({100 * r:.1f} % of the record's {pk['accel_mps2'] / r:.4g})" if r else ""
        parts.append(f"{ax} {pk['accel_mps2']:.4g} m/s^2{rec}")
    bound = info.get("max_accel_fraction")
    within = "" if bound is None else f"; bound {100 * bound:g} % of the record's PGA per axis, jerk-limited"
    return [f"  return ramp: {info['duration_s']:.4g} s (brake {info['brake_s']:.4g} s), peak platform accel "
            + ", ".join(parts) + within]  # fmt: skip


# --------------------------------------------------------------------------- planned under the limits
@dataclass
class RampedCheck:
    """A check whose return ramp was planned under the limits.

    Attributes
    ----------
    target : the target with the ramp chosen (its ``info["ramp"]`` has the tries and verdict).
    check : the check of that target (in ``verdict`` mode: of the first plan's target).
    record_ok : no limit is broken on the record's own rows.
    ramp_ok : the chosen ramp is within every limit (None: no ramp).
    level : the ramp plan chosen.
    violations : what the run's verdict says: the record's violations, then the ramp's, named.
    """

    target: PlatformTarget
    check: QuakeCheck
    record_ok: bool
    ramp_ok: bool | None
    level: int
    violations: list[Violation]

    @property
    def feasible(self) -> bool:
        """The record and its ramp within every limit."""
        return self.record_ok and self.ramp_ok is not False


def _ramp_rows(tg: PlatformTarget) -> np.ndarray:
    """(N,) rows of the return ramp (after the last row with a record time)."""
    rec = np.flatnonzero(np.isfinite(tg.t_record))
    rows = np.zeros(len(tg.t), bool)
    rows[(rec[-1] + 1 if rec.size else 0) :] = True
    return rows


def _touches(v: Violation, rows: np.ndarray) -> bool:
    return any(rows[a : b + 1].any() for a, b in v.intervals)


def _ramp_part(tg: PlatformTarget, alpha_end: np.ndarray) -> PlatformTarget:
    """The ramp rows and the record's last row before them, the IK started from the record's angles there."""
    i = int(np.flatnonzero(~_ramp_rows(tg))[-1])
    return replace(tg, t=tg.t[i:], disp=tg.disp[i:], vel=tg.vel[i:], accel=tg.accel[i:], t_record=tg.t_record[i:],
                   home_alpha=np.asarray(alpha_end, float))  # fmt: skip


def _named(v: Violation, t: np.ndarray, rows: np.ndarray, tries: int, how: str, record_ok: bool) -> Violation:
    """A ramp violation whose sentence names the ramp as the cause (``how`` the other plans tried)."""
    idx = np.flatnonzero(rows)
    a, b = t[idx[0]], t[idx[-1]]
    rest = "; the record itself is within every limit" if record_ok else ""
    s = (
        f"the return ramp to rest after the record (t = {fmt_t(a)} to {fmt_t(b)} s) breaks a limit, and so did "
        f"{tries} other plan{'s' if tries != 1 else ''} of it ({how}): {v.sentence}{rest}"
    )
    return Violation(v.check, v.intervals, v.worst_index, s)


def checked(
    build: Callable[[int], PlatformTarget],
    model: Model,
    limits: Limits,
    *,
    mode: str = "check",
    start: int = 0,
    ik_cond_max: float = IK_COND_MAX,
    max_failures: int | None = None,
    reuse: IKBase | None = None,
    progress: Progress | None = None,
) -> RampedCheck:
    """Check the target ``build(start)``; when its ramp breaks a limit, try slower ramps ``build(level)``.

    Parameters
    ----------
    build : the target with the ramp of a plan level (``mapping.to_platform(..., ramp_level=level)``).
    model, limits, ik_cond_max, reuse, progress : see ``feasibility.check`` (``max_failures`` None: its default).
    mode : "check" (a run's check: the chosen target is checked in full again), "verdict" (a
        search step: only the verdict; no re-plan when the record itself breaks a limit) or
        "plan" (the ramp's level only, e.g. before a fit).
    start : the first plan level tried (e.g. the level the solve grid's check chose).

    Returns
    -------
    RampedCheck.
    """
    kw = {"ik_cond_max": ik_cond_max} | ({} if max_failures is None else {"max_failures": max_failures})
    tg = build(start)
    qc = check(tg, model, limits, reuse=reuse, progress=progress, **kw)
    info = tg.info.get("ramp", {})
    if not info.get("added"):
        return RampedCheck(tg, qc, qc.feasible, None, start, list(qc.violations))
    rows = _ramp_rows(tg)
    on_ramp = [v for v in qc.violations if _touches(v, rows)]
    record_ok = not any(_touches(v, ~rows) for v in qc.violations)
    if qc.attempted is not None and not qc.attempted[rows].all():
        # the IK stopped in the record (too many failures): the ramp was not checked
        return _done(tg, qc, record_ok, None, start, [], qc.violations)
    tries = [_try(tg, not on_ramp, on_ramp)]
    if not on_ramp or (mode == "verdict" and not record_ok):
        return _done(tg, qc, record_ok, not on_ramp, start, tries, qc.violations)
    last = int(np.flatnonzero(~rows)[-1])
    alpha_end = qc.alpha[last] if qc.valid[last] else tg.home_alpha
    # A kinematic limit (reach, range, stroke, cone) on the ramp: it travels too far, brake harder;
    # only dynamic ones (torque, speed, ...): go slower.
    harder = any(v.check.name not in DYNAMIC for v in on_ramp)
    levels = range(min(start, 0) - 1, -MAX_HARD - 1, -1) if harder else range(max(start, 0) + 1, MAX_LEVEL + 1)
    for level in levels:
        tk = build(level)
        rk = tk.info.get("ramp", {})
        if not rk.get("added"):
            break
        part = _ramp_part(tk, alpha_end)
        rc = check(part, model, limits, **kw)
        bad = [v for v in rc.violations if _touches(v, np.arange(len(part.t)) > 0)]
        tries.append(_try(tk, not bad, bad))
        if bad:
            continue
        if mode != "check":
            return _done(tk, qc, record_ok, True, level, tries, [v for v in qc.violations if not _touches(v, rows)])
        qk = check(tk, model, limits, progress=progress, **kw)
        rows_k = _ramp_rows(tk)
        ramp_ok = not any(_touches(v, rows_k) for v in qk.violations)
        return _done(tk, qk, record_ok, ramp_ok, level, tries, qk.violations)
    how = "braking harder" if harder else "slower"
    named = [_named(v, tg.t, rows, len(tries) - 1, how, record_ok) if not _touches(v, ~rows) else v
             for v in qc.violations]  # fmt: skip
    qc.violations[:] = named
    return _done(tg, qc, record_ok, False, start, tries, named)


def _try(tg: PlatformTarget, ok: bool, bad: list[Violation]) -> dict:
    r = tg.info["ramp"]
    return {"level": r["level"], "duration_s": r["duration_s"], "brake_s": r["brake_s"], "peaks": r["peaks"],
            "within_limits": ok, "worst": bad[0].sentence if bad else None}  # fmt: skip


def _done(
    tg: PlatformTarget, qc: QuakeCheck, record_ok: bool, ramp_ok: bool | None, level: int, tries: list[dict],
    violations: list[Violation],
) -> RampedCheck:  # fmt: skip
    """The RampedCheck, with the ramp's tries and verdict in ``target.info["ramp"]``."""
    tg.info["ramp"] = {**tg.info["ramp"], "within_limits": ramp_ok, "tries": tries}
    return RampedCheck(tg, qc, record_ok, ramp_ok, level, list(violations))
