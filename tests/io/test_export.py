"""``io.export.write_csv``: the text of a crank table, value by value.

The reference is written here independently: each value's significant digits are those of
Python's ``repr`` of the float (the shortest digits that read back to the same float64; the
notation, positional or exponent, may differ), each field reads back bit for bit, NaN is
blank only in the columns named for it, anything else non-finite is refused.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest

from capaman_opt.errors import CapamanError
from capaman_opt.io import export


def _digits(text: str) -> str:
    """The significant digits of a decimal's text: no sign, point, exponent, leading or trailing zeros."""
    mantissa = text.lstrip("-").lower().split("e")[0].replace(".", "")
    return mantissa.strip("0") or "0"


def test_csv_text_is_the_shortest_round_trip_of_every_value(tmp_path: Path) -> None:
    rng = np.random.default_rng(7)
    n = 10_000  # more than one formatting block
    t_rec = rng.standard_normal(n) * 1e3
    t_rec[::9] = np.nan  # e.g. the ramp rows of a quake table
    cols = {
        "t_s": np.arange(n) * 1e-3,
        "a": rng.standard_normal(n) * 10.0 ** rng.integers(-20, 20, n),
        "b": np.r_[0.0, -0.0, 1.0, -1.0, 5e-324, 1.7976931348623157e308, 0.1, 1 / 3, rng.random(n - 8)],
        "t_record_s": t_rec,
    }
    path = tmp_path / "t.csv"
    export.write_csv(path, cols, blank_nan=("t_record_s",))
    lines = path.read_text().split("\n")
    assert lines[0] == ",".join(cols) and lines[-1] == "" and len(lines) == n + 2
    back = list(csv.DictReader(path.open()))
    assert len(back) == n
    for k in ("t_s", "a", "b"):
        text = [r[k] for r in back]
        got = np.array([float(v) for v in text])
        assert np.array_equal(got, cols[k]) and np.array_equal(np.signbit(got), np.signbit(cols[k]))  # bit for bit
        assert [_digits(v) for v in text] == [_digits(repr(v)) for v in cols[k].tolist()]  # no digit more than needed
    assert [r["t_record_s"] == "" for r in back] == np.isnan(t_rec).tolist()
    kept = ~np.isnan(t_rec)
    assert np.array_equal(np.array([float(r["t_record_s"]) for r in back if r["t_record_s"]]), t_rec[kept])


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_csv_refuses_a_non_finite_value_outside_the_blank_columns(tmp_path: Path, bad: float) -> None:
    cols = {"t_s": np.array([0.0, 1.0, 2.0]), "x": np.array([1.0, bad, 2.0]), "t_record_s": np.array([np.nan] * 3)}
    with pytest.raises(CapamanError, match=r"column x, row 2"):
        export.write_csv(tmp_path / "t.csv", cols, blank_nan=("t_record_s",))
    assert not (tmp_path / "t.csv").exists()
