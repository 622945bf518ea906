"""How faithfully a motion was reproduced: response spectra, fidelity figures, displacement comparison.

Pure functions on numpy arrays, SI units throughout.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from capaman_opt.errors import InputError
from capaman_opt.ground_motion.series import FloatArray, as_series, check_dt, is_real, pearson, rms


def _check_damping(damping: Any) -> float:
    if not is_real(damping) or not math.isfinite(damping) or not 0 <= damping < 1:
        raise InputError(f"damping: must be a ratio 0 <= damping < 1, got {damping!r}")
    return float(damping)


#: PEER's rule for short periods: where T < ``SUBSTEPS_PER_PERIOD`` dt, the input is interpolated
#: linearly onto steps dt / m, m = ceil(10 dt / T), and the peak is taken on that finer grid. Measured
#: on the shared PEER download: this reproduces PEER's listed pSa to 1e-6 (relative) on every
#: horizontal ordinate from 0.05 to 5 s, where the peak at the record's own samples was up to 7.9 %
#: low (dt = 0.01 s, T = 0.06 s) and the continuous peak between samples up to 2.6 % high.
SUBSTEPS_PER_PERIOD = 10


def response_spectrum(accel: ArrayLike, dt: float, periods: ArrayLike, damping: float = 0.05) -> FloatArray:
    """Pseudo-spectral acceleration Sa(T) = w^2 max|u| of a linear SDOF oscillator, as PEER computes it.

    Solves ``u'' + 2 z w u' + w^2 u = -a(t)`` from rest with the exact recurrence for
    an input linear between samples (Nigam & Jennings 1969):
    ``x[k+1] = Phi x[k] + B [a[k], a[k+1]]``, ``x = (u, u')``. For each period the
    recurrence is a second-order IIR filter (``scipy.signal.lfilter``); its
    coefficients and inputs are built for all periods at once. Where ``T < 10 dt`` the
    peak is taken on a finer grid, dt / m with ``m = ceil(10 dt / T)``, of the same
    piecewise-linear input (PEER NGA's rule, :data:`SUBSTEPS_PER_PERIOD`): the cost is
    linear in the periods and in m.

    Sa is the *pseudo*-spectral acceleration ``w^2 max|u|`` (PEER's ``pSa``), not the
    peak absolute acceleration.

    Parameters
    ----------
    accel : array_like, shape (n,)
        Ground acceleration in m/s^2.
    dt : float
        Sample step in s.
    periods : array_like, shape (p,)
        Oscillator periods in s, >= 0; a period of 0 returns the PGA (rigid oscillator).
    damping : float
        Damping ratio z, 0 <= z < 1. Default 0.05.

    Returns
    -------
    ndarray, shape (p,)
        Sa in m/s^2.
    """
    a = as_series(accel, "accel")
    dt = check_dt(dt)
    z = _check_damping(damping)
    per = np.atleast_1d(np.asarray(periods, dtype=float))
    if per.ndim != 1 or per.size == 0 or not np.all(np.isfinite(per)) or np.any(per < 0):
        raise InputError("periods: must be a non-empty 1-D array of finite periods >= 0 s")
    out = np.empty(per.size)
    rigid = per == 0
    out[rigid] = np.max(np.abs(a))
    idx = np.flatnonzero(~rigid)
    # 1e-9: a period of exactly 10 dt keeps the record's own grid, as PEER's does
    m = np.maximum(1, np.ceil(SUBSTEPS_PER_PERIOD * dt / per[idx] - 1e-9)).astype(int)
    for sub in np.unique(m):
        group = idx[m == sub]
        fine = a if sub == 1 else _linear_upsample(a, int(sub))
        out[group] = _peak_displacement(fine, dt / sub, 2.0 * np.pi / per[group], z) * (2.0 * np.pi / per[group]) ** 2
    return out


def _linear_upsample(a: FloatArray, m: int) -> FloatArray:
    """``a`` interpolated linearly onto m steps per sample step (the input the recurrence assumes)."""
    frac = np.arange(m) / m
    body = a[:-1, None] + (a[1:] - a[:-1])[:, None] * frac[None, :]
    return np.append(body.ravel(), a[-1])


def _peak_displacement(a: FloatArray, dt: float, w: FloatArray, z: float) -> FloatArray:
    """max_k |u[k]| of the oscillators of circular frequencies ``w`` (rad/s) driven by ``a`` from rest."""
    from scipy import signal  # here, not at import: scipy.signal costs 0.5-0.8 s to import

    wd = w * math.sqrt(1.0 - z * z)
    ex = np.exp(-z * w * dt)
    c = np.cos(wd * dt)
    s = np.sin(wd * dt)
    r = z / math.sqrt(1.0 - z * z)
    # Free response over one step, Phi = expm(F dt), F = [[0, 1], [-w^2, -2 z w]].
    p11 = ex * (c + r * s)
    p12 = ex * s / wd
    p21 = -ex * w * s / math.sqrt(1.0 - z * z)
    p22 = ex * (c - r * s)
    # Forced part. For a(t) = a_k + q (t - t_k), the particular solution is
    # u_p = -a(t)/w^2 + 2 z q / w^3, v_p = -q / w^2; so x[k+1] = Phi (x[k] - xp(t_k))
    # + xp(t_k+1), i.e. B = Q - Phi P with xp(t_k) = P [a_k, a_k+1], xp(t_k+1) = Q [...].
    w2 = w * w
    g = 2.0 * z / (w2 * w * dt)
    h = 1.0 / (w2 * dt)
    P = np.array([[-1.0 / w2 - g, g], [h, -h]])  # shape (2, 2, p)
    Q = np.array([[-g, g - 1.0 / w2], [h, -h]])
    Phi = np.array([[p11, p12], [p21, p22]])
    B = Q - np.einsum("ijp,jkp->ikp", Phi, P)

    # x[k] = Phi x[k-1] + B [a[k-1], a[k]] from x[0] = 0, as one IIR filter per period on u:
    # u = [(1 - p22 z^-1) e1 + p12 z^-1 e2] / det(I - Phi z^-1) with e = B [a[k-1], a[k]], i.e. the
    # FIR b below on a; the filter's initial state zi cancels what b would put in before the record
    # (e[0] = 0, and e[1] uses a[0] and a[1] only), so u[0] = 0 and the oscillator starts at rest.
    b0 = B[0, 1]
    b1 = B[0, 0] - p22 * B[0, 1] + p12 * B[1, 1]
    b2 = -p22 * B[0, 0] + p12 * B[1, 0]
    d1 = -(p11 + p22)
    d2 = p11 * p22 - p12 * p21
    zi = np.stack([-b0 * a[0], (p22 * B[0, 1] - p12 * B[1, 1]) * a[0]], axis=1)
    peaks = np.empty(w.size)
    for i in range(w.size):  # the recurrence itself runs in C, one period at a time
        u, _ = signal.lfilter([b0[i], b1[i], b2[i]], [1.0, d1[i], d2[i]], a, zi=zi[i])
        peaks[i] = np.max(np.abs(u))
    return peaks


#: The band of the spectral acceptance figure ``sa_within_10pct``: |Sa achieved / Sa target - 1| <= 10 %.
SA_BAND = 0.1


def _default_periods(dt: float, n: int) -> FloatArray:
    """30 log-spaced periods from max(0.05 s, 10 dt) to min(4 s, duration / 4)."""
    lo = max(0.05, 10.0 * dt)
    hi = min(4.0, n * dt / 4.0)
    if hi <= lo:
        return np.array([lo])
    return np.geomspace(lo, hi, 30)


def fidelity(
    target_accel: ArrayLike,
    achieved_accel: ArrayLike,
    dt: float,
    periods: ArrayLike | None = None,
    damping: float = 0.05,
) -> dict[str, Any]:
    """Shake-table fidelity measures of an achieved acceleration against its target.

    Parameters
    ----------
    target_accel, achieved_accel : array_like, shape (n,)
        Acceleration histories in m/s^2 on the same grid.
    dt : float
        Sample step in s.
    periods : array_like, optional
        Periods (s) of the spectrum comparison; default 30 log-spaced periods from
        max(0.05 s, 10 dt) to min(4 s, duration / 4).
    damping : float
        Damping ratio of the spectra. Default 0.05.

    Returns
    -------
    dict
        ``pga_ratio`` (max|achieved| / max|target|), ``rms_error`` (RMS of the
        difference, m/s^2), ``rms_error_rel`` (divided by the RMS of the target),
        ``correlation`` (Pearson; NaN if a history is constant), ``sa_within_10pct``
        (the share, 0..1, of the periods where the achieved Sa is within +-10 % of the
        target's: shake-table practice's acceptance figure) and ``spectrum_ratio``:
        ``{"periods_s", "target_Sa", "achieved_Sa" (m/s^2), "ratio_mean",
        "ratio_min", "ratio_max", "damping"}`` of achieved / target Sa.
    """
    tgt = as_series(target_accel, "target_accel")
    ach = as_series(achieved_accel, "achieved_accel")
    if tgt.size != ach.size:
        raise InputError(f"achieved_accel: has {ach.size} samples but target_accel has {tgt.size}")
    dt = check_dt(dt)
    pga_t = float(np.max(np.abs(tgt)))
    if pga_t == 0.0:
        raise InputError("target_accel: is zero everywhere; relative measures are undefined")
    per = _default_periods(dt, tgt.size) if periods is None else np.asarray(periods, float)
    sa_t = response_spectrum(tgt, dt, per, damping)
    sa_a = response_spectrum(ach, dt, per, damping)
    ratio = sa_a / sa_t
    diff_rms = rms(ach - tgt)
    return {
        "pga_ratio": float(np.max(np.abs(ach))) / pga_t,
        "rms_error": diff_rms,
        "rms_error_rel": diff_rms / rms(tgt),
        "correlation": pearson(tgt, ach),
        "sa_within_10pct": float(np.mean(np.abs(ratio - 1.0) <= SA_BAND)),
        "spectrum_ratio": {
            "periods_s": np.atleast_1d(per).tolist(),
            "target_Sa": sa_t.tolist(),
            "achieved_Sa": sa_a.tolist(),
            "ratio_mean": float(np.mean(ratio)),
            "ratio_min": float(np.min(ratio)),
            "ratio_max": float(np.max(ratio)),
            "damping": float(damping),
        },
    }


def compare_displacement(d1: ArrayLike, d2: ArrayLike) -> dict[str, float]:
    """Compare two displacement histories on the same grid (e.g. ours vs PEER's).

    Parameters
    ----------
    d1, d2 : array_like, shape (n,)
        Displacements in the same unit (d2 is the reference).

    Returns
    -------
    dict
        ``peak_1``, ``peak_2`` (max absolute values), ``peak_ratio`` (peak_1 / peak_2),
        ``rms_diff`` (RMS of d1 - d2, same unit), ``rms_diff_rel`` (divided by the RMS
        of d2) and ``correlation`` (Pearson; NaN if a history is constant).
    """
    x = as_series(d1, "d1")
    y = as_series(d2, "d2")
    if x.size != y.size:
        raise InputError(f"d2: has {y.size} samples but d1 has {x.size}")
    p1 = float(np.max(np.abs(x)))
    p2 = float(np.max(np.abs(y)))
    rms2 = rms(y)
    diff = rms(x - y)
    return {
        "peak_1": p1,
        "peak_2": p2,
        "peak_ratio": p1 / p2 if p2 > 0 else float("nan"),
        "rms_diff": diff,
        "rms_diff_rel": diff / rms2 if rms2 > 0 else float("nan"),
        "correlation": pearson(x, y),
    }
