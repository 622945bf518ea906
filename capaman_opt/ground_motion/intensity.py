"""Intensity measures of an acceleration record: Arias intensity, significant durations, CAV.

All in SI from an acceleration series in m/s^2 sampled every ``dt`` s:

- Arias intensity ``Ia = pi / (2 g) * integral a(t)^2 dt`` (m/s);
- significant duration ``D_lo-hi``: the time between the instants at which the Husid curve
  (the cumulative Arias intensity, normalised to 1 at the end) reaches ``lo`` and ``hi``
  (D5-75, D5-95; s), the crossings interpolated linearly between samples (``significant_window``
  gives the two instants: the window of strong shaking);
- cumulative absolute velocity ``CAV = integral |a(t)| dt`` (m/s).

The integrals are the trapezoid rule over the samples, as PEER computes them for its flatfile
(its listed D5-95 and Arias intensity of NGA-West2 records are those of the AT2 as recorded;
``tests/ground_motion/test_intensity.py`` checks the shared PEER download against them).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import ArrayLike

from capaman_opt.ground_motion.series import as_series, check_dt

G0 = 9.80665  # m/s^2, standard gravity (the Arias intensity's g)


def _husid_integral(a: np.ndarray, dt: float) -> np.ndarray:
    """The cumulative trapezoid integral of a^2 at each sample (starts at 0)."""
    sq = a * a
    return np.concatenate([[0.0], np.cumsum(0.5 * (sq[1:] + sq[:-1]) * dt)])


def arias_intensity(accel: ArrayLike, dt: float) -> float:
    """Arias intensity (m/s) of an acceleration series (m/s^2) sampled every ``dt`` s."""
    a = as_series(accel, "accel")
    dt = check_dt(dt)
    return float(math.pi / (2.0 * G0) * _husid_integral(a, dt)[-1])


def significant_duration(accel: ArrayLike, dt: float, lo: float = 0.05, hi: float = 0.95) -> float:
    """The time (s) in which the Husid curve goes from ``lo`` to ``hi`` of the record's Arias intensity.

    Returns 0 for a record with no energy (all zeros).
    """
    a, b = significant_window(accel, dt, lo, hi)
    return b - a


def significant_window(accel: ArrayLike, dt: float, lo: float = 0.05, hi: float = 0.95) -> tuple[float, float]:
    """The times (s, from the first sample) at which the Husid curve reaches ``lo`` and ``hi`` of the
    record's Arias intensity: the window of the significant duration D_lo-hi.

    ``accel`` : (n,) acceleration (m/s^2), or (n, m) components whose energies add (the Husid curve of
    sum_j a_j^2, e.g. the motion of a point along several axes). (0, 0) for a record with no energy.
    """
    if not 0.0 <= lo < hi <= 1.0:
        raise ValueError(f"significant_window: expected 0 <= lo < hi <= 1, got {lo}, {hi}")
    arr = np.asarray(accel, float)
    a = as_series(np.sqrt(np.sum(arr * arr, axis=1)) if arr.ndim == 2 else arr, "accel")
    dt = check_dt(dt)
    h = _husid_integral(a, dt)
    if not h[-1] > 0.0:
        return 0.0, 0.0
    h = h / h[-1]
    t = dt * np.arange(h.size)
    return _crossing(h, t, lo), _crossing(h, t, hi)


def _crossing(h: np.ndarray, t: np.ndarray, level: float) -> float:
    """The first time the non-decreasing curve ``h`` reaches ``level`` (linear between samples; a flat
    stretch of the curve, where the record is zero, is taken at its start)."""
    k = int(np.searchsorted(h, level, side="left"))
    if k == 0:
        return float(t[0])
    h0, h1 = h[k - 1], h[k]
    return float(t[k - 1] + (level - h0) / (h1 - h0) * (t[k] - t[k - 1])) if h1 > h0 else float(t[k])


def cav(accel: ArrayLike, dt: float) -> float:
    """Cumulative absolute velocity (m/s): the trapezoid integral of |a|."""
    a = np.abs(as_series(accel, "accel"))
    dt = check_dt(dt)
    return float(np.sum(0.5 * (a[1:] + a[:-1]) * dt))


@dataclass(frozen=True)
class Intensity:
    """The intensity measures of one component (SI)."""

    arias_mps: float
    d5_75_s: float
    d5_95_s: float
    cav_mps: float

    def to_dict(self) -> dict[str, float]:
        """JSON-friendly copy, keys with their units."""
        return asdict(self)


def intensity(accel: ArrayLike, dt: float) -> Intensity:
    """Arias intensity, D5-75, D5-95 and CAV of an acceleration series (m/s^2) sampled every ``dt`` s."""
    return Intensity(
        arias_intensity(accel, dt), significant_duration(accel, dt, 0.05, 0.75),
        significant_duration(accel, dt, 0.05, 0.95), cav(accel, dt),
    )  # fmt: skip


def set_intensity(components: list[tuple[str, Intensity]]) -> dict[str, float] | None:
    """The intensity of a record set as PEER lists it: each measure the larger of the horizontal components'
    (``components``: (axis, Intensity) pairs, axis "x", "y" or "z"); a set without a horizontal component
    takes its vertical's. None for no component."""
    horizontal = [i for a, i in components if a in ("x", "y")] or [i for _, i in components]
    if not horizontal:
        return None
    return {k: max(getattr(i, k) for i in horizontal) for k in ("arias_mps", "d5_75_s", "d5_95_s", "cav_mps")}
