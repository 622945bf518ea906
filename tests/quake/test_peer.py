"""PEER's own displacement (a ``.DT2`` beside the ``.AT2``) compared on screen and drawn, for check and fit.

References: the ``.DT2`` file read here with a few lines of parsing (NPTS, DT, values in cm),
independent of the package's readers, and numpy's Pearson correlation.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from testdata import RECORDS

from capaman_opt.cli import main
from capaman_opt.io import quake_problem
from capaman_opt.plots import peer as peer_plots

AT2 = RECORDS / "RSN6_IMPVALL.I_I-ELC180.AT2"
DT2 = AT2.with_suffix(".DT2")


def read_dt2(path: Path) -> tuple[np.ndarray, float]:
    """PEER's displacement (m) and DT (s), parsed here: four header lines, then values in cm."""
    lines = path.read_text().splitlines()
    assert "UNITS OF CM" in lines[2]
    m = re.search(r"NPTS=\s*(\d+),\s*DT=\s*([\d.]+)", lines[3])
    assert m
    values = np.array([float(v) for ln in lines[4:] for v in ln.split()])
    assert values.size == int(m[1])
    return values / 100.0, float(m[2])


def test_check_prints_the_comparison_and_writes_the_figure(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    rc = main(["quake", "check", str(AT2), "--length-scale", "0.05", "--no-search", "--out", str(tmp_path)])
    assert rc in (0, 3)
    out = capsys.readouterr().out
    peer, _ = read_dt2(DT2)
    r = json.loads((tmp_path / "report.json").read_text())
    line = next(ln for ln in out.splitlines() if "PEER displacement, x" in ln)
    m = re.search(r"peak ratio ([\d.]+) \(ours ([\d.]+) mm, PEER ([\d.]+) mm\), correlation ([\d.]+)", line)
    assert m and DT2.name in line
    assert float(m[3]) == pytest.approx(1e3 * np.max(np.abs(peer)), abs=0.051)
    assert float(m[1]) == pytest.approx(float(m[2]) / float(m[3]), abs=2e-3)
    assert r["processing"]["peer_displacement"]["x"]["correlation"] == pytest.approx(float(m[4]), abs=5e-4)
    assert (tmp_path / "peer_displacement.png").stat().st_size > 0
    assert "peer_displacement.png" in r["files"]


def test_the_figure_holds_ours_and_peers_series_in_record_time() -> None:
    # A window and a length scale, so that record time and ground units are both exercised.
    job = quake_problem.read(quake_problem.Options(records=[str(AT2)], length_scale="0.05", record_window="2,20"))
    motion, _, target = job.prepare()
    peer, dt = read_dt2(DT2)
    fig = peer_plots.displacement(peer_plots.traces(target, job.peer), "t")
    top, bottom = fig.axes[0], fig.axes[1]
    ours_line, peer_line = top.lines[0], top.lines[1]
    np.testing.assert_allclose(ours_line.get_xdata(), motion.t0 + motion.t, atol=1e-9)
    np.testing.assert_allclose(ours_line.get_ydata(), 1e3 * motion.disp[:, 0], atol=1e-9)
    i0, i1 = 200, 2000  # the window 2 .. 20 s at DT = 0.01 s
    assert dt == pytest.approx(0.01)
    np.testing.assert_allclose(peer_line.get_xdata(), dt * np.arange(i0, i1 + 1), atol=1e-9)
    np.testing.assert_allclose(peer_line.get_ydata(), 1e3 * peer[i0 : i1 + 1], atol=1e-9)
    np.testing.assert_allclose(bottom.lines[0].get_ydata(), 1e3 * (motion.disp[:, 0] - peer[i0 : i1 + 1]), atol=1e-9)
    corr = np.corrcoef(motion.disp[:, 0], peer[i0 : i1 + 1])[0, 1]
    assert f"correlation {corr:.3f}" in top.get_title()


def test_fit_prints_the_comparison_and_writes_the_figure(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    args = ["quake", "fit", str(AT2), "--length-scale", "0.01", "--record-window", "0,3", "--out", str(tmp_path)]
    assert main(args) in (0, 3)
    out = capsys.readouterr().out
    assert re.search(r"PEER displacement, x \(RSN6_IMPVALL\.I_I-ELC180\.DT2\): peak ratio [\d.]+ .*correlation", out)
    assert re.search(r"processing: x PGA [\d.]+ -> [\d.]+ m/s\^2", out)
    r = json.loads((tmp_path / "report.json").read_text())
    assert (tmp_path / "peer_displacement.png").stat().st_size > 0 and "peer_displacement.png" in r["files"]


def test_no_dt2_no_line_and_no_figure(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    rec = RECORDS / "RSN6_IMPVALL.I_I-ELC270.AT2"
    assert not rec.with_suffix(".DT2").exists()
    rc = main(["quake", "check", str(rec), "--length-scale", "0.05", "--no-search", "--out", str(tmp_path)])
    assert rc in (0, 3)
    assert "PEER displacement" not in capsys.readouterr().out
    assert not (tmp_path / "peer_displacement.png").exists()
