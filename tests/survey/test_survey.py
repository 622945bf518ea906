"""Catalogue surveys on Dask: serial = cluster row for row, resumable, error rows, motor sizing, quake check's answers.

The surveys here use short real records, ``--no-search`` (except one set compared with
``quake check``) and a length scale small enough to be feasible, so the whole file runs
in well under a minute and a half on two shared cores.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from importlib import resources
from pathlib import Path

import psutil
import pytest
from testdata import PROBLEMS, RECORDS

from capaman_opt.cli import main
from capaman_opt.io import catalogue as cat
from capaman_opt.limits import KINDS, Limits
from capaman_opt.survey import sizing

SHIPPED = Path(str(resources.files("capaman_opt") / "data" / "records"))
ARGS = ["--length-scale", "0.05", "--no-search"]
SETS = ["elc180", "elcentro_ns", "elc_up", "missing", "broken"]


@pytest.fixture(scope="module")
def catalogue(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("catalogue")
    (d / "broken.AT2").write_text("PEER RECORD\nno header card here\n1 2 3\n")
    text = (
        "set,file,axis\n"
        f"elc180,{SHIPPED / 'RSN6_IMPVALL.I_I-ELC180.AT2'},x\n"
        f"elcentro_ns,{RECORDS / 'elCentro.AT2'},x\n"
        f"elc_up,{SHIPPED / 'RSN6_IMPVALL.I_I-ELC-UP.AT2'},z\n"
        "missing,nope.AT2,x\n"  # a file the catalogue names but that is not there: an error row
        "broken,broken.AT2,x\n"  # a malformed file: an error row
    )
    (d / "catalogue.csv").write_text(text)
    return d / "catalogue.csv"


def _survey(args: list[str], out: Path, capsys: pytest.CaptureFixture | None = None) -> tuple[int, dict]:
    code = main(["quake", "survey", *args, "--out", str(out)])
    if capsys is not None:
        capsys.readouterr()
    doc = json.loads((out / "survey.json").read_text()) if (out / "survey.json").is_file() else {}
    return code, doc


@pytest.fixture(scope="module")
def serial(catalogue: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The reference survey: every task in this process, one at a time (``--workers 0``)."""
    out = tmp_path_factory.mktemp("serial")
    code, _ = _survey(["--catalogue", str(catalogue), *ARGS, "--workers", "0"], out)
    assert code == 0
    return out


def _rows(out: Path) -> dict[str, dict[str, str]]:
    return {r["set"]: r for r in cat.read_survey_csv(out / "survey.csv")}


def test_error_rows_never_stop_the_survey(serial: Path) -> None:
    rows = _rows(serial)
    assert list(rows) == SETS  # a catalogue's sets in its own order
    for s in ("elc180", "elcentro_ns", "elc_up"):
        assert rows[s]["status"] == "ok" and rows[s]["feasible"] == "true" and rows[s]["error"] == ""
        assert float(rows[s]["peak_torque_Nm"]) > 0 and float(rows[s]["pga_mps2"]) > 0
    assert rows["missing"]["status"] == "failed" and "nope.AT2" in rows["missing"]["error"]
    assert "not found" in rows["missing"]["error"]
    assert rows["broken"]["status"] == "failed" and "broken.AT2" in rows["broken"]["error"]
    assert rows["broken"]["feasible"] == "" and rows["broken"]["max_length_scale"] == ""
    assert rows["elc180"]["event"] == "Imperial Valley-02" and rows["elc180"]["station"] == "El Centro Array #9"
    assert rows["elc_up"]["axes"] == "z" and int(rows["elcentro_ns"]["npts"]) == 1559
    assert "nan" not in (serial / "survey.csv").read_text().lower()
    doc = json.loads((serial / "survey.json").read_text())
    assert doc["totals"]["checked"] == 3 and doc["totals"]["failed"] == 2 and doc["totals"]["computed"] == 5
    assert all(r["elapsed_s"] is not None for r in doc["rows"]) and doc["versions"]["capaman_opt"]
    assert all((serial / f).is_file() for f in ("survey_scale.png", "survey_demands.png", "survey_motor.png"))


def test_local_cluster_answers_equal_serial_answers_row_for_row(serial: Path, catalogue: Path, tmp_path: Path) -> None:
    code, doc = _survey(["--catalogue", str(catalogue), *ARGS, "--workers", "2"], tmp_path)
    assert code == 0
    assert doc["survey"]["engine"]["kind"] == "LocalCluster" and doc["survey"]["engine"]["workers"] == 2
    assert (tmp_path / "survey.csv").read_text() == (serial / "survey.csv").read_text()
    # the work was shared: both worker processes took sets
    assert len({r["worker"] for r in doc["rows"]}) == 2


def test_a_killed_survey_resumes_with_only_the_missing_rows(serial: Path, catalogue: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "capaman_opt.cli", "quake", "survey", "--catalogue", str(catalogue), *ARGS,
           "--workers", "1", "--out", str(out)]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    family: list[psutil.Process] = []
    try:
        t0 = time.monotonic()
        while not list((out / "rows").glob("*.json")) and proc.poll() is None and time.monotonic() - t0 < 120:
            time.sleep(0.02)
        family = psutil.Process(proc.pid).children(recursive=True)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the client and its worker processes, mid-survey
        proc.wait()
        for p in family:  # any that left the process group
            if p.is_running():
                p.kill()
    saved = sorted((out / "rows").glob("*.json"))
    assert 1 <= len(saved) < len(SETS), "the kill should land mid-survey"
    for f in saved:  # whole rows only
        assert json.loads(f.read_text())["row"]["set"] in SETS
    assert not (out / "survey.csv").exists()
    code, doc = _survey(["--catalogue", str(catalogue), *ARGS, "--workers", "0"], out)
    assert code == 0
    assert doc["totals"]["reused"] == len(saved) and doc["totals"]["computed"] == len(SETS) - len(saved)
    assert (out / "survey.csv").read_text() == (serial / "survey.csv").read_text()


def test_changed_arguments_never_reuse_rows(serial: Path, catalogue: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    shutil.copytree(serial, out)
    code, doc = _survey(["--catalogue", str(catalogue), "--length-scale", "0.04", "--no-search", "--workers", "0"],
                        out)  # fmt: skip
    assert code == 0 and doc["totals"]["reused"] == 0 and doc["totals"]["computed"] == len(SETS)
    assert {r["length_scale"] for r in _rows(out).values() if r["status"] == "ok"} == {"0.04"}
    # the first run's rows are still there, untouched: asking its question again reuses all of them
    code, doc = _survey(["--catalogue", str(catalogue), *ARGS, "--workers", "0"], out)
    assert doc["totals"]["reused"] == len(SETS) and doc["totals"]["computed"] == 0
    assert (out / "survey.csv").read_text() == (serial / "survey.csv").read_text()


def test_a_folder_with_a_malformed_file_completes_with_an_error_row(tmp_path: Path, capsys) -> None:
    d = tmp_path / "records"
    d.mkdir()
    shutil.copy(RECORDS / "elCentro.AT2", d)
    shutil.copy(RECORDS / "RSN6_IMPVALL.I_I-ELC180.DT2", d)
    (d / "zz_broken.AT2").write_text("PEER\nheader\nIN UNITS OF G\nNPTS=  4, DT= .01 SEC\n0.1 0.2 zz 0.4\n")
    (d / "README.md").write_text("not a record, not a row\n")
    code, doc = _survey([str(d), *ARGS, "--workers", "0"], tmp_path / "out", capsys)
    assert code == 0
    rows = _rows(tmp_path / "out")
    # the DT2 beside a record is its companion and the README a file that is not a record: neither is a row
    assert list(rows) == ["elCentro", "zz_broken"]
    assert rows["elCentro"]["status"] == "ok"
    assert rows["zz_broken"]["status"] == "failed" and "zz_broken.AT2, line 5" in rows["zz_broken"]["error"]
    assert doc["survey"]["found"]["companions"] == 1 and doc["survey"]["found"]["skipped"] == [str(d / "README.md")]


def test_a_survey_where_no_set_could_be_checked_exits_3(tmp_path: Path, capsys) -> None:
    (tmp_path / "a.AT2").write_text("nothing\n")
    code, doc = _survey([str(tmp_path / "a.AT2"), *ARGS, "--workers", "0"], tmp_path / "out", capsys)
    assert code == 3 and doc["totals"]["failed"] == 1 and (tmp_path / "out" / "survey.csv").is_file()


@pytest.mark.parametrize(
    "args, words",
    [
        (["--catalogue", "{bad}"], "bad.csv:2:"),
        (["{empty}"], "no record files found"),
        (["--catalogue", "{cat}", "--length-scale", "big"], "--length-scale"),
        (["--catalogue", "{cat}", "--axes", "q"], "unknown axis"),
    ],
)
def test_bad_input_exits_2(args: list[str], words: str, catalogue: Path, tmp_path: Path, capsys) -> None:
    (tmp_path / "bad.csv").write_text("set,file,axis\nz,z.AT2,up\n")
    (tmp_path / "empty").mkdir()
    sub = {"{bad}": str(tmp_path / "bad.csv"), "{empty}": str(tmp_path / "empty"), "{cat}": str(catalogue)}
    code = main(["quake", "survey", *[sub.get(a, a) for a in args], "--out", str(tmp_path / "out")])
    assert code == 2 and words in capsys.readouterr().err
    assert not (tmp_path / "out" / "survey.csv").exists()


def test_the_problem_names_its_catalogue(tmp_path: Path, capsys) -> None:
    code, doc = _survey(["--problem", str(PROBLEMS / "survey_catalogue.toml"), "--no-search", "--workers", "0"],
                        tmp_path, capsys)  # fmt: skip
    assert code == 0
    rows = _rows(tmp_path)
    assert list(rows) == ["elcentro_180_x", "elcentro_270_x", "elcentro_up_z", "elcentro_horizontal_xy",
                          "elcentro_combined_xyz"]  # fmt: skip
    assert all(r["status"] == "ok" for r in rows.values())
    assert rows["elcentro_combined_xyz"]["axes"] == "x;y;z"
    assert doc["problem"]["name"] == "survey_catalogue" and doc["limits_used"]["torque_Nm"] == 2.0


# --------------------------------------------------------------------------- the answers
def test_a_row_is_quake_checks_answer(tmp_path: Path, capsys) -> None:
    rec = str(RECORDS / "elCentro.AT2")
    assert main(["quake", "check", rec, "--axes", "x", "--length-scale", "0.05", "--out", str(tmp_path / "chk")]) == 0
    report = json.loads((tmp_path / "chk" / "report.json").read_text())
    code, doc = _survey([rec, "--axes", "x", "--length-scale", "0.05", "--workers", "0"], tmp_path / "sv", capsys)
    row = json.loads((tmp_path / "sv" / doc["rows"][0]["row_file"]).read_text())["row"]
    for k in ("feasible", "max_length_scale", "min_time_scale"):
        assert row[k] == report[k], k
    assert row["details"]["home_alpha_deg"] == report["home"]["alpha_deg"]  # the worker's cached home is check's
    assert row["peak_torque_Nm"] == max(e["peak"] for e in report["limits"]["torque"]["per_crank"])
    words = KINDS[row["binding_limit"]].words
    assert report["max_length_scale_search"]["binding"].startswith(words)


def test_motor_sizing_from_the_rows_peak_torques(serial: Path, catalogue: Path, tmp_path: Path) -> None:
    rows = list(_rows(serial).values())
    doc = json.loads((serial / "survey.json").read_text())
    checked = [r for r in rows if r["status"] == "ok"]
    needs = sorted(float(r["peak_torque_Nm"]) for r in checked if r["feasible_except_torque"] == "true")
    tq = doc["sizing"]["torque_Nm"]
    for p in (0.5, 0.9, 1.0):
        k = math.ceil(p * len(checked))
        assert tq["least"][f"{round(100 * p)}%"] == (needs[k - 1] if k <= len(needs) else None)
    speeds = sorted(float(r["peak_speed_degps"]) for r in checked if r["feasible_except_speed"] == "true")
    assert doc["sizing"]["speed_degps"]["least"]["50%"] == speeds[math.ceil(0.5 * len(checked)) - 1]
    # and what it means: with the 50 % torque as the limit, that many sets are feasible; 1 % less, one fewer
    tau50 = tq["least"]["50%"]
    for tau in (tau50, 0.99 * tau50):
        expect = sum(n <= tau for n in needs)
        prob = tmp_path / f"p{tau:.6f}.toml"
        prob.write_text(f"[limits]\ntorque_Nm = {tau!r}\nspeed_degps = 360.0\nalpha_min_deg = 45.0\n"
                        "alpha_max_deg = 135.0\nstroke_m = 0.04\ncone_deg = 30.0\n")  # fmt: skip
        code, d2 = _survey(["--catalogue", str(catalogue), "--problem", str(prob), *ARGS, "--workers", "0"],
                           tmp_path / prob.stem)  # fmt: skip
        assert d2["totals"]["feasible"] == expect
    assert sum(n <= tau50 for n in needs) == math.ceil(0.5 * len(checked))


def test_sizing_counts_every_checked_set_and_none_when_no_torque_suffices() -> None:
    rows = [{"set": f"s{i}", "status": "ok", "feasible": i < 3, "feasible_except_torque": True,
             "peak_torque_Nm": float(i + 1), "feasible_except_speed": True, "peak_speed_degps": 10.0 * (i + 1)}
            for i in range(8)]  # fmt: skip
    rows += [{"set": "kin", "status": "ok", "feasible": False, "feasible_except_torque": False,
              "peak_torque_Nm": 0.5, "feasible_except_speed": False},
             {"set": "x", "status": "ok", "feasible": False, "feasible_except_torque": False},
             {"set": "bad", "status": "failed"}]  # fmt: skip
    sz = sizing.motor_sizing(rows, Limits(torque=3.0), 0.1, None)
    t = sz["torque_Nm"]
    assert sz["sets_checked"] == 10 and sz["sets_failed"] == 1 and t["candidates"] == 8
    assert t["least"] == {"50%": 5.0, "90%": None, "100%": None} and t["sets_needed"]["90%"] == 9
    assert "9 of 10 sets needed, 8 feasible" in t["reason"]["90%"]
    assert sizing.share_feasible(t["needs"], 10, [0.0, 5.0, 100.0]).tolist() == [0.0, 0.5, 0.8]
