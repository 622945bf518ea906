"""A real PEER NGA-West2 download surveyed as it came: folder, zip, two downloads merged.

References: PEER's own ``_SearchResults.csv`` beside the records, read here with the csv module
(independently of the package): one row per RSN, its catalogue columns, and PEER's listed D5-95
(the larger horizontal's, to 0.1 s) and Arias intensity (rounded to 0.1 m/s).
"""

from __future__ import annotations

import json
import shutil
import zipfile
from pathlib import Path

import pytest
from testdata import PEER_DOWNLOAD as PEER
from testdata import RECORDS, peer_metadata

from capaman_opt.cli import main
from capaman_opt.io import catalogue as cat

FAST = ["--length-scale", "0.05", "--record-window", "0,10", "--no-search", "--workers", "0"]
CATALOGUE = {"rsn": "Record Sequence Number", "earthquake": "Earthquake Name", "year": "Year",
             "station": "Station Name", "magnitude": "Magnitude", "mechanism": "Mechanism", "rjb_km": "Rjb (km)",
             "rrup_km": "Rrup (km)", "vs30_mps": "Vs30 (m/sec)", "peer_d5_95_s": "5-95% Duration (sec)",
             "peer_arias_mps": "Arias Intensity (m/sec)", "peer_scale_factor": "Scale Factor"}  # fmt: skip


def _survey(args: list[str], out: Path, capsys: pytest.CaptureFixture) -> tuple[int, list[dict[str, str]], str]:
    code = main(["quake", "survey", *args, "--out", str(out)])
    err = capsys.readouterr().err
    rows = cat.read_survey_csv(out / "survey.csv") if (out / "survey.csv").is_file() else []
    return code, rows, err


@pytest.fixture(scope="module")
def folder_rows(tmp_path_factory: pytest.TempPathFactory) -> tuple[list[dict[str, str]], Path]:
    out = tmp_path_factory.mktemp("peer") / "folder"
    assert main(["quake", "survey", str(PEER), *FAST, "--out", str(out)]) == 0
    return cat.read_survey_csv(out / "survey.csv"), out


def test_one_row_per_rsn_and_no_companion_or_report_rows(folder_rows) -> None:
    rows, out = folder_rows
    peer = peer_metadata()
    assert sorted(r["rsn"] for r in rows) == sorted(peer) and len(rows) == 6
    for r in rows:
        assert r["status"] == "ok", r["error"]
        assert not any(f.lower().endswith((".vt2", ".dt2", ".csv")) for f in r["record"].split(";"))
    doc = json.loads((out / "survey.json").read_text())
    assert doc["survey"]["found"]["companions"] == 32 and doc["survey"]["found"]["reports"]
    assert sorted(Path(f).name for f in doc["survey"]["found"]["skipped"]) == ["PROVENANCE.md", "README.md"]


def test_catalogue_columns_are_peers(folder_rows) -> None:
    rows, _ = folder_rows
    peer = peer_metadata()
    for r in rows:
        p = peer[r["rsn"]]
        for col, name in CATALOGUE.items():
            if col in ("earthquake", "station", "mechanism"):
                assert r[col] == p[name], (col, r["set"])
            else:
                assert float(r[col]) == float(p[name]), (col, r["set"])
    by_rsn = {r["rsn"]: r for r in rows}
    assert "no vertical" in by_rsn["43"]["notes"] and "no vertical" in by_rsn["98"]["notes"]
    assert "flipped to positive up" in by_rsn["1"]["notes"] and by_rsn["40"]["components"].endswith("VRT")


def test_durations_and_arias_are_peers(folder_rows) -> None:
    rows, _ = folder_rows
    peer = peer_metadata()
    for r in rows:
        p = peer[r["rsn"]]
        assert abs(float(r["d5_95_s"]) - float(p["5-95% Duration (sec)"])) <= 0.05 + 1e-9, r["set"]
        assert round(float(r["arias_mps"]), 1) == float(p["Arias Intensity (m/sec)"]), r["set"]


def _table(rows: list[dict[str, str]]) -> list[dict[str, str]]:
    """A table without the columns that name where the files were (paths)."""
    return [{k: v for k, v in r.items() if k not in ("record",)} for r in rows]


def test_the_folder_its_zip_and_two_downloads_merged_give_the_same_table(folder_rows, tmp_path: Path, capsys) -> None:
    rows, _ = folder_rows
    z = tmp_path / "PEERNGARecords_Unscaled.zip"
    with zipfile.ZipFile(z, "w", compression=zipfile.ZIP_DEFLATED) as f:
        for p in sorted(PEER.iterdir()):
            f.write(p, f"PEERNGARecords_Unscaled/{p.name}")
    code, zipped, _ = _survey([str(z), *FAST], tmp_path / "zip", capsys)
    assert code == 0 and _table(zipped) == _table(rows)
    assert all(".zip/" in r["record"] for r in zipped)
    # two downloads that overlap (RSN 40 and 43 in both), each with PEER's report beside it
    a, b = tmp_path / "dl1", tmp_path / "dl2"
    for d, keep in ((a, ("RSN1_", "RSN4_", "RSN40_", "RSN43_")), (b, ("RSN40_", "RSN43_", "RSN48_", "RSN98_"))):
        d.mkdir()
        shutil.copy(PEER / "_SearchResults.csv", d)
        for p in PEER.iterdir():
            if p.name.startswith(keep):
                shutil.copy(p, d)
    code, merged, _ = _survey([str(a), str(b), *FAST], tmp_path / "merged", capsys)
    assert code == 0 and _table(merged) == _table(rows)


def test_a_set_the_axes_do_not_fit_is_a_row(tmp_path: Path, capsys) -> None:
    one = RECORDS / "elCentro.AT2"  # one component: --axes x fits it
    code, rows, err = _survey([str(PEER), str(one), *FAST, "--axes", "x"], tmp_path / "axes", capsys)
    assert code == 0, err
    by_set = {r["set"]: r for r in rows}
    assert by_set["elCentro"]["status"] == "ok"
    failed = [r for r in rows if r["set"] != "elCentro"]
    assert len(failed) == 6 and all(r["status"] == "failed" and "axes" in r["error"] for r in failed)


def test_a_scale_at_the_searchs_bound_is_a_bound(tmp_path: Path, capsys) -> None:
    files = [str(PEER / "RSN98_HOLLISTR_A-G01157.AT2"), str(PEER / "RSN98_HOLLISTR_A-G01247.AT2")]
    code = main(["quake", "check", *files, "--length-scale", "0.05", "--record-window", "0,10", "--out",
                 str(tmp_path / "c")])  # fmt: skip
    out = capsys.readouterr().out
    rep = json.loads((tmp_path / "c" / "report.json").read_text())
    assert code == 0 and rep["max_length_scale"] == 10.0 and rep["max_length_scale_is_bound"] is True
    assert rep["max_length_scale_search"]["infeasible_at"] is None
    assert "≥ 10, the search's bound" in out
    assert rep["min_time_scale_is_bound"] is False and rep["min_time_scale_search"]["infeasible_at"] is not None
    ims = rep["intensity"]
    assert [c["axis"] for c in ims["components"]] == ["x", "y"]
    assert ims["set"]["as_read"]["d5_95_s"] == max(c["as_read"]["d5_95_s"] for c in ims["components"])
