"""Crank motions: the Trajectory every evaluation takes, and motion laws that produce one.

Laws (MODEL.md section 8 and the model issue):

- ``Cubic``: the paper's law alpha_i + (alpha_f - alpha_i)(3 s^2 - 2 s^3) between
  waypoints, zero velocity at each;
- ``Quintic``: 10 s^3 - 15 s^4 + 6 s^5, zero velocity and acceleration at each;
- ``Sine``: offset + amplitude sin(2 pi f t + phase), per crank;
- ``Table``: samples interpolated by a C2 (not-a-knot) cubic spline.

All angles in rad, times in s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from capaman_opt.errors import InputError


@dataclass(frozen=True)
class Trajectory:
    """Crank angles and their first two derivatives on a time grid.

    Attributes
    ----------
    t : (N,) times (s), increasing.
    alpha, alpha_dot, alpha_ddot : (N, 3) rad, rad/s, rad/s^2.
    alpha_dddot : (N, 3) rad/s^3, the third derivative, where the motion knows it (every
        ``Motion`` gives it; None for samples of unknown origin, e.g. a record's IK).
    """

    t: np.ndarray
    alpha: np.ndarray
    alpha_dot: np.ndarray
    alpha_ddot: np.ndarray
    alpha_dddot: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = len(self.t)
        names = ("alpha", "alpha_dot", "alpha_ddot") + (("alpha_dddot",) if self.alpha_dddot is not None else ())
        for name in names:
            a = getattr(self, name)
            if np.shape(a) != (n, 3):
                raise InputError(f"Trajectory.{name}: expected shape ({n}, 3), got {np.shape(a)}")
            bad = np.argwhere(~np.isfinite(a))
            if bad.size:
                i, k = bad[0]
                raise InputError(f"Trajectory.{name}: sample {i} (t = {self.t[i]:.6g} s), crank {k + 1} is not finite")

    @property
    def n(self) -> int:
        """Number of samples."""
        return len(self.t)

    @property
    def duration(self) -> float:
        """t[-1] - t[0] (s)."""
        return float(self.t[-1] - self.t[0])


def uniform_times(duration: float, rate_hz: float, t0: float = 0.0) -> np.ndarray:
    """Sample times from t0 to t0 + duration inclusive at about rate_hz (last sample exact)."""
    n = max(2, int(round(duration * rate_hz)) + 1)
    return t0 + np.linspace(0.0, duration, n)


@runtime_checkable
class Motion(Protocol):
    """The one motion protocol: anything that gives crank angles and three derivatives in time.

    Motion laws, timing schedules and the quake fit's node trajectories all implement it,
    so every consumer (evaluation, limit checks with jerk and torque rate, export,
    playback) takes any of them.

    Attributes
    ----------
    t_start, duration : the motion is defined on [t_start, t_start + duration] (s).
    """

    t_start: float
    duration: float

    def sample(self, t: np.ndarray) -> Trajectory:
        """The motion at times ``t`` (s), with ``alpha_dddot`` filled."""
        ...


class MotionLaw:
    """A crank motion law defined for t in [t_start, t_start + duration] (a ``Motion``)."""

    duration: float
    t_start: float = 0.0  # first time of the law (s); it is defined on [t_start, t_start + duration]

    def sample(self, t: np.ndarray) -> Trajectory:  # pragma: no cover - interface
        """Evaluate at times t (s), with the third derivative."""
        raise NotImplementedError

    def key_angles(self) -> np.ndarray:
        """(K, 3) angles the motion must pass through (rad), for early reachability checks."""
        return self.sample(self._key_times()).alpha

    def key_labels(self) -> list[str]:
        """Words naming each of ``key_angles`` for messages ("waypoint 2", "t = 0.25 s")."""
        return [f"t = {t:.6g} s" for t in self._key_times()]

    def _key_times(self) -> np.ndarray:
        return np.linspace(self.t_start, self.t_start + self.duration, 201)

    def describe(self) -> dict:  # pragma: no cover - interface
        """JSON-friendly description."""
        raise NotImplementedError


def _check_waypoints(waypoints: np.ndarray, times: np.ndarray, where: str) -> tuple[np.ndarray, np.ndarray]:
    table = where.strip("[]") or None  # "[motion]" -> the table the waypoints come from
    w = np.asarray(waypoints, dtype=float)
    t = np.asarray(times, dtype=float)
    if w.ndim != 2 or w.shape[1] != 3 or w.shape[0] < 2:
        raise InputError(
            f"expected a list of at least two [a1, a2, a3], got shape {w.shape}", table=table, key="waypoints_deg"
        )
    if t.shape != (w.shape[0],):
        raise InputError(f"expected {w.shape[0]} times (one per waypoint), got {t.size}", table=table, key="times_s")
    dt = np.diff(t)
    if np.any(dt <= 0):
        i = int(np.flatnonzero(dt <= 0)[0])
        raise InputError(
            f"times must increase, but times_s[{i + 1}] = {t[i + 1]} <= {t[i]}", table=table, key="times_s"
        )
    return w, t


class _Segments(MotionLaw):
    """Piecewise polynomial rest-to-rest law through waypoints; subclasses give the blend."""

    name = ""

    def __init__(self, waypoints: np.ndarray, times: np.ndarray, where: str = "[motion]") -> None:
        self.waypoints, self.times = _check_waypoints(waypoints, times, where)
        self.duration = float(self.times[-1] - self.times[0])
        self.t_start = float(self.times[0])

    @staticmethod
    def blend(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:  # pragma: no cover
        """The blend f(s) on [0, 1] and its first three derivatives."""
        raise NotImplementedError

    def sample(self, t: np.ndarray) -> Trajectory:
        t = np.asarray(t, dtype=float)
        tt = np.clip(t, self.times[0], self.times[-1])
        seg = np.clip(np.searchsorted(self.times, tt, side="right") - 1, 0, len(self.times) - 2)
        t0, t1 = self.times[seg], self.times[seg + 1]
        T = (t1 - t0)[:, None]
        s = ((tt - t0) / (t1 - t0))[:, None]
        f, fd, fdd, fddd = self.blend(s)
        da = self.waypoints[seg + 1] - self.waypoints[seg]
        return Trajectory(
            t=t,
            alpha=self.waypoints[seg] + da * f,
            alpha_dot=da * fd / T,
            alpha_ddot=da * fdd / T**2,
            alpha_dddot=da * fddd / T**3,
        )

    def key_angles(self) -> np.ndarray:
        return self.waypoints

    def key_labels(self) -> list[str]:
        return [f"waypoint {i + 1}" for i in range(len(self.waypoints))]

    def describe(self) -> dict:
        return {
            "law": self.name,
            "waypoints_deg": np.degrees(self.waypoints).tolist(),
            "times_s": self.times.tolist(),
        }


class Cubic(_Segments):
    """The paper's cubic law through waypoints (zero velocity at each)."""

    name = "cubic"

    @staticmethod
    def blend(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        return 3 * s**2 - 2 * s**3, 6 * s - 6 * s**2, 6 - 12 * s, np.full_like(s, -12.0)


class Quintic(_Segments):
    """Quintic law through waypoints (zero velocity and acceleration at each)."""

    name = "quintic"

    @staticmethod
    def blend(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        return (
            10 * s**3 - 15 * s**4 + 6 * s**5,
            30 * s**2 - 60 * s**3 + 30 * s**4,
            60 * s - 180 * s**2 + 120 * s**3,
            60 - 360 * s + 360 * s**2,
        )


class Sine(MotionLaw):
    """alpha_k(t) = offset_k + amplitude_k sin(2 pi f_k t + phase_k) (rad, Hz)."""

    def __init__(
        self,
        offset: np.ndarray,
        amplitude: np.ndarray,
        freq_hz: np.ndarray,
        phase: np.ndarray,
        duration: float,
    ) -> None:
        self.offset = np.asarray(offset, float).reshape(3)
        self.amplitude = np.asarray(amplitude, float).reshape(3)
        self.freq = np.asarray(freq_hz, float).reshape(3)
        self.phase = np.asarray(phase, float).reshape(3)
        if not duration > 0:
            raise InputError(f"expected a positive duration, got {duration}", table="motion", key="duration_s")
        if np.any(self.freq < 0):
            raise InputError(f"expected frequencies >= 0, got {self.freq.tolist()}", table="motion", key="freq_hz")
        self.duration = float(duration)

    def sample(self, t: np.ndarray) -> Trajectory:
        t = np.asarray(t, dtype=float)
        w = 2 * math.pi * self.freq
        arg = w * t[:, None] + self.phase
        return Trajectory(
            t=t,
            alpha=self.offset + self.amplitude * np.sin(arg),
            alpha_dot=self.amplitude * w * np.cos(arg),
            alpha_ddot=-self.amplitude * w**2 * np.sin(arg),
            alpha_dddot=-self.amplitude * w**3 * np.cos(arg),
        )

    def describe(self) -> dict:
        return {
            "law": "sine",
            "offset_deg": np.degrees(self.offset).tolist(),
            "amplitude_deg": np.degrees(self.amplitude).tolist(),
            "freq_hz": self.freq.tolist(),
            "phase_deg": np.degrees(self.phase).tolist(),
            "duration_s": self.duration,
        }


class Table(MotionLaw):
    """Crank samples interpolated by a C2 cubic spline (not-a-knot ends)."""

    def __init__(self, t: np.ndarray, alpha: np.ndarray, source: str = "") -> None:
        t = np.asarray(t, float)
        alpha = np.asarray(alpha, float)
        if t.ndim != 1 or t.size < 4:
            raise InputError(f"expected at least 4 rows, got {t.size}", file=source or "table")
        if alpha.shape != (t.size, 3):
            raise InputError(f"expected 3 crank columns, got shape {alpha.shape}", file=source or "table")
        dt = np.diff(t)
        if np.any(dt <= 0):
            i = int(np.flatnonzero(dt <= 0)[0])
            raise InputError(
                f"t_s must increase, but row {i + 2} has t_s = {t[i + 1]} <= {t[i]}", file=source or "table"
            )
        self.t_start = float(t[0])
        self.t_knots = t
        self.alpha_knots = alpha
        self.source = source
        from scipy.interpolate import CubicSpline  # here: SciPy is slow to import, and most runs need no table

        self.spline = CubicSpline(self.t_knots, alpha, axis=0)
        self.duration = float(t[-1] - t[0])

    def sample(self, t: np.ndarray) -> Trajectory:
        t = np.asarray(t, dtype=float)
        tt = np.clip(t, self.t_start, self.t_start + self.duration)
        return Trajectory(t, self.spline(tt), self.spline(tt, 1), self.spline(tt, 2), self.spline(tt, 3))

    def key_angles(self) -> np.ndarray:
        return self.alpha_knots

    def key_labels(self) -> list[str]:
        return [f"table row at t = {t:.6g} s" for t in self.t_knots]

    def describe(self) -> dict:
        return {"law": "table", "file": self.source, "rows": int(self.t_knots.size), "duration_s": self.duration}
