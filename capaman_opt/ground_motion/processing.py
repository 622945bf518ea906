"""Ground-motion processing: from a strong-motion acceleration record to table targets.

Pure functions on numpy arrays, SI units throughout (s, m, m/s, m/s^2, Hz). No file
I/O and no printing: the readers live elsewhere and hand over ``accel`` (m/s^2) and
``dt`` (s).

The chain applied by :func:`process` follows ordinary strong-motion practice
(Boore & Bommer 2005, PEER NGA processing):

1. remove the mean,
2. remove a low-order least-squares polynomial baseline from the acceleration,
3. cosine (Tukey) taper both ends so the record starts and ends at rest,
4. zero-pad and apply an acausal (zero-phase) Butterworth band-pass,
5. integrate twice with the trapezoid rule from rest,
6. optionally fit a polynomial (terms ``t^2 .. t^m``) to the displacement and remove
   its second derivative from the acceleration, then integrate again, so that the
   three histories stay consistent and start at rest.

:func:`scale` then maps the processed record to the table by similitude
(:class:`Similitude`), :func:`resample` puts it on the controller's grid, and
:func:`response_spectrum`, :func:`fidelity` and :func:`compare_displacement` measure
how faithfully a motion was reproduced.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields
from fractions import Fraction
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from capaman_opt.errors import InputError, suggest
from capaman_opt.ground_motion.series import FloatArray, as_series, check_dt, is_int, is_real, nyquist

#: Highest polynomial order accepted for baseline fits. Higher orders on normalised
#: time are still well conditioned, but they start to fit signal instead of drift.
MAX_POLY_ORDER = 10
#: Highest Butterworth order accepted (per pass; filtfilt doubles the attenuation).
MAX_FILTER_ORDER = 12
#: Default zero pad is capped at this many record durations on each side. It only bites
#: when the low corner's period is comparable to the record, and it bounds memory.
PAD_CAP_DURATIONS = 4.0
#: resample(): largest up/down factor accepted for the polyphase (resample_poly) path.
MAX_POLY_FACTOR = 1000


# --------------------------------------------------------------------------- settings
class SettingError(InputError):
    """A bad ``[processing]`` setting: the table and key are fields; until the io layer
    places it in a file it reads ``processing.key: message``."""

    def __str__(self) -> str:
        if self.file is None and self.table and self.key:
            return f"{self.table}.{self.key}: {self.message}"
        return super().__str__()


def _bad(key: str, message: str) -> SettingError:
    return SettingError(message, table="processing", key=key)


@dataclass(frozen=True)
class ProcessingSettings:
    """Settings of :func:`process`; every step can be switched off.

    Attributes
    ----------
    demean : bool
        Subtract the mean of the acceleration first. Default ``True``.
    baseline_order : int or None
        Order (0..10) of the least-squares polynomial in time fitted to the
        acceleration and removed (order 0 is a demean). ``None`` switches it off.
        Default ``2``.
    taper_fraction : float
        Fraction (0..0.5) of the record tapered with a cosine on *each* end
        (Tukey window with ``alpha = 2 * taper_fraction``). ``0`` switches it off.
        Default ``0.05``.
    bandpass_hz : (float or None, float or None) or None
        Corners ``(low, high)`` in Hz, in *record* time, of the zero-phase
        Butterworth filter. ``(low, None)`` is a high-pass only, ``(None, high)`` a
        low-pass only, ``None`` no filter. ``high`` must be below the record's
        Nyquist frequency ``0.5 / dt``. Default ``(0.1, 25.0)``.
    filter_order : int
        Butterworth order (1..12) of each of the high-pass and the low-pass; the
        filter runs forwards and backwards, so the attenuation is squared.
        Default ``4``.
    pad_s : float or None
        Zero pad in s added on each side before filtering and cut off afterwards.
        ``None`` uses ``1.5 * filter_order / low`` (``/ high`` for a low-pass only),
        the Converse & Brady / Boore & Bommer (2005) pad length, put on each side,
        capped at ``PAD_CAP_DURATIONS`` record lengths. Default ``None``.
    displacement_baseline_order : int or None
        Order m (2..10) of a polynomial ``sum_{j=2..m} c_j t^j`` fitted to the
        displacement; its second derivative is removed from the acceleration and the
        record is integrated again (PEER NGA practice; no constant and linear term so
        the motion still starts at rest). ``None`` switches it off. Default ``6``:
        a shake table must end at rest near home, and on El Centro 1940 (180) it
        takes the end drift from -2.0 cm to +0.1 cm and the correlation with PEER's
        own displacement from 0.91 to 0.97.
    """

    demean: bool = True
    baseline_order: int | None = 2
    taper_fraction: float = 0.05
    bandpass_hz: tuple[float | None, float | None] | None = (0.1, 25.0)
    filter_order: int = 4
    pad_s: float | None = None
    displacement_baseline_order: int | None = 6

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly copy of the settings (tuples become lists)."""
        d = asdict(self)
        if self.bandpass_hz is not None:
            d["bandpass_hz"] = [None if c is None else float(c) for c in self.bandpass_hz]
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ProcessingSettings:
        """Build settings from a mapping (e.g. a parsed config); unknown keys raise.

        The result is validated (without a record, so the Nyquist check waits for
        :meth:`validate` with ``dt``).
        """
        if not isinstance(data, dict):
            raise SettingError(f"expected a mapping, got {type(data).__name__}", table="processing")
        names = [f.name for f in fields(cls)]
        for key in data:
            if key not in names:
                raise _bad(str(key), f"unknown setting{suggest(str(key), names)}; allowed: {', '.join(names)}")
        kwargs = dict(data)
        bp = kwargs.get("bandpass_hz")
        if isinstance(bp, list):
            kwargs["bandpass_hz"] = tuple(bp)
        settings = cls(**kwargs)
        settings.validate()
        return settings

    def low_hz(self) -> float | None:
        """Low (high-pass) corner in Hz, or None."""
        return None if self.bandpass_hz is None else self.bandpass_hz[0]

    def high_hz(self) -> float | None:
        """High (low-pass) corner in Hz, or None."""
        return None if self.bandpass_hz is None else self.bandpass_hz[1]

    def validate(self, dt: float | None = None, npts: int | None = None) -> None:
        """Raise :class:`InputError` naming the first field out of range.

        Parameters
        ----------
        dt : float, optional
            Record sample step in s; when given, the corners are checked against the
            record's Nyquist frequency ``0.5 / dt``.
        npts : int, optional
            Record length in samples; when given, the polynomial orders are checked
            against it.
        """
        if not isinstance(self.demean, bool | np.bool_):
            raise _bad("demean", f"must be true or false, got {self.demean!r}")
        for name, lo in (("baseline_order", 0), ("displacement_baseline_order", 2)):
            order = getattr(self, name)
            if order is None:
                continue
            if not is_int(order) or not lo <= order <= MAX_POLY_ORDER:
                raise _bad(name, f"must be an integer {lo}..{MAX_POLY_ORDER} or null (off), got {order!r}")
            if npts is not None and npts <= order + 1:
                raise _bad(name, f"order {order} needs more than {order + 1} samples, the record has {npts}")
        tf = self.taper_fraction
        if not is_real(tf) or not math.isfinite(tf) or not 0.0 <= tf <= 0.5:
            raise _bad(
                "taper_fraction",
                f"must be a number 0..0.5 (fraction of the record tapered on each end; 0 = off), got {tf!r}",
            )
        fo = self.filter_order
        if not is_int(fo) or not 1 <= fo <= MAX_FILTER_ORDER:
            raise _bad("filter_order", f"must be an integer 1..{MAX_FILTER_ORDER}, got {fo!r}")
        if self.pad_s is not None and (not is_real(self.pad_s) or not math.isfinite(self.pad_s) or self.pad_s < 0):
            raise _bad("pad_s", f"must be a number >= 0 s or null (automatic), got {self.pad_s!r}")
        if self.bandpass_hz is not None:
            _check_corners(self.bandpass_hz, dt, lambda m: _bad("bandpass_hz", m))


def steps(settings: ProcessingSettings) -> list[str]:
    """The names of the steps :func:`process` runs with ``settings``, in order (for outputs and the screen)."""
    out = ["demean"] if settings.demean else []
    if settings.baseline_order is not None:
        out.append(f"acceleration baseline (order {settings.baseline_order})")
    if settings.taper_fraction > 0:
        out.append(f"cosine taper ({100 * settings.taper_fraction:g} % each end)")
    if settings.bandpass_hz is not None:
        lo, hi = settings.bandpass_hz
        kind = "band-pass" if lo is not None and hi is not None else ("high-pass" if hi is None else "low-pass")
        band = "-".join(f"{c:g}" for c in (lo, hi) if c is not None)
        out.append(f"zero-phase Butterworth {kind} {band} Hz (order {settings.filter_order})")
    out.append("trapezoid integration")
    if settings.displacement_baseline_order is not None:
        out.append(f"displacement baseline (order {settings.displacement_baseline_order})")
    return out


def _check_corners(corners: Any, dt: float | None, error: Callable[[str], InputError]) -> tuple[float | None, ...]:
    """Validate ``(low, high)`` corners in Hz; return them as floats/None (``error(message)``: the error to raise)."""
    if not isinstance(corners, tuple | list) or len(corners) != 2:
        raise error(f"must be [low, high] in Hz (either may be null) or null (off), got {corners!r}")
    out: list[float | None] = []
    for label, c in zip(("low", "high"), corners, strict=True):
        if c is None:
            out.append(None)
            continue
        if not is_real(c) or not math.isfinite(c) or c <= 0:
            raise error(f"{label} corner must be a number > 0 Hz, got {c!r}")
        out.append(float(c))
    low, high = out
    if low is None and high is None:
        raise error(
            "low and high corners are both null; give at least one, or set "
            "the whole field to null to switch filtering off"
        )
    if low is not None and high is not None and low >= high:
        raise error(f"low corner {low:g} Hz must be below high corner {high:g} Hz")
    if dt is not None:
        nyq = nyquist(dt)
        for label, c in (("high", high), ("low", low)):
            if c is not None and c >= nyq:
                raise error(
                    f"{label} corner {c:g} Hz must be below the record's Nyquist frequency {nyq:g} Hz (dt = {dt:g} s)"
                )
    return low, high


# --------------------------------------------------------------------------- steps


def demean(a: ArrayLike) -> FloatArray:
    """Subtract the mean.

    Parameters
    ----------
    a : array_like, shape (n,)
        History in any unit.

    Returns
    -------
    ndarray, shape (n,)
        ``a - mean(a)``, same unit.
    """
    x = as_series(a, "a", min_len=1)
    return x - x.mean()


def baseline_correct(a: ArrayLike, dt: float, order: int) -> FloatArray:
    """Remove a least-squares polynomial baseline of the given order in time.

    Strong-motion practice for acceleration records: a low-order polynomial in time
    (order 0 is a plain demean) fitted to the whole record and subtracted. Time is
    normalised to [-1, 1] inside the fit, so high orders stay well conditioned.

    Parameters
    ----------
    a : array_like, shape (n,)
        Acceleration in m/s^2 (any unit works; the result has the same unit).
    dt : float
        Sample step in s.
    order : int
        Polynomial order, 0..``MAX_POLY_ORDER``; needs ``n > order + 1``.

    Returns
    -------
    ndarray, shape (n,)
        The residual ``a - p(t)``.
    """
    x = as_series(a, "a", min_len=1)
    dt = check_dt(dt)
    if not is_int(order) or not 0 <= order <= MAX_POLY_ORDER:
        raise InputError(f"order: must be an integer 0..{MAX_POLY_ORDER}, got {order!r}")
    if order == 0:
        return x - x.mean()
    if x.size <= order + 1:
        raise InputError(f"order: order {order} needs more than {order + 1} samples, got {x.size}")
    t = dt * np.arange(x.size)
    poly = np.polynomial.Polynomial.fit(t, x, order)  # maps t to [-1, 1] internally
    return x - poly(t)


def cosine_taper(a: ArrayLike, fraction: float) -> FloatArray:
    """Apply a cosine (Tukey) taper over ``fraction`` of the record on each end.

    Parameters
    ----------
    a : array_like, shape (n,)
        History in any unit.
    fraction : float
        0..0.5, fraction of the samples tapered at *each* end;
        ``scipy.signal.windows.tukey(n, 2 * fraction)``. 0 returns a copy.

    Returns
    -------
    ndarray, shape (n,)
        Tapered history; first and last samples are 0 when ``fraction > 0``.
    """
    x = as_series(a, "a", min_len=1)
    if not is_real(fraction) or not math.isfinite(fraction) or not 0 <= fraction <= 0.5:
        raise InputError(f"fraction: must be a number 0..0.5, got {fraction!r}")
    if fraction == 0:
        return x
    from scipy import signal  # here, not at import: scipy.signal costs 0.5-0.8 s to import

    return x * signal.windows.tukey(x.size, 2.0 * fraction)


def default_pad_s(dt: float, npts: int, low_hz: float | None, high_hz: float | None, order: int) -> float:
    """Zero-pad length in s put on *each* side by :func:`bandpass` when ``pad_s=None``.

    ``1.5 * order / f`` with ``f`` the low corner (the high corner for a low-pass
    only): the Converse & Brady (1992) rule quoted by Boore & Bommer (2005) for the
    transient of an acausal Butterworth filter. Putting the whole length on each side
    is at least what the rule asks however it is split. Capped at
    ``PAD_CAP_DURATIONS`` record durations (only bites for a corner period comparable
    to the record, where the corner is not meaningful anyway).
    """
    f = low_hz if low_hz is not None else high_hz
    if f is None:
        return 0.0
    return min(1.5 * order / f, PAD_CAP_DURATIONS * npts * dt)


def bandpass(
    a: ArrayLike,
    dt: float,
    low_hz: float | None,
    high_hz: float | None,
    order: int = 4,
    pad_s: float | None = None,
) -> FloatArray:
    """Zero-phase Butterworth band-, high- or low-pass filter with zero pads.

    The filter is a cascade of a Butterworth high-pass (corner ``low_hz``) and a
    Butterworth low-pass (corner ``high_hz``), each of order ``order``, designed with
    ``scipy.signal.butter(..., output="sos")`` and run forwards and backwards with
    ``scipy.signal.sosfiltfilt``. Separate high- and low-pass sections (rather than a
    ``btype="band"`` design) are how strong-motion corners are specified, and give the
    gain ``|H_hp(f)|^2 |H_lp(f)|^2`` with, for the low-pass, ``|H(f)|^2 =
    1 / (1 + (tan(pi f dt) / tan(pi fc dt))^(2 order))`` (bilinear Butterworth; the
    analog ``1 / (1 + (f/fc)^(2 order))`` well below Nyquist).

    The record is padded with ``pad_s`` seconds of zeros on each side before
    filtering (room for the acausal transient) and the pads are cut off afterwards,
    so the output has the input's length.

    Parameters
    ----------
    a : array_like, shape (n,)
        Acceleration (any unit; the output has the same unit).
    dt : float
        Sample step in s.
    low_hz, high_hz : float or None
        Corners in Hz; ``low_hz=None`` gives a low-pass, ``high_hz=None`` a high-pass.
        Both must be below the Nyquist frequency ``0.5 / dt``.
    order : int
        Butterworth order of each section, 1..``MAX_FILTER_ORDER``.
    pad_s : float or None
        Zero pad in s on each side; ``None`` uses :func:`default_pad_s`.

    Returns
    -------
    ndarray, shape (n,)
        Filtered history.
    """
    from scipy import signal  # here, not at import (see taper)

    x = as_series(a, "a")
    dt = check_dt(dt)
    low, high = _check_corners((low_hz, high_hz), dt, lambda m: InputError(m, key="bandpass"))
    if not is_int(order) or not 1 <= order <= MAX_FILTER_ORDER:
        raise InputError(f"order: must be an integer 1..{MAX_FILTER_ORDER}, got {order!r}")
    if pad_s is None:
        pad_s = default_pad_s(dt, x.size, low, high, order)
    elif not is_real(pad_s) or not math.isfinite(pad_s) or pad_s < 0:
        raise InputError(f"pad_s: must be a number >= 0 s or None, got {pad_s!r}")
    fs = 1.0 / dt
    sections = []
    if low is not None:
        sections.append(signal.butter(order, low, btype="highpass", fs=fs, output="sos"))
    if high is not None:
        sections.append(signal.butter(order, high, btype="lowpass", fs=fs, output="sos"))
    sos = np.vstack(sections)
    npad = int(math.ceil(pad_s / dt))
    padded = np.concatenate([np.zeros(npad), x, np.zeros(npad)])
    # padtype=None: the explicit zero pads replace sosfiltfilt's odd extension, which
    # would invent motion before and after the record.
    y = signal.sosfiltfilt(sos, padded, padtype=None)
    return y[npad : npad + x.size]


def integrate(a: ArrayLike, dt: float, v0: float = 0.0, d0: float = 0.0) -> tuple[FloatArray, FloatArray]:
    """Integrate acceleration to velocity and displacement (trapezoid rule).

    ``scipy.integrate.cumulative_trapezoid(..., initial=0)`` twice. The error of the
    composite trapezoid rule is ``dt^2 / 12 * (f'(t) - f'(0)) + O(dt^4)``, so both
    histories are second-order accurate.

    Parameters
    ----------
    a : array_like, shape (n,)
        Acceleration in m/s^2.
    dt : float
        Sample step in s.
    v0, d0 : float
        Velocity (m/s) and displacement (m) at the first sample.

    Returns
    -------
    vel : ndarray, shape (n,)
        Velocity in m/s, ``vel[0] == v0``.
    disp : ndarray, shape (n,)
        Displacement in m, ``disp[0] == d0``.
    """
    x = as_series(a, "a", min_len=1)
    dt = check_dt(dt)
    for name, val in (("v0", v0), ("d0", d0)):
        if not is_real(val) or not math.isfinite(val):
            raise InputError(f"{name}: must be a finite number, got {val!r}")
    from scipy.integrate import cumulative_trapezoid

    vel = v0 + cumulative_trapezoid(x, dx=dt, initial=0.0)
    disp = d0 + cumulative_trapezoid(vel, dx=dt, initial=0.0)
    return vel, disp


def _displacement_baseline(accel: FloatArray, disp: FloatArray, dt: float, order: int) -> FloatArray:
    """Acceleration minus the 2nd derivative of a fit ``sum_{j=2..m} c_j t^j`` to disp."""
    n = disp.size
    t_end = dt * (n - 1)
    tau = np.arange(n) / (n - 1)  # normalised time keeps the columns well scaled
    powers = np.arange(2, order + 1)
    basis = tau[:, None] ** powers[None, :]
    coef, *_ = np.linalg.lstsq(basis, disp, rcond=None)
    # d2/dt2 of c_j (t/t_end)^j = c_j j (j-1) tau^(j-2) / t_end^2
    second = (tau[:, None] ** (powers - 2)[None, :]) @ (coef * powers * (powers - 1))
    return accel - second / t_end**2


# --------------------------------------------------------------------------- process


@dataclass(frozen=True, eq=False)  # eq on arrays is ambiguous; compare fields instead
class Ground:
    """A processed ground motion, SI units, on a uniform grid.

    Attributes
    ----------
    t : ndarray, shape (n,)
        Time in s, ``t[k] = k * dt`` (record time, or table time after :func:`scale`).
    accel : ndarray, shape (n,)
        Acceleration in m/s^2.
    vel : ndarray, shape (n,)
        Velocity in m/s.
    disp : ndarray, shape (n,)
        Displacement in m.
    dt : float
        Sample step in s.
    settings : dict
        JSON-friendly record of how the motion was made: ``"processing"`` (the
        :class:`ProcessingSettings`), ``"steps"`` (:func:`steps`: what ran), ``"record"``
        (``dt_s``, ``npts``, the pad used) and, after :func:`scale`, ``"similitude"``.
    """

    t: FloatArray
    accel: FloatArray
    vel: FloatArray
    disp: FloatArray
    dt: float
    settings: dict[str, Any] = field(default_factory=dict)


def process(accel: ArrayLike, dt: float, settings: ProcessingSettings | None = None) -> Ground:
    """Process an acceleration record into consistent acceleration, velocity, displacement.

    demean -> polynomial baseline -> cosine taper -> zero-phase band-pass ->
    trapezoid integration from rest -> optional displacement baseline (see the
    module docstring). Each step follows ``settings`` and may be off.

    The filter's zero pads are cut off before integrating, so that the motion has the
    record's length and starts at rest. The acausal filter spreads some motion into
    the pads, though, and the part cut off at the start is missing from the integral:
    velocity and displacement can then drift (Boore 2005). The displacement baseline
    (``displacement_baseline_order=6``, PEER NGA practice) removes that drift while
    keeping the start at rest; use it when the displacement matters.

    Parameters
    ----------
    accel : array_like, shape (n,)
        Recorded ground acceleration in m/s^2 (convert from g first).
    dt : float
        Sample step in s.
    settings : ProcessingSettings, optional
        Defaults to ``ProcessingSettings()``.

    Returns
    -------
    Ground
        Arrays of length n in record time; ``vel[0] == disp[0] == 0``.
    """
    settings = ProcessingSettings() if settings is None else settings
    a = as_series(accel, "accel", min_len=4)
    dt = check_dt(dt)
    settings.validate(dt=dt, npts=a.size)

    if settings.demean:
        a = demean(a)
    if settings.baseline_order is not None:
        a = baseline_correct(a, dt, settings.baseline_order)
    if settings.taper_fraction > 0:
        a = cosine_taper(a, settings.taper_fraction)
    pad_used = 0.0
    if settings.bandpass_hz is not None:
        low, high = settings.bandpass_hz
        pad_used = (
            default_pad_s(dt, a.size, low, high, settings.filter_order)
            if settings.pad_s is None
            else float(settings.pad_s)
        )
        a = bandpass(a, dt, low, high, settings.filter_order, pad_used)
    vel, disp = integrate(a, dt)
    if settings.displacement_baseline_order is not None:
        a = _displacement_baseline(a, disp, dt, settings.displacement_baseline_order)
        vel, disp = integrate(a, dt)  # re-integrate so the three stay consistent

    record = {"dt_s": dt, "npts": int(a.size), "pad_s_used": pad_used}
    return Ground(
        t=dt * np.arange(a.size),
        accel=a,
        vel=vel,
        disp=disp,
        dt=dt,
        settings={"processing": settings.to_dict(), "steps": steps(settings), "record": record},
    )


# --------------------------------------------------------------------------- resample


def resample(
    t: ArrayLike,
    x: ArrayLike,
    rate_hz: float,
    t_end: float | None = None,
    method: str = "auto",
) -> tuple[FloatArray, FloatArray]:
    """Resample a uniformly sampled history onto the grid ``t[0] + k / rate_hz``.

    Methods (both anti-aliased, so they suit acceleration histories):

    * ``"poly"``: ``scipy.signal.resample_poly`` with ``up/down`` the rational
      ``rate_hz * dt_in`` (factors <= ``MAX_POLY_FACTOR``, exact to 1e-9); its FIR
      (Kaiser window) low-pass removes what the new rate cannot carry. End effects are
      limited with ``padtype="line"`` (the linear trend of the signal is extended).
    * ``"spline"``: when downsampling, a zero-phase order-8 Butterworth low-pass at
      0.4 ``rate_hz`` (80 % of the new Nyquist) first, then a cubic spline
      (``scipy.interpolate.CubicSpline``) evaluated on the new grid.
    * ``"auto"`` (default): ``"poly"`` when the ratio is such a rational, else
      ``"spline"``.

    Parameters
    ----------
    t : array_like, shape (n,)
        Uniform, increasing sample times in s.
    x : array_like, shape (n,)
        Values (any unit).
    rate_hz : float
        New sample rate in Hz.
    t_end : float, optional
        Last time of the new grid (s), ``t[0] < t_end <= t[-1]``; default ``t[-1]``.
        No extrapolation: a longer grid is refused rather than invented.
    method : {"auto", "poly", "spline"}
        See above.

    Returns
    -------
    t_new : ndarray, shape (m,)
        ``t[0] + arange(m) / rate_hz``, the last point ``<= t_end``.
    x_new : ndarray, shape (m,)
        Resampled values.
    """
    from scipy import signal  # here, not at import (see taper)

    tt = as_series(t, "t")
    xx = as_series(x, "x")
    if tt.size != xx.size:
        raise InputError(f"x: has {xx.size} samples but t has {tt.size}")
    if not is_real(rate_hz) or not math.isfinite(rate_hz) or rate_hz <= 0:
        raise InputError(f"rate_hz: must be a finite number > 0 Hz, got {rate_hz!r}")
    if method not in ("auto", "poly", "spline"):
        raise InputError(
            f"method: unknown '{method}'{suggest(method, ['auto', 'poly', 'spline'])}; allowed: auto, poly, spline"
        )
    n = tt.size
    steps = np.diff(tt)
    dt_in = (tt[-1] - tt[0]) / (n - 1)
    if dt_in <= 0 or np.max(np.abs(steps - dt_in)) > 1e-6 * dt_in:
        raise InputError("t: sample times must be increasing and uniformly spaced")
    t0 = float(tt[0])
    stop = float(tt[-1]) if t_end is None else t_end
    if not is_real(stop) or not math.isfinite(stop) or stop <= t0:
        raise InputError(f"t_end: must be a number above t[0] = {t0:g} s, got {t_end!r}")
    if stop > tt[-1] + 1e-9 * dt_in:
        raise InputError(f"t_end: {stop:g} s is past the last sample at {tt[-1]:g} s; resample does not extrapolate")
    m = int(math.floor((stop - t0) * rate_hz * (1 + 1e-12))) + 1
    t_new = t0 + np.arange(m) / rate_hz

    ratio = rate_hz * dt_in  # = up / down
    frac = Fraction(ratio).limit_denominator(MAX_POLY_FACTOR)
    rational = frac.numerator <= MAX_POLY_FACTOR and frac.numerator > 0 and abs(float(frac) - ratio) <= 1e-9 * ratio
    if method == "poly" and not rational:
        raise InputError(
            f"method: 'poly' needs rate_hz * dt = {ratio:.12g} to be a ratio of integers "
            f"<= {MAX_POLY_FACTOR}; use 'spline' or 'auto'"
        )
    if method in ("auto", "poly") and rational:
        y = signal.resample_poly(xx, frac.numerator, frac.denominator, padtype="line")
        return t_new, np.asarray(y[:m], dtype=float)

    y = xx
    if rate_hz < 1.0 / dt_in:
        # Anti-alias: keep only what the new rate can carry before interpolating.
        y = bandpass(y, dt_in, None, 0.4 * rate_hz, order=8, pad_s=0.0)
    from scipy.interpolate import CubicSpline

    return t_new, CubicSpline(tt, y)(t_new)
