"""Same answer every time: a survey's table does not depend on the order of its files, the number of
workers or a resumption, and every row is ``quake check``'s answer for its set (the home pose's own
history test is tests/quake/test_home_history.py).

The surveys run over every record set of ``tests/data/records`` and ``tests/data/peer_download``
(13 sets: one, two and three components, one set that cannot be mapped), with both scale
searches, on the first 8 s of each record (``--record-window``) so that the five surveys and
the thirteen checks take about a minute and a half on two shared cores. The disk caches are on,
in a folder private to this module, so that what one run leaves there meets the next.
"""

from __future__ import annotations

import json
import random
from pathlib import Path

import pytest
from testdata import RECORDS, ROOT

from capaman_opt.cli import main
from capaman_opt.io import catalogue as cat

PEER = ROOT / "tests" / "data" / "peer_download"
OPTIONS = ["--length-scale", "0.05", "--record-window", "0,8"]


def _files() -> list[str]:
    """Every record file of the two test folders (the DT2 companions stay beside their AT2)."""
    found = [*RECORDS.glob("*.AT2"), *RECORDS.glob("*.v2"), *PEER.glob("*.AT2")]
    return sorted(str(p) for p in found)


def _orders() -> dict[str, list[str]]:
    files = _files()
    shuffled = list(files)
    random.Random(18).shuffle(shuffled)
    return {"sorted": files, "reversed": files[::-1], "shuffled": shuffled}


@pytest.fixture(scope="module")
def surveys(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """survey.csv of five runs: three file orders, 0, 1 and 2 workers, and a resumed run."""
    base = tmp_path_factory.mktemp("same_answer")
    orders = _orders()
    runs = {"sorted_w0": ("sorted", "0"), "reversed_w1": ("reversed", "1"), "shuffled_w2": ("shuffled", "2"),
            "sorted_w2": ("sorted", "2")}  # fmt: skip
    out: dict[str, Path] = {}
    # the disk caches are on, in the session's private folder (the workers inherit it)
    for name, (order, workers) in runs.items():
        d = base / name
        assert main(["quake", "survey", *orders[order], *OPTIONS, "--workers", workers, "--out", str(d)]) == 0
        out[name] = d
    # a run killed part way: half of its rows were saved; the same command computes the rest
    d = base / "resumed"
    assert main(["quake", "survey", *orders["reversed"], *OPTIONS, "--workers", "0", "--out", str(d)]) == 0
    kept = sorted((d / "rows").glob("*.json"))
    for f in kept[::2]:
        f.unlink()
    (d / "survey.csv").unlink()
    assert main(["quake", "survey", *orders["shuffled"], *OPTIONS, "--workers", "2", "--out", str(d)]) == 0
    doc = json.loads((d / "survey.json").read_text())
    assert 0 < doc["totals"]["reused"] < doc["totals"]["sets"]
    out["resumed"] = d
    # every set checked alone, in this process (whatever it did before)
    for r in cat.read_survey_csv(out["sorted_w0"] / "survey.csv"):
        files = r["record"].split(";")
        code = main(["quake", "check", *files, *OPTIONS, "--out", str(base / "check" / r["set"])])
        out[f"check:{r['set']}"] = base / "check" / r["set"]
        assert code in (0, 2, 3)
    return out


def test_survey_csv_is_byte_identical_across_orders_workers_and_resumption(surveys: dict[str, Path]) -> None:
    texts = {k: (d / "survey.csv").read_bytes() for k, d in surveys.items() if not k.startswith("check:")}
    ref = texts["sorted_w0"]
    rows = cat.read_survey_csv(surveys["sorted_w0"] / "survey.csv")
    assert len(rows) == 13 and all(r["status"] == "ok" for r in rows)
    firsts = [r["record"].split(";")[0] for r in rows]
    assert firsts == sorted(firsts)  # sets in the order of their files' paths, whatever order they came in
    for k, t in texts.items():
        assert t == ref, f"{k}: survey.csv differs from sorted_w0's"


def _cell(v: object) -> str:
    """A value as survey.csv writes it: shortest round-trip decimals, true/false, empty for none."""
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    return repr(float(v)) if isinstance(v, float) else str(v)


def test_every_row_is_the_single_check_of_its_set(surveys: dict[str, Path]) -> None:
    rows = cat.read_survey_csv(surveys["sorted_w0"] / "survey.csv")
    doc = json.loads((surveys["sorted_w0"] / "survey.json").read_text())
    details = {r["set"]: r["details"] for r in doc["rows"]}
    compared = 0
    for row in rows:
        d = surveys[f"check:{row['set']}"]
        if row["status"] != "ok":
            assert not (d / "report.json").exists(), row["set"]  # the check refused the same input
            continue
        rep = json.loads((d / "report.json").read_text())
        lim = rep["limits"]
        want = {
            "feasible": rep["feasible"],
            "max_length_scale": rep["max_length_scale"],
            "min_time_scale": rep["min_time_scale"],
            "length_scale": rep["similitude"]["length_scale"],
            "time_scale": rep["similitude"]["time_scale"],
            "pga_mps2": max(p["accel_mps2"] for p in rep["processing"]["record_peaks"].values()),
            "pgd_m": max(p["disp_m"] for p in rep["processing"]["record_peaks"].values()),
        }
        if not rep["unreachable"]:
            want.update(peak_torque_Nm=lim["torque"]["peak"], peak_speed_degps=lim["speed"]["peak"],
                        peak_stroke_m=lim["stroke"]["peak"])  # fmt: skip
        for k, v in want.items():
            assert row[k] == _cell(v), f"{row['set']} {k}: survey {row[k]}, check {_cell(v)}"
        assert details[row["set"]]["home_alpha_deg"] == rep["home"]["alpha_deg"], row["set"]
        compared += 1
    assert compared == 13
