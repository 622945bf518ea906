"""A verb's output folder holds one whole result (``io.result_dir``): staged, then committed at once.

A failure part way leaves the previous result byte for byte; a new result replaces every file of
the old one (a stale crank table included) and nothing the package did not write.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from testdata import RECORDS, ROOT

from capaman_opt.cli import main
from capaman_opt.io import export
from capaman_opt.io.result_dir import MANIFEST, manifest_files, result_dir


def _snapshot(d: Path) -> dict[str, bytes]:
    """Every file under ``d`` (hidden ones included) by relative path, with its bytes."""
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


def _write(staged: Path, files: dict[str, str]) -> None:
    for name, text in files.items():
        (staged / name).write_text(text)


def test_two_results_in_a_row_leave_the_second_and_the_foreign_files(tmp_path: Path) -> None:
    d = tmp_path / "out"
    d.mkdir()
    (d / "notes.txt").write_text("mine")  # the user's: no manifest names it
    (d / "rows").mkdir()
    (d / "rows" / "r1.json").write_text("{}")  # a survey's resume store, outside any result
    with result_dir(d) as staged:
        _write(staged, {"report.json": "1", "crank_table.csv": "table 1", "a.png": "png 1"})
        assert not (d / "report.json").exists()  # staged only, until the block ends
    assert manifest_files(d) == ["a.png", "crank_table.csv", "report.json"]
    with result_dir(d) as staged:
        _write(staged, {"report.json": "2", "b.png": "png 2"})
    assert _snapshot(d) == {
        MANIFEST: (d / MANIFEST).read_bytes(),
        "b.png": b"png 2",
        "notes.txt": b"mine",
        "report.json": b"2",
        "rows/r1.json": b"{}",
    }
    assert manifest_files(d) == ["b.png", "report.json"]
    assert not [p for p in d.iterdir() if p.name.startswith(".staging-")]


def test_a_failure_in_the_block_changes_nothing(tmp_path: Path) -> None:
    d = tmp_path / "out"
    with result_dir(d) as staged:
        _write(staged, {"report.json": "old", "crank_table.csv": "old table"})
    before = _snapshot(d)
    for error in (RuntimeError("boom"), KeyboardInterrupt()):
        with pytest.raises(type(error)), result_dir(d) as staged:
            _write(staged, {"report.json": "new"})
            raise error
        assert _snapshot(d) == before  # no staging folder left either


def test_a_manifest_never_names_a_file_outside_the_folder(tmp_path: Path) -> None:
    d = tmp_path / "out"
    d.mkdir()
    (tmp_path / "precious.txt").write_text("keep")
    (d / MANIFEST).write_text(json.dumps({"files": ["../precious.txt", ".hidden", "", 3, "ok.txt"]}))
    assert manifest_files(d) == ["ok.txt"]
    with result_dir(d) as staged:
        _write(staged, {"report.json": "1"})
    assert (tmp_path / "precious.txt").read_text() == "keep"


def test_the_current_folder_can_hold_a_result(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "setup.py").write_text("# not ours")
    for text in ("1", "2"):
        with result_dir(Path(".")) as staged:
            _write(staged, {"summary.json": text})
    assert sorted(p.name for p in tmp_path.iterdir()) == [MANIFEST, "setup.py", "summary.json"]


# ---------------------------------------------------------------- through the verbs
def test_simulate_failing_part_way_leaves_the_older_result_byte_identical(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "sim"
    prob = str(ROOT / "problems" / "paper_fig4.toml")
    assert main(["simulate", prob, "--out", str(out)]) == 0
    (out / "mine.txt").write_text("foreign")
    before = _snapshot(out)

    def fails(path: Path, obj: object) -> None:  # summary.json comes last: fig4.png and the table are staged
        assert (path.parent / "trajectory.csv").is_file() and (path.parent / "fig4.png").is_file()
        raise OSError("disk full")

    monkeypatch.setattr(export, "write_json", fails)
    with pytest.raises(OSError, match="disk full"):
        main(["simulate", prob, "--out", str(out), "--rate", "500"])
    assert _snapshot(out) == before


def _check(out: Path, *extra: str) -> int:
    return main(["quake", "check", str(RECORDS / "RSN6_IMPVALL.I_I-ELC180.AT2"), "--axes", "x", "--record-window",
                 "0,5", "--no-search", "--out", str(out), *extra])  # fmt: skip


def test_an_infeasible_check_after_a_feasible_one_leaves_no_crank_table(tmp_path: Path) -> None:
    out = tmp_path / "q"
    assert _check(out, "--length-scale", "0.25") == 0
    assert (out / "crank_table.csv").is_file()
    assert _check(out, "--length-scale", "1") == 3
    report = json.loads((out / "report.json").read_text())
    assert report["feasible"] is False and report["crank_table"] is None
    assert not (out / "crank_table.csv").exists()
    assert sorted(report["files"]) == manifest_files(out)
    assert sorted(p.name for p in out.iterdir()) == sorted([MANIFEST, *report["files"]])


def test_a_check_failing_part_way_leaves_the_older_result(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "q"
    assert _check(out, "--length-scale", "0.25") == 0
    before = _snapshot(out)
    real = export.write_csv

    def then_fail(path: Path, *a: object, **k: object) -> None:  # the table staged, report.json not yet
        real(path, *a, **k)
        raise RuntimeError("the disk went away")

    monkeypatch.setattr(export, "write_csv", then_fail)
    with pytest.raises(RuntimeError, match="the disk went away"):
        _check(out, "--length-scale", "0.2")
    assert _snapshot(out) == before
