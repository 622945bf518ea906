"""Intensity measures against closed forms and against PEER's own listed values.

References: closed-form integrals of a sine and of a constant (their Husid curves are known), and
the shared PEER NGA-West2 download's ``_SearchResults.csv`` (read here with the csv module,
independently of the package): PEER's ``5-95% Duration`` and ``5-75% Duration`` are the larger
horizontal's, from the AT2 as recorded, to 0.1 s; its ``Arias Intensity`` the larger horizontal's,
rounded to 0.1 m/s.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from testdata import PEER_DOWNLOAD as PEER
from testdata import peer_metadata

from capaman_opt.ground_motion.intensity import G0, arias_intensity, cav, intensity, significant_duration
from capaman_opt.io.records import read_record


def test_a_sine_has_its_closed_form_arias_intensity_and_cav() -> None:
    A, f, T, dt = 2.0, 2.0, 5.0, 1e-4  # whole periods: the integrals are exact to the rule's error
    t = np.arange(0.0, T + dt / 2, dt)
    a = A * np.sin(2 * math.pi * f * t)
    assert arias_intensity(a, dt) == pytest.approx(math.pi / (2 * G0) * A * A * T / 2, rel=1e-6)
    assert cav(a, dt) == pytest.approx(2 * A * T / math.pi, rel=1e-6)


def test_a_constant_record_has_a_linear_husid_curve() -> None:
    T, dt = 10.0, 0.01
    a = np.ones(int(round(T / dt)) + 1)
    assert significant_duration(a, dt, 0.05, 0.95) == pytest.approx(0.9 * T, abs=1e-9)
    assert significant_duration(a, dt, 0.05, 0.75) == pytest.approx(0.7 * T, abs=1e-9)
    assert significant_duration(np.zeros(10), dt) == 0.0


def test_a_quiet_stretch_before_the_shaking_does_not_count() -> None:
    dt = 0.01
    burst = np.ones(501)
    a = np.concatenate([np.zeros(1000), burst])  # 10 s of silence, then 5 s of shaking
    # the same to within a sample: the trapezoid adds the step into the burst (half a sample of energy)
    assert significant_duration(a, dt) == pytest.approx(significant_duration(burst, dt), abs=dt)


@pytest.mark.parametrize("row", list(peer_metadata().values()), ids=lambda r: f"RSN{r['Record Sequence Number']}")
def test_durations_and_arias_intensity_are_peers(row: dict[str, str]) -> None:
    ims = []
    for key in ("Horizontal-1 Acc. Filename", "Horizontal-2 Acc. Filename"):
        rec = read_record(PEER / row[key])[0]
        ims.append(intensity(rec.accel, rec.dt))
    assert abs(max(i.d5_95_s for i in ims) - float(row["5-95% Duration (sec)"])) <= 0.05 + 1e-9
    assert abs(max(i.d5_75_s for i in ims) - float(row["5-75% Duration (sec)"])) <= 0.05 + 1e-9
    assert round(max(i.arias_mps for i in ims), 1) == float(row["Arias Intensity (m/sec)"])
