"""What processing removes from a record is visible: report.json ``processing.losses`` and the screen summary.

References: the record's own samples (the peak before processing is the largest sample), and
the gain of the zero-phase Butterworth cascade in closed form (bilinear design, run forwards
and backwards: ``|H_lp|^2 = 1 / (1 + (tan(pi f dt) / tan(pi fc dt))^(2 N))`` and
``|H_hp|^2 = 1 / (1 + (tan(pi fc dt) / tan(pi f dt))^(2 N))``), applied to each sine of a
two-sine record: the processed record is then their sum with each amplitude multiplied by
its gain.
"""

from __future__ import annotations

import csv
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import cumulative_trapezoid

from capaman_opt import quake as q
from capaman_opt.cli import main
from capaman_opt.ground_motion.losses import LOSS_WARN, processing_lines
from capaman_opt.ground_motion.record import Record

DT = 0.005  # s: Nyquist 100 Hz, so 40 Hz content is a real part of the record
DURATION = 20.0  # s: 40 periods of the 2 Hz sine
F_LOW, F_HIGH = 2.0, 40.0  # Hz: below and above the default 25 Hz low-pass corner
A_LOW, A_HIGH = 1.0, 0.5  # m/s^2
BAND, ORDER = (0.1, 25.0), 4  # the quake defaults (quake.defaults, ProcessingSettings)
STEMS = ("pga_before_mps2", "pga_after_mps2", "pgv_before_mps", "pgv_after_mps", "pgd_before_m", "pgd_after_m")


def gain(f: float) -> float:
    """Amplitude gain of the default band-pass at f, run forwards and backwards (closed form)."""
    w = math.tan(math.pi * f * DT)
    lp = 1.0 / (1.0 + (w / math.tan(math.pi * BAND[1] * DT)) ** (2 * ORDER))
    hp = 1.0 / (1.0 + (math.tan(math.pi * BAND[0] * DT) / w) ** (2 * ORDER))
    return lp * hp


def envelope(t: np.ndarray) -> np.ndarray:
    """sin^2(pi t / T): the record rises from rest and returns to it, its peak mid-record (away from the
    taper); it shifts each sine's frequency by 1 / T = 0.05 Hz only, where the gains do not change."""
    return np.sin(math.pi * t / DURATION) ** 2


def record(high: bool) -> tuple[np.ndarray, np.ndarray]:
    t = DT * np.arange(int(round(DURATION / DT)) + 1)
    a = A_LOW * np.sin(2 * math.pi * F_LOW * t)
    if high:
        a = a + A_HIGH * np.sin(2 * math.pi * F_HIGH * t)
    return t, envelope(t) * a


def expected_after(t: np.ndarray, high: bool = True) -> float:
    """Peak of the filtered record: each sine times its gain."""
    a = A_LOW * gain(F_LOW) * np.sin(2 * math.pi * F_LOW * t)
    if high:
        a = a + A_HIGH * gain(F_HIGH) * np.sin(2 * math.pi * F_HIGH * t)
    return float(np.max(np.abs(envelope(t) * a)))


def motion(high: bool) -> q.RecordMotion:
    _, a = record(high)
    return q.prepare([Record(a, DT, "synthetic.csv", "EW", "m/s^2", "", ())], ["x"])


def test_content_above_the_low_pass_corner_is_reported_removed_and_the_line_names_bandpass_hz() -> None:
    t, a = record(True)
    loss = motion(True).losses[0]
    before = float(np.max(np.abs(a)))
    ref_after = expected_after(t)
    assert gain(F_HIGH) < 0.03 and gain(F_LOW) > 0.999  # the case: 40 Hz is cut, 2 Hz kept
    assert loss["pga_before_mps2"] == pytest.approx(before, rel=1e-12)
    assert loss["pga_after_mps2"] < loss["pga_before_mps2"]
    assert loss["pga_after_mps2"] == pytest.approx(ref_after, rel=1e-4)
    share = 1 - ref_after / before
    assert share > 0.25
    assert loss["removed_rel"]["pga"] == pytest.approx(share, abs=1e-4)
    cause = loss["causes"]["pga"]
    assert cause["key"] == "bandpass_hz" and cause["step"].startswith("low-pass at 25 Hz")
    assert cause["removed_rel_without"] < LOSS_WARN  # without the low-pass nothing worth saying is removed
    lines = processing_lines({"processing": {"losses": {"x": loss}}})
    assert lines[0].startswith(f"  processing: x PGA {before:.4g} -> {loss['pga_after_mps2']:.4g} m/s^2 (")
    assert f"({-100 * loss['removed_rel']['pga']:+.1f} %)" in lines[0]
    warn = [ln for ln in lines if ln.lstrip().startswith("!")]
    assert len(warn) == 1
    assert f"removes {100 * share:.1f} % of the x PGA" in warn[0]
    assert "low-pass at 25 Hz" in warn[0] and "[processing] bandpass_hz" in warn[0]


def test_before_is_the_record_integrated_without_processing() -> None:
    _, a = record(True)
    loss = motion(True).losses[0]
    v = cumulative_trapezoid(a, dx=DT, initial=0.0)
    d = cumulative_trapezoid(v, dx=DT, initial=0.0)
    assert loss["pgv_before_mps"] == pytest.approx(np.max(np.abs(v)), rel=1e-12)
    assert loss["pgd_before_m"] == pytest.approx(np.max(np.abs(d)), rel=1e-12)
    assert "no demean, baseline, taper or filter" in loss["before"]


def test_a_record_without_content_above_the_corner_gives_no_line() -> None:
    t, a = record(False)
    loss = motion(False).losses[0]
    # a 2 Hz sine passes the band: the peak stays (gain at 2 Hz, sampled peak of the sine)
    assert loss["pga_after_mps2"] == pytest.approx(expected_after(t, high=False), rel=1e-4)
    assert loss["removed_rel"]["pga"] < LOSS_WARN and loss["causes"] == {}
    lines = processing_lines({"processing": {"losses": {"x": loss}}})
    assert len(lines) == 1 and "!" not in lines[0]


def write_csv(path: Path) -> Path:
    t, a_x = record(True)
    _, a_z = record(False)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t_s", "EW_m/s^2", "UP_m/s^2"])
        for row in zip(t, a_x, a_z, strict=True):
            w.writerow([f"{row[0]:.3f}", repr(float(row[1])), repr(float(row[2]))])
    return path


def test_cli_report_has_the_keys_per_component_and_the_summary_the_share(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    rec = write_csv(tmp_path / "two_sines.csv")
    rc = main(["quake", "check", str(rec), "--length-scale", "0.2", "--no-search", "--out", str(tmp_path / "o")])
    assert rc in (0, 3)
    out = capsys.readouterr().out
    r = json.loads((tmp_path / "o" / "report.json").read_text())
    losses = r["processing"]["losses"]
    assert set(losses) == {"x", "z"}
    for axis, e in losses.items():
        assert all(isinstance(e[k], float) and e[k] >= 0 for k in STEMS), axis
        assert e["file"] == str(rec) and e["component"] == {"x": "EW_m/s^2", "z": "UP_m/s^2"}[axis]
    t, a = record(True)
    assert losses["x"]["pga_after_mps2"] == pytest.approx(expected_after(t), rel=1e-4)
    assert losses["z"]["causes"] == {}
    m = re.search(r"processing: x PGA ([\d.]+) -> ([\d.]+) m/s\^2 \(-([\d.]+) %\)", out)
    assert m and float(m[3]) == pytest.approx(100 * (1 - expected_after(t) / np.max(np.abs(a))), abs=0.051)
    assert re.search(r"processing: z PGA [\d.]+ -> [\d.]+ m/s\^2", out)
    warn = [ln for ln in out.splitlines() if ln.lstrip().startswith("!")]
    assert len(warn) == 1 and "x PGA" in warn[0] and "bandpass_hz" in warn[0]
