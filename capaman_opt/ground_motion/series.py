"""Checks and small statistics shared by the ground-motion processing and the spectra."""

from __future__ import annotations

import math
import numbers
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from capaman_opt.errors import InputError

FloatArray = NDArray[np.float64]


def is_real(x: Any) -> bool:
    """A real number (not a bool)."""
    return isinstance(x, numbers.Real) and not isinstance(x, bool)


def is_int(x: Any) -> bool:
    """An integer (not a bool)."""
    return isinstance(x, numbers.Integral) and not isinstance(x, bool)


def check_dt(dt: Any, name: str = "dt") -> float:
    """``dt`` as a float, or InputError unless it is a finite step > 0 s."""
    if not is_real(dt) or not math.isfinite(dt) or dt <= 0:
        raise InputError(f"{name}: sample step must be a finite number > 0 s, got {dt!r}")
    return float(dt)


def as_series(x: ArrayLike, name: str, min_len: int = 2) -> FloatArray:
    """Return ``x`` as a finite 1-D float array (a copy), or raise InputError."""
    try:
        arr = np.array(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: expected a 1-D array of numbers ({exc})") from None
    if arr.ndim != 1:
        raise InputError(f"{name}: expected a 1-D array, got shape {arr.shape}")
    if arr.size < min_len:
        raise InputError(f"{name}: needs at least {min_len} samples, got {arr.size}")
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        raise InputError(
            f"{name}: sample {bad[0]} is {arr[bad[0]]!r}; all samples must be finite ({bad.size} bad sample(s))"
        )
    return arr


def nyquist(dt: float) -> float:
    """Nyquist frequency (Hz) of a sample step (s)."""
    return 0.5 / dt


def rms(x: FloatArray) -> float:
    """Root mean square."""
    return float(np.sqrt(np.mean(np.square(x))))


def pearson(x: FloatArray, y: FloatArray) -> float:
    """Pearson correlation; NaN when either history is constant (undefined)."""
    xc = x - x.mean()
    yc = y - y.mean()
    den = math.sqrt(float(np.dot(xc, xc)) * float(np.dot(yc, yc)))
    if den == 0.0:
        return float("nan")
    return float(np.dot(xc, yc) / den)


