"""A fit that did not converge is reported as such and its table is not exported as if it were
optimal (issue 9, point 7): no crank_table.csv, the screen says why; ``--force`` writes it, marked."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from testdata import RECORDS

from capaman_opt.cli import main

PROBLEM = """
[quake]
records = ["{rec}"]
axes = ["x"]
length_scale = 0.25
time_scale = 0.2
record_window_s = [0.0, 2.0]

[quake.fit]
window_s = 2.0
max_iter = {iters}
"""


def _run(tmp_path: Path, iters: int, *extra: str) -> tuple[int, dict, Path]:
    p = tmp_path / f"fit{iters}.toml"
    p.write_text(PROBLEM.format(rec=(RECORDS / "RSN6_IMPVALL.I_I-ELC180.AT2").as_posix(), iters=iters))
    out = tmp_path / f"out{iters}{'f' if extra else ''}"
    code = main(["quake", "fit", "--problem", str(p), "--out", str(out), *extra])
    return code, json.loads((out / "report.json").read_text()), out


def test_a_fit_stopped_by_its_iteration_budget_writes_no_table(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    code, r, out = _run(tmp_path, 2)
    text = capsys.readouterr().out
    assert code == 3 and r["optimal"] is False
    assert not (out / "crank_table.csv").exists()
    assert "crank_table.csv" not in r["files"]
    assert r["crank_table"]["written"] is False and "did not converge" in r["crank_table"]["not_written_because"]
    assert "no crank table written: the fit did not converge" in text and "--force" in text


def test_force_writes_it_marked(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    code, r, out = _run(tmp_path, 2, "--force")
    text = capsys.readouterr().out
    assert code == 3 and r["optimal"] is False
    assert (out / "crank_table.csv").is_file() and "crank_table.csv" in r["files"]
    assert r["crank_table"]["written"] is True and r["crank_table"]["forced"] is True
    assert "--force: wrote crank_table.csv although the fit did not converge" in text
