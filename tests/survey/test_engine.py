"""The survey engine's one error contract (``survey.run_survey``, ``survey.encoded_row``).

The same rows and the same exceptions reach the user whether the tasks ran in this process
(``workers=0``) or in worker processes: a task that kills its worker gives a ``killed`` row, a
row that cannot be pickled the same ``failed`` row anywhere, and a failure of the parent (its
row callback, an interrupt) reaches the caller as it is, with the cluster closed and no survey
file written beside an older one. The tasks are tiny fakes (module-level, so picklable).
"""

from __future__ import annotations

import os
import sys
import threading
from pathlib import Path

import cloudpickle
import pytest
from testdata import RECORDS

from capaman_opt.cli import main
from capaman_opt.io import catalogue as cat
from capaman_opt.survey import engine as sv
from capaman_opt.survey import task as survey_task
from capaman_opt.survey.sets import Component, RecordSet, RunSpec, base_row

# the worker processes cannot import this file: its tasks travel by value
cloudpickle.register_pickle_by_value(sys.modules[__name__])

COMP = (Component("/nonexistent", "x"),)


def _sets(*ids: str) -> list[RecordSet]:
    return [RecordSet(i, COMP) for i in ids]


def _ok(rset: RecordSet) -> dict:
    return {**base_row(rset, "ok"), "elapsed_s": 0.0, "worker": "w"}


def _crash_task(spec: RunSpec, rset: RecordSet) -> dict:
    if rset.id == "crash":
        os._exit(1)  # the worker process dies, as under the OOM killer
    return _ok(rset)


def _unpicklable_task(spec: RunSpec, rset: RecordSet) -> dict:
    row = _ok(rset)
    if rset.id == "lock":
        row["details"] = threading.Lock()  # no plain data: no cluster can hand it back
    return row


def _raising_task(spec: RunSpec, rset: RecordSet) -> dict:
    raise ValueError(f"no answer for {rset.id}")


def _survey(workers: int, task, ids: tuple[str, ...]) -> dict[int, dict]:
    rows: dict[int, dict] = {}
    with sv.dask_client(workers) as client:
        n = sv.run_survey(client, RunSpec(key="k"), _sets(*ids), list(range(len(ids))), rows.__setitem__,
                          task=task)  # fmt: skip
    assert n == len(ids)
    return rows


def test_a_set_that_kills_its_workers_becomes_a_killed_row_and_the_others_complete() -> None:
    rows = _survey(2, _crash_task, ("a", "crash", "b"))
    assert rows[0]["status"] == rows[2]["status"] == "ok"
    assert rows[1]["status"] == "killed" and "killed two workers" in rows[1]["error"]


def test_an_unpicklable_row_or_a_raising_task_gives_the_same_failed_row_on_any_cluster() -> None:
    here = _survey(0, _unpicklable_task, ("a", "lock"))
    there = _survey(1, _unpicklable_task, ("a", "lock"))
    assert here == there
    assert here[0]["status"] == "ok"
    assert here[1]["status"] == "failed" and here[1]["error_kind"] == "exception"
    assert "cannot be serialised" in here[1]["error"] and "lock" in here[1]["error"]
    raised = _survey(0, _raising_task, ("a",))
    assert raised[0]["status"] == "failed" and raised[0]["error"] == "task failed: ValueError: no answer for a"


class Stop(Exception):
    """The parent's own failure (e.g. its disk, while saving a row)."""


@pytest.mark.parametrize("error", [Stop("the row store is gone"), KeyboardInterrupt()])
def test_a_failing_parent_raises_its_exception_and_closes_the_cluster(error: BaseException) -> None:
    def on_row(i: int, row: dict) -> None:
        raise error

    with pytest.raises(type(error)):  # the client's exit is part of what is tested
        with sv.dask_client(0) as client:
            try:
                sv.run_survey(client, RunSpec(key="k"), _sets("a", "b", "c"), [0, 1, 2], on_row, task=_crash_task)
            finally:
                seen = client
    assert seen.status == "closed"


def _fake_set(spec: RunSpec, rset: RecordSet) -> dict:
    return {**_ok(rset), "feasible": True, "length_scale": 0.05, "time_scale": 0.2236}


def test_an_interrupted_survey_writes_no_survey_file_beside_an_older_one(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture
) -> None:
    out = tmp_path / "sv"
    args = ["quake", "survey", str(RECORDS / "elCentro.AT2"), str(RECORDS / "A-ELC180.AT2"), "--group", "file",
            "--no-search", "--workers", "0", "--out", str(out)]  # fmt: skip
    monkeypatch.setattr(survey_task, "run_set", _fake_set)  # the default task, looked up at each survey
    assert main([*args, "--length-scale", "0.05"]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    assert {"survey.csv", "survey.json", "survey_scale.png"} <= set(before)
    saved: list[str] = []
    real = cat.RowStore.save

    def save_then_interrupt(self, key: str, run: str, row: dict) -> None:
        real(self, key, run, row)
        saved.append(key)
        raise KeyboardInterrupt  # Ctrl-C while the next set runs

    monkeypatch.setattr(cat.RowStore, "save", save_then_interrupt)
    assert main([*args, "--length-scale", "0.04"]) == 130  # other arguments: no row reused
    assert len(saved) == 1 and "interrupted" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before
    assert (out / "rows" / f"{saved[0]}.json").is_file()  # the resume store keeps the finished row
