"""Platform motion targets: what an earthquake reproduction asks of the platform.

The quake pipeline (``quake.mapping.to_platform``) turns a record into a
``PlatformTarget``; the feasibility check (``quake.check``) and the best-feasible fit
(``quake.fit``) both take one. Everything is in table time and SI.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from capaman_opt.errors import InputError

AXES = ("x", "y", "z")


@dataclass(frozen=True)
class PlatformTarget:
    """Translation of H to reproduce, about a home pose.

    Attributes
    ----------
    t : (N,) table time (s), uniform, starting at 0.
    axes : the mapped translation axes, a subset of ("x", "y", "z"), in column order.
    disp, vel, accel : (N, len(axes)) displacement from home (m), velocity (m/s),
        acceleration (m/s^2) of H along each mapped axis.
    home_alpha : (3,) crank angles of the home pose (rad).
    home_pose : (6,) pose of H at home: x, y, z (m), theta, phi, psi (rad).
    t_record : (N,) record time each sample reproduces (s); NaN where a sample
        belongs to a ramp from / back to rest and reproduces no record time.
    time_scale : table time / record time.
    length_scale : table length / ground length.
    info : provenance (record files, components, processing settings) for exports.
    """

    t: np.ndarray
    axes: tuple[str, ...]
    disp: np.ndarray
    vel: np.ndarray
    accel: np.ndarray
    home_alpha: np.ndarray
    home_pose: np.ndarray
    t_record: np.ndarray
    time_scale: float = 1.0
    length_scale: float = 1.0
    info: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = len(self.t)
        if not self.axes or any(a not in AXES for a in self.axes) or len(set(self.axes)) != len(self.axes):
            raise InputError(f"expected distinct names among x, y, z, got {self.axes}", key="axes")
        for name in ("disp", "vel", "accel"):
            if np.shape(getattr(self, name)) != (n, len(self.axes)):
                raise InputError(f"PlatformTarget.{name}: expected shape ({n}, {len(self.axes)})")
        if np.shape(self.t_record) != (n,):
            raise InputError(f"PlatformTarget.t_record: expected shape ({n},)")

    @property
    def dt(self) -> float:
        """Sample step (s)."""
        return float(self.t[1] - self.t[0])

    @property
    def axis_index(self) -> list[int]:
        """Indices of the mapped axes in the pose vector (x=0, y=1, z=2)."""
        return [AXES.index(a) for a in self.axes]

    def peaks(self) -> dict[str, dict[str, float]]:
        """Per mapped axis: peak |disp| (m), |vel| (m/s), |accel| (m/s^2) in table units."""
        return axis_peaks(self.axes, self.disp, self.vel, self.accel)

    def record_time(self, t: np.ndarray) -> np.ndarray:
        """Record time of table times ``t``: t0 + t / time_scale on the record part, NaN on the ramp."""
        tr = self.t_record
        rec = np.isfinite(tr)
        t_end = float(self.t[rec][-1]) if rec.any() else -math.inf
        t0 = float(tr[rec][0] - self.t[rec][0] / self.time_scale) if rec.any() else 0.0
        out = t0 + np.asarray(t, float) / self.time_scale
        return np.where(np.asarray(t) <= t_end + 1e-9, out, np.nan)

    def positions(self) -> np.ndarray:
        """(N, 3) target position of H: home plus displacement on the mapped axes."""
        p = np.tile(self.home_pose[:3], (len(self.t), 1))
        p[:, self.axis_index] += self.disp
        return p


def axis_peaks(axes: tuple[str, ...], disp: np.ndarray, vel: np.ndarray, accel: np.ndarray) -> dict:
    """Per axis: peak |disp| (m), |vel| (m/s), |accel| (m/s^2) of (N, len(axes)) columns."""
    return {
        a: {
            "disp_m": float(np.max(np.abs(disp[:, j]))),
            "vel_mps": float(np.max(np.abs(vel[:, j]))),
            "accel_mps2": float(np.max(np.abs(accel[:, j]))),
        }
        for j, a in enumerate(axes)
    }
