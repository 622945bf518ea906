"""The quake problem-file reader: errors carry file, line, table and key as fields."""

from __future__ import annotations

import pytest

from capaman_opt.errors import InputError
from capaman_opt.io.problem_file import Section, Source, loads
from capaman_opt.io.quake_problem import fit_settings, processing_settings


def test_processing_error_is_placed_in_the_file() -> None:
    text = 'name = "p"\n[processing]\ntaper_fraction = 0.7\n'
    with pytest.raises(InputError) as err:
        processing_settings(loads(text))
    e = err.value
    assert (e.table, e.key, e.line) == ("processing", "taper_fraction", 3)
    assert "must be a number 0..0.5" in str(e)


def test_fit_cross_field_error_names_its_key() -> None:
    src = Source(None, "[quake.fit]\nwindow_s = 2.0\noverlap_s = 2.0\n")
    with pytest.raises(InputError) as err:
        fit_settings(Section(src, "quake.fit", {"window_s": 2.0, "overlap_s": 2.0}))
    assert (err.value.table, err.value.key, err.value.line) == ("quake.fit", "overlap_s", 3)


def test_a_bad_axis_names_its_file_line_or_flag(tmp_path) -> None:
    from testdata import RECORDS

    from capaman_opt.errors import InputError
    from capaman_opt.io import quake_problem

    rec = RECORDS / "RSN6_IMPVALL.I_I-ELC180.AT2"
    p = tmp_path / "p.toml"
    p.write_text(f'name = "p"\n[quake]\nrecords = ["{rec}"]\naxes = "w"\n')
    with pytest.raises(InputError) as e:
        quake_problem.read(quake_problem.Options(records=[], problem=str(p)))
    assert (e.value.file, e.value.line, e.value.table, e.value.key) == (str(p), 4, "quake", "axes")
    assert "unknown axis 'w'" in str(e.value)
    with pytest.raises(InputError) as e:
        quake_problem.read(quake_problem.Options(records=[str(rec)], axes="x,y"))
    assert e.value.key == "--axes" and "2 axes given but the records have 1 component" in str(e.value)


def test_a_displacement_file_is_refused_in_the_users_words() -> None:
    from testdata import RECORDS

    from capaman_opt.errors import InputError
    from capaman_opt.io.records import read_record

    with pytest.raises(InputError) as e:
        read_record(RECORDS / "RSN6_IMPVALL.I_I-ELC180.DT2")
    msg = str(e.value)
    assert "displacement" in msg and ".AT2" in msg and "read_peer_series" not in msg


def test_a_missing_record_of_the_problem_file_names_its_line(tmp_path) -> None:
    from capaman_opt.io import quake_problem

    p = tmp_path / "p.toml"
    p.write_text('name = "p"\n[quake]\n\nrecords = ["nothere.AT2"]\n')
    with pytest.raises(InputError) as e:
        quake_problem.read(quake_problem.Options(records=[], problem=str(p)))
    assert (e.value.file, e.value.line, e.value.table, e.value.key) == (str(p), 4, "quake", "records")
    assert str(tmp_path / "nothere.AT2") in str(e.value) and "file not found" in str(e.value)
