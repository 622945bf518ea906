"""A strong-motion record as the package holds it: one acceleration channel in SI (the readers in
``io.records`` make them from AT2, V2 and CSV files)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from capaman_opt.errors import InputError


@dataclass(frozen=True, eq=False)
class Record:
    """One acceleration channel, in SI.

    Attributes
    ----------
    accel : numpy.ndarray
        Shape ``(n,)``, m/s^2, float64, read-only.
    dt : float
        Sample step in s.
    source : str
        Path of the file as given to the reader.
    component : str
        Channel name, e.g. ``"180"``, ``"UP"``, ``"NS"``, ``"90 Deg"``, ``"FN"``
        or the CSV column name; ``""`` if the header names none.
    units : str
        Units the file stores the values in: ``"g"``, ``"cm/s^2"`` or ``"m/s^2"``.
    description : str
        One line naming event/station as found in the header (may be ``""``).
    header : tuple of str
        Raw header lines, line ends removed.
    processed_by : str
        Who processed the record before it was read, as its file says (e.g. PEER's header
        line ``"PEER NGA STRONG MOTION DATABASE RECORD"``, a V2 file's ``"Corrected
        accelerogram"``, a CSV's ``# processing:`` note); ``""`` for a raw record. An
        already processed record is kept as its agency processed it by default
        (``quake.ground.quake_processing``).

    Notes
    -----
    ``eq=False``: records compare by identity, since comparing arrays
    element-wise has no single truth value.
    """

    accel: np.ndarray
    dt: float
    source: str
    component: str
    units: str
    description: str
    header: tuple[str, ...]
    processed_by: str = ""

    def __post_init__(self) -> None:
        a = np.array(self.accel, dtype=np.float64)  # a copy, so the caller's array stays theirs
        if a.ndim != 1 or a.size == 0:
            raise InputError(f"{self.source}: a record needs a non-empty 1-D series, got {a.shape}")
        a.setflags(write=False)  # frozen means the samples too
        object.__setattr__(self, "accel", a)
        object.__setattr__(self, "dt", float(self.dt))
        object.__setattr__(self, "header", tuple(self.header))

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.accel.size)

    @property
    def duration(self) -> float:
        """``n * dt`` in s."""
        return self.n * self.dt

    @property
    def t(self) -> np.ndarray:
        """Sample times in s, first sample at 0."""
        return np.arange(self.n) * self.dt

    @property
    def peak_index(self) -> int:
        """Index of the largest absolute acceleration (first one if tied)."""
        return int(np.argmax(np.abs(self.accel)))

    @property
    def peak(self) -> float:
        """Signed value of the largest absolute acceleration, m/s^2."""
        return float(self.accel[self.peak_index])
