"""Records kept as their agency processed them (issue 21, item 1): a PEER NGA AT2 or a V2 file is only
integrated by default, so its displacement is PEER's own DT2; raw records keep the full chain; a
``[processing]`` key switches its step on, and the screen names what ran."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from testdata import PEER_DOWNLOAD, RECORDS

from capaman_opt.ground_motion.losses import chain_lines
from capaman_opt.io.records import read_record
from capaman_opt.quake.ground import prepare

INTEGRATION_ONLY = ["trapezoid integration"]


def _dt2_m(path: Path) -> np.ndarray:
    """PEER's displacement (its DT2, in cm, values after the 4-line header) in m, read with numpy alone."""
    lines = path.read_text().splitlines()
    assert "UNITS OF CM" in lines[2].upper() and "NPTS" in lines[3].upper()
    return 0.01 * np.array(" ".join(lines[4:]).split(), dtype=float)


@pytest.mark.parametrize("at2", sorted(PEER_DOWNLOAD.glob("*.AT2")), ids=lambda p: p.stem)
def test_the_default_displacement_of_a_peer_record_is_peers_dt2(at2: Path) -> None:
    (rec,) = read_record(at2)
    motion = prepare([rec], ["z" if "UP" in at2.stem or "DWN" in at2.stem else "x"])
    assert motion.settings[0]["steps"] == INTEGRATION_ONLY
    ours = motion.disp[:, 0]
    peer = motion.components[0]["sign"] * _dt2_m(at2.with_suffix(".DT2"))
    assert ours.size == peer.size
    assert np.corrcoef(ours, peer)[0, 1] >= 0.9999
    assert np.max(np.abs(ours)) == pytest.approx(np.max(np.abs(peer)), rel=1e-3)


def test_v2_records_are_kept_as_corrected_and_other_at2_files_are_raw() -> None:
    v2 = prepare(read_record(RECORDS / "ce89486SampleInput.v2"), ["x", "y", "z"])
    assert all(s["steps"] == INTEGRATION_ONLY for s in v2.settings)
    assert all(c["processed_by"] for c in v2.components)
    raw = prepare(read_record(RECORDS / "elCentro.AT2"), ["x"])  # a Peknold file, not PEER's: raw chain
    assert raw.components[0]["processed_by"] == ""
    assert any("band-pass 0.1-20 Hz" in s for s in raw.settings[0]["steps"])  # dt 0.02 s: 0.8 Nyquist


def _csv(tmp_path: Path, note: str) -> Path:
    t = 0.01 * np.arange(400)
    a = 0.2 * np.sin(2 * np.pi * 1.5 * t) * np.exp(-0.5 * t)
    body = "\n".join(f"{ti:.2f},{ai:.6f}" for ti, ai in zip(t, a, strict=True))
    f = tmp_path / "rec.csv"
    f.write_text(f"# a test record\n{note}t_s,EW_g\n{body}\n")
    return f


def test_a_csv_is_processed_unless_it_carries_a_processing_note(tmp_path: Path) -> None:
    raw = prepare(read_record(_csv(tmp_path, "")), ["x"])
    assert raw.settings[0]["steps"][0] == "demean" and "displacement baseline (order 6)" in raw.settings[0]["steps"]
    (rec,) = read_record(_csv(tmp_path, "# processing: filtered 0.1-25 Hz by the agency\n"))
    assert rec.processed_by == "filtered 0.1-25 Hz by the agency"
    assert prepare([rec], ["x"]).settings[0]["steps"] == INTEGRATION_ONLY
    (none,) = read_record(_csv(tmp_path, "# processing: none\n"))
    assert none.processed_by == ""


def test_filtering_a_processed_record_is_a_choice_recorded_and_named() -> None:
    (rec,) = read_record(PEER_DOWNLOAD / "RSN4_IMPVALL.BG_B-ELC000.AT2")
    motion = prepare([rec], ["x"], {"bandpass_hz": [0.2, 20.0]})
    steps = motion.settings[0]["steps"]
    # only the step asked for, then the integration: no demean, baseline or taper came with it
    assert steps == ["zero-phase Butterworth band-pass 0.2-20 Hz (order 4)", "trapezoid integration"]
    assert motion.settings[0]["processing"]["bandpass_hz"] == [0.2, 20.0]
    report = {"records": motion.components, "processing": {"per_component": motion.settings}}
    (line,) = chain_lines(report)
    assert "x as processed by its agency (PEER NGA" in line and "band-pass 0.2-20 Hz" in line
