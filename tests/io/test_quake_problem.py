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


def _fit_section(data: dict) -> Section:
    return Section(Source(None, "[quake.fit]\n"), "quake.fit", data)


@pytest.mark.parametrize("value", [-0.01, 0.0, 0.05, 0.099, 0.0995, 0.1, 0.2])
def test_backoff_rel_has_one_bound_in_the_file_and_in_code(value: float) -> None:
    from capaman_opt.quake.fit import FitSettings

    def verdict(make) -> str | None:
        try:
            make()
        except InputError as e:
            assert e.key == "backoff_rel" and e.table == "quake.fit"
            return e.message
        return None

    in_code = verdict(lambda: FitSettings(backoff_rel=value))
    in_file = verdict(lambda: fit_settings(_fit_section({"backoff_rel": value})))
    assert in_code == in_file  # the same range and the same words either way
    assert (in_code is None) == (0 <= value < 0.1)
    if in_code is not None:
        assert "0 <= backoff_rel < 0.1" in in_code


@pytest.mark.parametrize("where", ["file", "code"])
def test_fit_ipopt_refuses_a_boolean_where_a_number_is_expected(where: str) -> None:
    from capaman_opt.quake.fit import FitSettings

    with pytest.raises(InputError) as e:
        if where == "file":
            fit_settings(_fit_section({"ipopt": {"mu_init": True}}))
        else:
            FitSettings(ipopt={"mu_init": True})
    assert (e.value.table, e.value.key) == ("quake.fit", "ipopt")
    assert fit_settings(_fit_section({"ipopt": {"mu_init": 0.1, "linear_solver": "mumps"}})).ipopt == {
        "mu_init": 0.1, "linear_solver": "mumps"
    }  # fmt: skip


def test_solver_ipopt_refuses_a_boolean_with_its_line(tmp_path) -> None:
    from capaman_opt.io import timing_problem

    p = loads('[path]\nwaypoints_deg = [[60, 60, 60], [90, 90, 90]]\n[objective]\nkind = "min_time"\n'
              "[solver.ipopt]\nmu_init = true\n")  # fmt: skip
    with pytest.raises(InputError) as e:
        timing_problem.from_problem(p)
    assert e.value.key == "ipopt" and e.value.table == "solver" and "number or string" in e.value.message
