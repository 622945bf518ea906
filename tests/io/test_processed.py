"""The disk cache of processed records (``io.processed``): the same motion as processing again, found
again only for the same samples, axes, settings and window; a broken entry is processed again."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from testdata import RECORDS, private_cache

from capaman_opt.io import processed
from capaman_opt.io.records import read_record
from capaman_opt.quake import ground


@pytest.fixture
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """A private cache folder, and a count of the real processing runs."""
    return private_cache(monkeypatch, tmp_path, ground, "prepare")


REAL_PREPARE = ground.prepare
REC = RECORDS / "RSN6_IMPVALL.I_I-ELC180.AT2"
SETTINGS = {"bandpass_hz": [0.1, 25.0]}


def _same(a: ground.RecordMotion, b: ground.RecordMotion) -> None:
    for name in ("t", "accel", "vel", "disp"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert a.components == b.components and a.settings == b.settings and a.losses == b.losses


def test_the_second_run_reads_what_the_first_processed(cache: list[int]) -> None:
    recs = read_record(REC)
    first = processed.prepare(recs, ["x"], SETTINGS, (0.0, 20.0))
    again = processed.prepare(read_record(REC), ["x"], SETTINGS, (0.0, 20.0))
    assert len(cache) == 1
    _same(first, again)
    _same(again, REAL_PREPARE(recs, ["x"], SETTINGS, (0.0, 20.0)))  # what processing gives, run directly


def test_any_change_of_input_processes_again(cache: list[int]) -> None:
    recs = read_record(REC)
    processed.prepare(recs, ["x"], SETTINGS, (0.0, 20.0))
    processed.prepare(recs, ["x"], {"bandpass_hz": [0.2, 25.0]}, (0.0, 20.0))
    processed.prepare(recs, ["x"], SETTINGS, (0.0, 21.0))
    processed.prepare(recs, ["y"], SETTINGS, (0.0, 20.0))
    other = read_record(RECORDS / "RSN6_IMPVALL.I_I-ELC270.AT2")
    processed.prepare(other, ["x"], SETTINGS, (0.0, 20.0))
    assert len(cache) == 5


def test_a_broken_entry_is_processed_again(cache: list[int], tmp_path: Path) -> None:
    recs = read_record(REC)
    first = processed.prepare(recs, ["x"], SETTINGS, None)
    (entry,) = (tmp_path / "processed").glob("*.pkl")
    entry.write_bytes(entry.read_bytes()[:100])  # truncated, as by a crash of another process
    again = processed.prepare(recs, ["x"], SETTINGS, None)
    assert len(cache) == 2
    _same(first, again)


def test_with_the_cache_off_nothing_is_written(cache: list[int], tmp_path: Path,
                                               monkeypatch: pytest.MonkeyPatch) -> None:  # fmt: skip
    monkeypatch.chdir(tmp_path)  # nothing may land in the working folder either
    monkeypatch.setenv("CAPAMAN_OPT_CACHE", "off")
    recs = read_record(REC)
    processed.prepare(recs, ["x"], SETTINGS, None)
    processed.prepare(recs, ["x"], SETTINGS, None)
    assert len(cache) == 2 and not list(tmp_path.iterdir())
