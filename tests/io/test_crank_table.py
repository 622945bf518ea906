"""``io.crank_table.read_crank_table``: the one crank-table reader, for playback and the table law."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from capaman_opt.errors import InputError
from capaman_opt.io.crank_table import read_crank_table
from capaman_opt.io.problem_file import loads

HEADER = "t_s,alpha1_deg,alpha2_deg,alpha3_deg"


def _rows(n: int = 5) -> str:
    return "".join(f"{0.1 * i:g},{60 + i},{61 + i},{62 + i}\n" for i in range(n))


def test_columns_torques_and_empty_fields(tmp_path: Path) -> None:
    p = tmp_path / "c.csv"
    rows = "".join(f"{0.1 * i:g},60,61,62,0.1,0.2,0.3,{'' if i == 4 else 0.5 * i}\n" for i in range(5))
    p.write_text(f"# a comment\n{HEADER},tau1_Nm,tau2_Nm,tau3_Nm,t_record_s\n{rows}")
    tab = read_crank_table(p)
    np.testing.assert_array_equal(tab.alpha[0], np.array([60.0, 61.0, 62.0]) * (math.pi / 180))
    assert tab.tau is not None and tab.tau[0, 2] == 0.3
    assert math.isnan(tab.columns["t_record_s"][4]) and tab.source == str(p)


@pytest.mark.parametrize(
    ("text", "line", "words"),
    [
        (f"{HEADER}\n0,60,60,60\n0.1,61,x,60\n0.2,60,60,60\n0.3,60,60,60\n", 3, "expected numbers in column"),
        ("t_s,alpha1_deg,alpha2_deg\n0,60,60\n", 1, "missing column(s) alpha3_deg"),
        (f"{HEADER}\n0,60,60,60\n0.2,60,60,60\n0.1,60,60,60\n0.3,60,60,60\n", 4, "t_s must increase"),
        (f"{HEADER},tau1_Nm\n" + "".join(f"{i},60,60,60,0\n" for i in range(4)), 1, "torque columns tau1_Nm"),
        (f"{HEADER}\n0,60,60,60\n0.1,60,60\n", 3, "expected 4 fields"),
        (f"{HEADER}\n0,60,inf,60\n0.1,60,60,60\n0.2,60,60,60\n0.3,60,60,60\n", 2, "non-finite value"),
    ],
)
def test_errors_carry_file_and_line_as_data(tmp_path: Path, text: str, line: int, words: str) -> None:
    p = tmp_path / "c.csv"
    p.write_text(text)
    with pytest.raises(InputError) as e:
        read_crank_table(p)
    assert e.value.file == str(p) and e.value.line == line
    assert words in e.value.message and str(p) not in e.value.message  # the place is data, not text
    assert str(e.value).startswith(f"{p}:{line}: ")


def test_the_table_law_reads_through_the_same_reader(tmp_path: Path) -> None:
    p = tmp_path / "c.csv"
    p.write_text(f"{HEADER},note_deg\n" + "".join(f"{r.strip()},\n" for r in _rows().splitlines()))
    law = loads(f"[motion]\nlaw = 'table'\nfile = '{p}'\n").motion
    tab = read_crank_table(p)
    np.testing.assert_array_equal(law.sample(tab.t).alpha, tab.alpha)
    with pytest.raises(InputError) as e:  # its errors as the reader gives them
        loads(f"[motion]\nlaw = 'table'\nfile = '{tmp_path / 'none.csv'}'\n")
    assert e.value.file == str(tmp_path / "none.csv") and "no such crank table" in e.value.message
