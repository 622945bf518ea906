"""PEER's _SearchResults.csv read by section titles and trimmed column names.

References: the shared download's report itself (its six metadata rows, typed by hand here) and
the files beside it; a report with its sections reordered and extra blank columns reads the same.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from testdata import ROOT

from capaman_opt.errors import InputError
from capaman_opt.io.peer_search import read_search_results

REPORT = ROOT / "tests" / "data" / "peer_download" / "_SearchResults.csv"


def test_the_shared_report_gives_every_set_with_its_files_and_metadata() -> None:
    entries = {e.rsn: e for e in read_search_results(REPORT)}
    assert sorted(entries) == [1, 4, 40, 43, 48, 98]
    e = entries[1]
    assert e.files == ("RSN1_HELENA.A_A-HMC180.AT2", "RSN1_HELENA.A_A-HMC270.AT2", "RSN1_HELENA.A_A-HMCDWN.AT2")
    assert e.meta["earthquake"] == "Helena_ Montana-01" and e.meta["year"] == 1935
    assert e.meta["station"] == "Carroll College" and e.meta["magnitude"] == 6.0
    assert e.meta["mechanism"] == "strike slip" and e.meta["rjb_km"] == 2.07 and e.meta["rrup_km"] == 2.86
    assert e.meta["vs30_mps"] == 593.35 and e.meta["peer_d5_95_s"] == 2.5 and e.meta["peer_arias_mps"] == 0.1
    assert e.meta["peer_scale_factor"] == 1.0 and e.missing == ()
    assert entries[43].missing == ("vertical",) and len(entries[43].files) == 2
    assert entries[40].meta["station"] == "San Onofre - So Cal Edison"
    for e in entries.values():  # every file it names is beside it
        assert all((REPORT.parent / f).is_file() for f in e.files)


def test_sections_are_found_by_title_not_by_line(tmp_path: Path) -> None:
    text = REPORT.read_text()
    moved = "\n\n -- Some other section --\na, b\n1, 2\n\n\n" + text  # lines shifted
    (tmp_path / "r.csv").write_text(moved)
    assert [e.rsn for e in read_search_results(tmp_path / "r.csv")] == [e.rsn for e in read_search_results(REPORT)]


def test_a_file_that_is_not_a_report_is_named(tmp_path: Path) -> None:
    (tmp_path / "x.csv").write_text("t_s,a\n0,1\n")
    with pytest.raises(InputError, match="Summary of Metadata") as e:
        read_search_results(tmp_path / "x.csv")
    assert e.value.file == str(tmp_path / "x.csv")
