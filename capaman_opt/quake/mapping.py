"""Processed record -> platform target: similitude to table time, resampling, return ramp.

- **Check grid.** By default the target keeps the record's own samples (table step
  dt * time_scale), so every record sample is checked whatever the time scale; a
  solve rate (``rate_hz``) resamples the scaled target instead.
- **Return ramp.** A brake to rest and a rest-to-rest quintic back to home (``quake.ramp``:
  jerk-limited, its acceleration within ``ramp_accel_fraction`` of the record's peak per axis;
  it never swings beyond the record's own peak displacement) is appended only when the record
  does not end at rest (|d| > 1e-6 m, |v| > 1e-6 m/s or |a| > 1e-4 m/s^2 on a mapped axis after
  scaling); its rows reproduce no record time (``t_record`` NaN). ``ramp_level`` n > 0 gives
  the n-th slower plan (``ramp.checked`` plans it under the limits).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from capaman_opt.errors import InputError
from capaman_opt.ground_motion.processing import resample
from capaman_opt.quake.ground import RecordMotion
from capaman_opt.quake.home import HomeChoice
from capaman_opt.quake.ramp import MAX_ACCEL_FRACTION, describe
from capaman_opt.quake.ramp import plan as ramp_plan
from capaman_opt.quake.similitude import Similitude
from capaman_opt.quake.target import PlatformTarget


def to_platform(
    motion: RecordMotion,
    similitude: Similitude,
    home: HomeChoice,
    *,
    rate_hz: float | None = None,
    ramp: bool = True,
    ramp_level: int = 0,
    ramp_accel_fraction: float = MAX_ACCEL_FRACTION,
) -> PlatformTarget:
    """Scale a processed record to table time and put it on the platform about home.

    Parameters
    ----------
    motion : processed record (record time).
    similitude : length / time (or amplitude) scales.
    home : home pose.
    rate_hz : solve rate in table time (Hz); default the record's own samples
        (step dt * time_scale).
    ramp : append the return ramp to rest at home when needed (see module notes).
    ramp_level : the ramp's plan (0 the first, n the n-th slower one; ``ramp.plan``).
    ramp_accel_fraction : bound on the ramp's platform |accel| per axis / the record's peak |accel|
        on that axis (``ramp.plan``'s ``max_accel_fraction``).

    Returns
    -------
    PlatformTarget in table time; ``t_record = t0 + t / time_scale`` on record rows,
    NaN on ramp rows.
    """
    similitude.validate()
    f = similitude.factors()
    T, L = f["time"], f["length"]
    t = motion.t * T
    disp = motion.disp * L
    vel = motion.vel * f["velocity"]
    acc = motion.accel * f["acceleration"]
    if rate_hz is not None:
        t, disp, vel, acc = _resampled(t, disp, vel, acc, rate_hz)
    t_record = motion.t0 + t / T
    dt = float(t[1] - t[0])
    ramp_info: dict[str, Any] = {"added": False}
    if ramp:
        t, disp, vel, acc, t_record, ramp_info = _with_ramp(t, disp, vel, acc, t_record, T, motion.axes, ramp_level,
                                                            ramp_accel_fraction)  # fmt: skip
    info = {
        "components": motion.components,
        "processing": motion.settings,
        "similitude": similitude.to_dict(),
        "home": home.to_dict(),
        "ramp": ramp_info,
        "record_window_s": [motion.t0, motion.t0 + motion.t[-1]],
        "rate_hz": rate_hz if rate_hz is not None else 1.0 / dt,
        "grid": "resampled" if rate_hz is not None else "record samples",
    }
    return PlatformTarget(
        t=t - t[0],
        axes=motion.axes,
        disp=disp,
        vel=vel,
        accel=acc,
        home_alpha=np.asarray(home.alpha, float),
        home_pose=np.asarray(home.pose, float),
        t_record=t_record,
        time_scale=T,
        length_scale=L,
        info=info,
    )


def _resampled(
    t: np.ndarray, disp: np.ndarray, vel: np.ndarray, acc: np.ndarray, rate_hz: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The scaled target resampled at ``rate_hz`` (table time), still starting at rest."""
    if not (isinstance(rate_hz, (int, float)) and math.isfinite(rate_hz) and rate_hz > 0):
        raise InputError(f"expected a positive rate in Hz, got {rate_hz!r}", key="rate_hz")
    if (t[-1] - t[0]) * rate_hz < 3:
        raise InputError(
            f"{rate_hz:g} Hz gives fewer than 4 samples over the {t[-1]:.4g} s of table time", key="rate_hz"
        )
    if rate_hz * float(t[1] - t[0]) >= 1.0 - 1e-9:
        return _upsampled(t, disp, vel, acc, rate_hz)
    cols = []
    for x in (disp, vel, acc):
        out = []
        for j in range(x.shape[1]):
            tn, xn = resample(t, x[:, j], rate_hz)
            out.append(xn)
        cols.append(np.column_stack(out))
    disp, vel, acc = cols
    disp[0], vel[0] = 0.0, 0.0  # the processed record starts at rest; resampling keeps it there
    return tn, disp, vel, acc


def _upsampled(
    t: np.ndarray, disp: np.ndarray, vel: np.ndarray, acc: np.ndarray, rate_hz: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The target on a finer grid by quintic Hermite interpolation of (disp, vel, acc) together.

    An anti-aliasing resampler applied to each history separately leaves a small ripple near
    the old Nyquist frequency in the displacement (microns), which the crank angles inherit and
    which, differentiated twice, contradicts the acceleration the table also carries (and that
    a drive following the angles would play). The piecewise quintic through the samples'
    displacement, velocity and acceleration has exactly those derivatives: nothing is added.
    """
    n = int(math.floor((t[-1] - t[0]) * rate_hz + 1e-9)) + 1
    tn = t[0] + np.arange(n) / rate_hz
    # Interval of each new time and its position s in [0, 1] there (vectorised: a quintic per
    # interval built in a Python loop cost ~50 us an interval, 1 s for a 90 s record).
    i = np.clip(np.searchsorted(t, tn, side="right") - 1, 0, len(t) - 2)
    h = (t[i + 1] - t[i])[:, None]
    s = ((tn - t[i]) / h[:, 0])[:, None]
    basis = _quintic_hermite(s)
    ends = [(disp[i], vel[i] * h, acc[i] * h**2), (disp[i + 1], vel[i + 1] * h, acc[i + 1] * h**2)]
    out = []
    for k in range(3):  # value, d/dt, d2/dt2
        b = basis[k]
        val = sum(b[m] * ends[0][m] + b[3 + m] * ends[1][m] for m in range(3))
        out.append(val / h**k)
    return tn, out[0], out[1], out[2]


def _quintic_hermite(s: np.ndarray) -> list[list[np.ndarray]]:
    """The quintic Hermite basis on [0, 1] and its first two derivatives in s.

    Returns ``basis[k][m]``: k-th derivative of the function weighting, for m = 0, 1, 2, the
    value, (scaled) first and second derivative at s = 0 and, for m = 3, 4, 5, those at s = 1.
    """
    s2, s3 = s * s, s * s * s
    s4, s5 = s3 * s, s3 * s2
    val = [1 - 10 * s3 + 15 * s4 - 6 * s5, s - 6 * s3 + 8 * s4 - 3 * s5, 0.5 * s2 - 1.5 * s3 + 1.5 * s4 - 0.5 * s5,
           10 * s3 - 15 * s4 + 6 * s5, -4 * s3 + 7 * s4 - 3 * s5, 0.5 * s3 - s4 + 0.5 * s5]  # fmt: skip
    d1 = [-30 * s2 + 60 * s3 - 30 * s4, 1 - 18 * s2 + 32 * s3 - 15 * s4, s - 4.5 * s2 + 6 * s3 - 2.5 * s4,
          30 * s2 - 60 * s3 + 30 * s4, -12 * s2 + 28 * s3 - 15 * s4, 1.5 * s2 - 4 * s3 + 2.5 * s4]  # fmt: skip
    d2 = [-60 * s + 180 * s2 - 120 * s3, -36 * s + 96 * s2 - 60 * s3, 1 - 9 * s + 18 * s2 - 10 * s3,
          60 * s - 180 * s2 + 120 * s3, -24 * s + 84 * s2 - 60 * s3, 3 * s - 12 * s2 + 10 * s3]  # fmt: skip
    return [val, d1, d2]


def _with_ramp(
    t: np.ndarray, disp: np.ndarray, vel: np.ndarray, acc: np.ndarray, t_record: np.ndarray, time_scale: float,
    axes: tuple[str, ...], level: int, fraction: float = MAX_ACCEL_FRACTION,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:  # fmt: skip
    """The target with the return ramp appended when it does not end at rest, and the ramp's description."""
    d1, v1, a1 = disp[-1], vel[-1], acc[-1]
    if not (np.any(np.abs(d1) > 1e-6) or np.any(np.abs(v1) > 1e-6) or np.any(np.abs(a1) > 1e-4)):
        return t, disp, vel, acc, t_record, {"added": False}
    dt = float(t[1] - t[0])
    peaks = np.vstack([np.max(np.abs(x), axis=0) for x in (disp, vel, acc)])
    span = np.vstack([np.min(disp, axis=0), np.max(disp, axis=0)])
    p = ramp_plan(dt, d1, v1, a1, peaks, time_scale, level, span, fraction)
    k = p.disp.shape[0]
    t = np.concatenate([t, t[-1] + dt * np.arange(1, k + 1)])
    disp, vel, acc = np.vstack([disp, p.disp]), np.vstack([vel, p.vel]), np.vstack([acc, p.accel])
    t_record = np.concatenate([t_record, np.full(k, np.nan)])
    start = {"disp_m": d1.tolist(), "vel_mps": v1.tolist(), "accel_mps2": a1.tolist()}
    return t, disp, vel, acc, t_record, describe(p, axes, start, peaks[2])
