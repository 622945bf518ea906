"""An exported quake table is one motion: its angles, their derivatives and its pose agree.

The table is written at [export] rate_hz (1 kHz), finer than the record's solve grid (5 ms of
table time here). Its angle column, differentiated twice by finite differences, must match its
own acceleration column; its z column must match its zddot column. (Resampling displacement,
velocity and acceleration separately left a ripple near the old Nyquist frequency in the
angles: the second difference then reached 12 times the acceleration column.)
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
from testdata import PROBLEMS

from capaman_opt.cli import main


def _columns(path: Path) -> dict[str, np.ndarray]:
    rows = list(csv.DictReader(path.open()))
    return {k: np.array([float(r[k]) for r in rows]) for k in ("t_s", "z_m", "zddot_mps2", "alpha1_deg",
                                                               "alphaddot1_degps2")}  # fmt: skip


def test_exported_angles_agree_with_their_acceleration(tmp_path: Path) -> None:
    out = tmp_path / "q"
    code = main(["quake", "check", "--problem", str(PROBLEMS / "quake_elcentro_vertical.toml"), "--no-search",
                 "--record-window", "0,12", "--out", str(out)])  # fmt: skip
    assert code == 0
    c = _columns(out / "crank_table.csv")
    dt = float(np.median(np.diff(c["t_s"])))
    assert abs(dt - 1e-3) < 1e-9  # the export grid, five times finer than the solve grid
    for x, xdd in (("alpha1_deg", "alphaddot1_degps2"), ("z_m", "zddot_mps2")):
        second = (c[x][2:] - 2 * c[x][1:-1] + c[x][:-2]) / dt**2
        ref = c[xdd][1:-1]
        # central differences of a smooth 1 kHz motion: a few % of the peak, never a multiple of it
        assert np.max(np.abs(second - ref)) < 0.1 * np.max(np.abs(ref)), x
        assert np.max(np.abs(second)) < 1.1 * np.max(np.abs(ref)), x
