"""The similitude law from the record (prototype) to the table: length, time and the factors they imply.

A ground motion is processed in record units (``ground_motion.processing``); the table plays it
scaled by a length factor L and a time factor T (:class:`Similitude`, :func:`scale`).
"""

from __future__ import annotations

import copy
import math
from dataclasses import asdict, dataclass
from typing import Any

from capaman_opt.errors import InputError
from capaman_opt.ground_motion.processing import Ground
from capaman_opt.ground_motion.series import is_real


@dataclass(frozen=True)
class Similitude:
    """Similitude law from the prototype (record) to the table.

    With length factor L and time factor T (table / prototype):
    displacement x L, time x T, velocity x L/T, acceleration x L/T^2.

    Attributes
    ----------
    length_scale : float
        L > 0, table length / prototype length. Default 1.0. Leave at 1.0 when
        ``amplitude_scale`` is given (L is then derived).
    time_scale : float or None
        T > 0, table time / record time. ``None`` gives ``sqrt(L)`` (Froude or
        "replica" similitude, which keeps accelerations: L / T^2 = 1), or 1.0 when
        ``amplitude_scale`` is given. Default None.
    amplitude_scale : float or None
        Optional acceleration factor A > 0 given instead of L: then L = A * T^2 (with
        T = 1 by default, the usual "scale factor" on a record). Default None.
    """

    length_scale: float = 1.0
    time_scale: float | None = None
    amplitude_scale: float | None = None

    def validate(self) -> None:
        """Raise :class:`InputError` naming the field out of range."""
        for name in ("length_scale", "time_scale", "amplitude_scale"):
            v = getattr(self, name)
            if v is None and name != "length_scale":
                continue
            if not is_real(v) or not math.isfinite(v) or v <= 0:
                raise InputError(f"similitude.{name}: must be a finite number > 0, got {v!r}")
        if self.amplitude_scale is not None and self.length_scale != 1.0:
            raise InputError(
                "similitude.amplitude_scale: give either length_scale or amplitude_scale, "
                f"not both (length_scale = {self.length_scale!r})"
            )

    def resolved_time_scale(self) -> float:
        """T: the explicit time scale, else sqrt(L), else 1 with an amplitude scale."""
        self.validate()
        if self.time_scale is not None:
            return float(self.time_scale)
        if self.amplitude_scale is not None:
            return 1.0
        return math.sqrt(self.length_scale)

    def resolved_length_scale(self) -> float:
        """L: the length scale, or amplitude_scale * T^2 when that is given."""
        T = self.resolved_time_scale()
        if self.amplitude_scale is not None:
            return float(self.amplitude_scale) * T * T
        return float(self.length_scale)

    def factors(self) -> dict[str, float]:
        """Scale factors ``{"length": L, "time": T, "velocity": L/T, "acceleration": L/T^2}``."""
        L = self.resolved_length_scale()
        T = self.resolved_time_scale()
        return {"length": L, "time": T, "velocity": L / T, "acceleration": L / T**2}

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly copy: the fields as given plus the resolved ``factors``."""
        d: dict[str, Any] = asdict(self)
        d["factors"] = self.factors()
        return d


def scale(ground: Ground, sim: Similitude) -> Ground:
    """Map a record-time ground motion to table time by similitude.

    ``t * T``, ``dt * T``, ``disp * L``, ``vel * L/T``, ``accel * L/T^2``.

    Parameters
    ----------
    ground : Ground
        Processed motion in record time (from :func:`process`).
    sim : Similitude
        The similitude law.

    Returns
    -------
    Ground
        New motion in table time; ``settings`` gains ``"similitude"``.
    """
    sim.validate()
    f = sim.factors()
    settings = copy.deepcopy(ground.settings)  # the input's record must not change
    settings["similitude"] = sim.to_dict()
    return Ground(
        t=ground.t * f["time"],
        accel=ground.accel * f["acceleration"],
        vel=ground.vel * f["velocity"],
        disp=ground.disp * f["length"],
        dt=ground.dt * f["time"],
        settings=settings,
    )
