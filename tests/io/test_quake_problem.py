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
