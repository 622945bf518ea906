"""Fuzz tests of capaman_opt.records: damaged real files and random bytes.

The contract: a reader either returns records with finite samples or raises
InputError with a one-line message naming the file. No other exception
(ValueError from numpy, IndexError, UnicodeDecodeError...) may escape.
"""

from __future__ import annotations

import itertools
import string
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from testdata import RECORDS as SHARED

from capaman_opt.errors import InputError
from capaman_opt.ground_motion.record import Record
from capaman_opt.io.records import read_csv, read_record

AT2_FILES = ["elCentro.AT2", "A-ELC180.AT2", "Oak_2_50_5_FN.AT2", "RSN57_SFERN_ORR021.AT2"]
V2_FILE = "ce89486SampleInput.v2"
V2_CHANNEL_LINES = 3838  # README: channel 1 is lines 1-3838; alone it is a valid, faster file
AT2_HEADER_LINES = {"elCentro.AT2": 4, "A-ELC180.AT2": 4, "Oak_2_50_5_FN.AT2": 7,
                    "RSN57_SFERN_ORR021.AT2": 4}  # fmt: skip
V2_HEADER_LINES = 46  # README: lines 1-45 header, 46 accel descriptor

FUZZ = settings(
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


def _base(name: str) -> bytes:
    data = (SHARED / name).read_bytes()
    if name == V2_FILE:
        data = b"".join(data.splitlines(keepends=True)[:V2_CHANNEL_LINES])
    return data


BASES = {name: _base(name) for name in [*AT2_FILES, V2_FILE]} if SHARED.is_dir() else {}
_counter = itertools.count()


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


def _write(workdir: Path, data: bytes, suffix: str) -> Path:
    p = workdir / f"case{next(_counter)}{suffix}"
    p.write_bytes(data)
    return p


def _check(path: Path, reader=read_record, **kw) -> InputError | list[Record]:
    """Run a reader; assert the contract; return the error or the records."""
    try:
        recs = reader(path, **kw)
    except InputError as exc:
        msg = str(exc)
        assert msg and "\n" not in msg, msg
        assert str(path) in msg, msg
        return exc
    assert recs
    for r in recs:
        assert isinstance(r, Record)
        assert r.n > 0
        assert np.all(np.isfinite(r.accel))
        assert np.isfinite(r.dt) and r.dt > 0
    return recs


@FUZZ
@given(name=st.sampled_from([*AT2_FILES, V2_FILE]), frac=st.floats(0.0, 1.0))
def test_truncated_files(workdir, name, frac):
    data = BASES[name]
    cut = int(frac * len(data))
    _check(_write(workdir, data[:cut], Path(name).suffix))


@FUZZ
@given(
    name=st.sampled_from(AT2_FILES),
    line_frac=st.floats(0.0, 1.0),
    pos=st.integers(0, 10),
    token=st.text(
        alphabet=string.ascii_letters + string.digits + string.punctuation + "éµ∞",
        min_size=1,
        max_size=12,
    ),
)
def test_garbage_token_in_at2_data(workdir, name, line_frac, pos, token):
    lines = BASES[name].splitlines(keepends=True)
    first = AT2_HEADER_LINES[name]
    i = first + int(line_frac * (len(lines) - first - 1))
    body = lines[i].rstrip(b"\r\n")
    toks = body.split()
    toks.insert(min(pos, len(toks)), token.encode())
    lines[i] = b"   ".join(toks) + lines[i][len(body) :]
    result = _check(_write(workdir, b"".join(lines), ".AT2"))
    # An extra token, number or not, can never give a valid record.
    assert isinstance(result, InputError)
    try:
        float(token)
    except ValueError:
        assert f"line {i + 1}:" in str(result), (str(result), i + 1)


@FUZZ
@given(
    line_frac=st.floats(0.0, 1.0),
    field=st.integers(0, 7),
    text=st.text(alphabet=string.printable.strip() + " ", min_size=10, max_size=10),
)
def test_garbage_field_in_v2_data(workdir, line_frac, field, text):
    lines = BASES[V2_FILE].splitlines(keepends=True)
    # accel data lines 47-1309 (README layout; 1263 lines); stay off the short last line
    i = V2_HEADER_LINES + int(line_frac * 1261)
    line = lines[i]
    lines[i] = line[: field * 10] + text.encode() + line[(field + 1) * 10 :]
    result = _check(_write(workdir, b"".join(lines), ".v2"))
    if isinstance(result, InputError):
        assert f"line {i + 1}:" in str(result), (str(result), i + 1)


@FUZZ
@given(
    name=st.sampled_from([*AT2_FILES, V2_FILE]),
    a=st.integers(0, 49),
    b=st.integers(0, 49),
    delete=st.booleans(),
)
def test_swapped_or_deleted_header_lines(workdir, name, a, b, delete):
    lines = BASES[name].splitlines(keepends=True)
    n_head = V2_HEADER_LINES if name == V2_FILE else AT2_HEADER_LINES[name] + 1
    a, b = a % n_head, b % n_head
    if delete:
        del lines[a]
    else:
        lines[a], lines[b] = lines[b], lines[a]
    _check(_write(workdir, b"".join(lines), Path(name).suffix))


@FUZZ
@given(
    name=st.sampled_from([*AT2_FILES, V2_FILE]),
    edits=st.lists(st.tuples(st.floats(0.0, 1.0), st.integers(0, 255)), min_size=1, max_size=6),
)
def test_random_byte_edits(workdir, name, edits):
    data = bytearray(BASES[name])
    for where, byte in edits:
        data[int(where * (len(data) - 1))] = byte
    _check(_write(workdir, bytes(data), Path(name).suffix))


@FUZZ
@given(
    data=st.binary(max_size=3000),
    suffix=st.sampled_from([".AT2", ".v2", ".csv", ".txt", ".bin", ".DT2"]),
    fmt=st.sampled_from([None, "at2", "v2", "csv"]),
)
def test_random_bytes(workdir, data, suffix, fmt):
    _check(_write(workdir, data, suffix), fmt=fmt)


@FUZZ
@given(
    body=st.text(alphabet="t_sacelgxm/^2,0123456789.-+eE \n\r#", max_size=300),
    units=st.sampled_from([None, "g", "m/s2", "gal", "furlong", ""]),
)
def test_random_csv(workdir, body, units):
    _check(_write(workdir, ("t_s,accel_g\n0,0\n" + body).encode(), ".csv"), read_csv, units=units)
    _check(_write(workdir, body.encode(), ".csv"), read_csv, units=units)


@FUZZ
@given(units=st.text(max_size=12), name=st.sampled_from(["A-ELC180.AT2", "elCentro.AT2"]))
def test_random_units_argument(units, name):
    path = SHARED / name
    result = _check(path, units=units)
    if not isinstance(result, InputError):
        assert result[0].units == "g"
