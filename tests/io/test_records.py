"""Tests of capaman_opt.records against the real records in tests/data/records.

Every reference number here (NPTS, DT, peaks, peak indices or times, first and
last values, line counts) is copied from tests/data/records/SOURCE_README.md (the shared folder's README),
which was checked independently of this package.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from testdata import RECORDS as SHARED

from capaman_opt.errors import InputError
from capaman_opt.io.records import (
    G0,
    UNITS,
    Record,
    read_at2,
    read_csv,
    read_peer_series,
    read_record,
    read_v2,
    read_v2_series,
)

V2 = "ce89486SampleInput.v2"

# file, NPTS, DT, peak (g), peak index, first (g), last (g), component -- from the README
AT2_REFERENCE = [
    ("elCentro.AT2", 1559, 0.02, -0.31882, 101, 0.00630, 0.00000, "NS"),
    ("A-ELC180.AT2", 4000, 0.01, 0.1300691, 859, 0.1181069e-02, 0.3967445e-03, "180"),
    ("ROC-NS.AT2", 8192, 0.00244, -0.02953755, 3471, -0.1834454e-05, 0.9253106e-04, "NS"),
    ("RSN57_SFERN_ORR021.AT2", 6181, 0.01, 0.3204794, 262, -0.2992705e-02, 0.1242037e-03, "21"),
    ("Oak_2_50_5_FN.AT2", 7997, 0.005, -0.909937, 1030, 0.008941, 0.000898, "FN"),
]

# NGA-West2 El Centro files: the README gives NPTS and DT (and, in the elCentro.AT2
# notes, the 180 peak -0.2808 g to 4 decimals).
RSN6_REFERENCE = [
    ("RSN6_IMPVALL.I_I-ELC180.AT2", 5372, "180"),
    ("RSN6_IMPVALL.I_I-ELC270.AT2", 5346, "270"),
    ("RSN6_IMPVALL.I_I-ELC-UP.AT2", 5378, "UP"),
]
DT2_REFERENCE = [("RSN6_IMPVALL.I_I-ELC180.DT2", 5372), ("RSN6_IMPVALL.I_I-ELC-UP.DT2", 5378)]

# V2, per channel: component, first accel (cm/s2), accel peak (cm/s2) and its time (s),
# velocity peak (cm/s) and time, displacement peak (cm) and time -- from the README.
V2_REFERENCE = [
    ("180 Deg", -0.00067, -388.16556, 35.020, 34.73521, 34.810, 8.2282276, 36.020),
    ("90 Deg", 0.00128, -261.8049, 35.950, 15.740222, 34.940, -3.069339, 42.590),
    ("Up", -0.00062, -108.85222, 32.820, 3.583081, 38.060, -0.9487172, 52.850),
]


def _lines(name: str) -> list[bytes]:
    return (SHARED / name).read_bytes().splitlines(keepends=True)


def _write(tmp_path: Path, name: str, lines: list[bytes] | bytes) -> Path:
    p = tmp_path / name
    p.write_bytes(lines if isinstance(lines, bytes) else b"".join(lines))
    return p


def _replace_token(line: bytes, index: int, new: bytes) -> bytes:
    """Replace the index-th blank-separated token of a line, keeping its line end."""
    body = line.rstrip(b"\r\n")
    end = line[len(body) :]
    toks = body.split()
    toks[index] = new
    return b"  ".join(toks) + end


# --------------------------------------------------------------------------- real files


@pytest.mark.parametrize(("name", "npts", "dt", "peak", "peak_index", "first", "last", "component"), AT2_REFERENCE)
def test_at2_against_readme(name, npts, dt, peak, peak_index, first, last, component):
    rec = read_at2(SHARED / name)
    assert rec.n == npts
    assert rec.accel.shape == (npts,)
    assert rec.accel.dtype == np.float64
    assert rec.dt == pytest.approx(dt, rel=1e-12)
    assert rec.duration == pytest.approx(npts * dt, rel=1e-12)
    assert rec.units == "g"
    assert rec.component == component
    assert rec.peak_index == peak_index
    # Back to g for the comparison with the printed values.
    assert rec.peak / G0 == pytest.approx(peak, rel=1e-12, abs=1e-15)
    assert rec.accel[0] / G0 == pytest.approx(first, rel=1e-12, abs=1e-15)
    assert rec.accel[-1] / G0 == pytest.approx(last, rel=1e-12, abs=1e-15)
    assert np.all(np.isfinite(rec.accel))
    assert rec.source == str(SHARED / name)


def test_at2_headers_and_descriptions():
    rec = read_at2(SHARED / "Oak_2_50_5_FN.AT2")
    assert len(rec.header) == 7  # numbers-first card on line 7
    assert rec.header[-1].strip() == "7997 0.0050 NPTS, DT"
    assert "Scale factor = 2.4072" in rec.description
    rec = read_at2(SHARED / "RSN57_SFERN_ORR021.AT2")
    assert len(rec.header) == 4
    assert rec.description == "San Fernando, 2/9/1971, Castaic - Old Ridge Route, 21"
    assert not any("\r" in line for line in rec.header)  # CRLF stripped
    rec = read_at2(SHARED / "elCentro.AT2")
    assert rec.header[2] == "The units are (g)"
    assert "El Centro 1940" in rec.description


@pytest.mark.parametrize(("name", "npts", "component"), RSN6_REFERENCE)
def test_rsn6_at2(name, npts, component):
    (rec,) = read_record(SHARED / name)
    assert rec.n == npts
    assert rec.dt == pytest.approx(0.01, rel=1e-12)
    assert rec.units == "g"
    assert rec.component == component


def test_rsn6_180_peak_matches_readme_note():
    rec = read_at2(SHARED / "RSN6_IMPVALL.I_I-ELC180.AT2")
    assert rec.peak / G0 == pytest.approx(-0.2808, abs=5e-5)


@pytest.mark.parametrize(("name", "npts"), DT2_REFERENCE)
def test_dt2_displacement(name, npts):
    disp, dt, units = read_peer_series(SHARED / name)
    assert units == "cm"
    assert disp.shape == (npts,)
    assert dt == pytest.approx(0.01, rel=1e-12)
    assert np.all(np.isfinite(disp))
    # Same component's AT2 has the same length: a consistency check of the pair.
    at2 = read_at2(SHARED / name.replace(".DT2", ".AT2"))
    assert at2.n == disp.size


def test_dt2_is_not_acceleration():
    # in the user's words (issue 9): what the file is and what to give instead, no internal function name
    with pytest.raises(InputError, match=r"line 3: .*displacement.*give its \.AT2 instead"):
        read_at2(SHARED / "RSN6_IMPVALL.I_I-ELC180.DT2")
    with pytest.raises(InputError, match="displacement"):
        read_record(SHARED / "RSN6_IMPVALL.I_I-ELC180.DT2")


def test_peer_series_on_at2_is_si():
    acc, dt, units = read_peer_series(SHARED / "A-ELC180.AT2")
    assert units == "g"
    assert dt == pytest.approx(0.01)
    assert acc[859] / G0 == pytest.approx(0.1300691, rel=1e-12)


def test_v2_accel_channels():
    recs = read_v2(SHARED / V2)
    assert len(recs) == 3
    for rec, (comp, first, peak, t_peak, *_rest) in zip(recs, V2_REFERENCE, strict=True):
        assert rec.component == comp
        assert rec.units == "cm/s^2"
        assert rec.n == 10100
        assert rec.dt == pytest.approx(0.010, rel=1e-12)
        assert rec.duration == pytest.approx(101.00, rel=1e-12)
        assert rec.peak / 0.01 == pytest.approx(peak, rel=1e-12)
        assert rec.peak_index * rec.dt == pytest.approx(t_peak, abs=1e-9)
        assert rec.accel[0] / 0.01 == pytest.approx(first, rel=1e-12)
        assert "Fortuna - 701 S. Fortuna Blvd." in rec.description
        assert len(rec.header) == 45  # lines 1-45 precede the accel descriptor on line 46


def test_v2_velocity_and_displacement():
    series = read_v2_series(SHARED / V2)
    assert len(series) == 3
    for s, (comp, _first, peak, t_peak, vpk, t_v, dpk, t_d) in zip(series, V2_REFERENCE, strict=True):
        assert s["component"] == comp
        assert s["dt"] == pytest.approx(0.010, rel=1e-12)
        for key, ref, t_ref in (("accel", peak, t_peak), ("vel", vpk, t_v), ("disp", dpk, t_d)):
            a = s[key]
            assert a.shape == (10100,)
            i = int(np.argmax(np.abs(a)))
            assert a[i] / 0.01 == pytest.approx(ref, rel=1e-12), key  # cm units -> SI factor 0.01
            assert i * s["dt"] == pytest.approx(t_ref, abs=1e-9), key


def test_read_record_dispatch_counts():
    for name, *_ in AT2_REFERENCE:
        assert len(read_record(SHARED / name)) == 1
    assert [r.component for r in read_record(SHARED / V2)] == ["180 Deg", "90 Deg", "Up"]


@pytest.mark.parametrize("suffix", [".acc", ".txt", ".dat"])
def test_at2_content_under_other_names(tmp_path, suffix):
    p = _write(tmp_path, "rec" + suffix, (SHARED / "A-ELC180.AT2").read_bytes())
    (rec,) = read_record(p)
    assert rec.n == 4000 and rec.peak_index == 859


def test_fmt_forces_and_validates(tmp_path):
    p = _write(tmp_path, "v2copy.bin", (SHARED / V2).read_bytes())
    assert len(read_record(p, fmt="v2")) == 3
    with pytest.raises(InputError, match="no NPTS/DT card"):
        read_record(p, fmt="at2")
    with pytest.raises(InputError, match="unknown format 'at3'.*did you mean 'at2'"):
        read_record(SHARED / "elCentro.AT2", fmt="at3")


# --------------------------------------------------------------------------- units


def test_units_table():
    assert UNITS["g"] == G0 == 9.80665
    assert UNITS["cm/s^2"] == 0.01 and UNITS["m/s^2"] == 1.0
    for alias in ("cm/s2", "cm/sec2", "cm/sec/sec", "gal", "cmps2"):
        assert UNITS[alias] == 0.01
    for alias in ("m/s2", "mps2"):
        assert UNITS[alias] == 1.0


def test_units_argument_when_header_has_none(tmp_path):
    lines = _lines("A-ELC180.AT2")
    lines[2] = b"ACCELERATION TIME HISTORY. FILTER POINTS: HP=0.2 Hz LP=12.5 Hz\n"
    p = _write(tmp_path, "nounits.AT2", lines)
    with pytest.raises(InputError, match="no units found.*pass units="):
        read_at2(p)
    rec = read_at2(p, units="g")
    assert rec.peak / G0 == pytest.approx(0.1300691, rel=1e-12)
    rec = read_at2(p, units="gal")  # same numbers read as cm/s^2
    assert rec.units == "cm/s^2"
    assert rec.peak == pytest.approx(0.1300691 * 0.01, rel=1e-12)


def test_units_conflict_and_unknown(tmp_path):
    with pytest.raises(InputError, match=r"line 3: .*units 'g' but units='m/s\^2'"):
        read_at2(SHARED / "A-ELC180.AT2", units="m/s^2")
    assert read_at2(SHARED / "A-ELC180.AT2", units="G").units == "g"  # agreeing is fine
    with pytest.raises(InputError, match="unknown acceleration unit 'furlong'"):
        read_at2(SHARED / "A-ELC180.AT2", units="furlong")
    lines = _lines("A-ELC180.AT2")
    lines[2] = b"ACCELERATION TIME HISTORY IN UNITS OF FURLONGS\n"
    with pytest.raises(InputError, match="line 3: header names units 'FURLONGS'"):
        read_at2(_write(tmp_path, "furlong.AT2", lines))


# --------------------------------------------------------------------------- CSV


def _csv(tmp_path: Path, text: str, name: str = "rec.csv") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_csv_unit_in_column_name(tmp_path):
    p = _csv(tmp_path, "# shake table run 3\nt_s,accel_g\n0.00,0.1\n0.01,-0.2\n0.02,0.05\n")
    (rec,) = read_csv(p)
    assert rec.component == "accel_g" and rec.units == "g"
    assert rec.dt == pytest.approx(0.01)
    np.testing.assert_allclose(rec.accel, [0.1 * G0, -0.2 * G0, 0.05 * G0], rtol=1e-15)
    assert rec.peak_index == 1 and rec.peak == pytest.approx(-0.2 * G0)
    assert rec.description == "shake table run 3"
    assert rec.header[-1] == "t_s,accel_g"


def test_csv_several_columns_and_spellings(tmp_path):
    p = _csv(tmp_path, "t_s,a_x_mps2,acc_cmps2,H1_m/s^2\r\n0,1,100,2\r\n0.005,3,-50,4\r\n")
    recs = read_record(p)
    assert [r.component for r in recs] == ["a_x_mps2", "acc_cmps2", "H1_m/s^2"]
    assert [r.units for r in recs] == ["m/s^2", "cm/s^2", "m/s^2"]
    np.testing.assert_allclose(recs[1].accel, [1.0, -0.5])
    assert all(r.dt == pytest.approx(0.005) for r in recs)


def test_csv_units_argument(tmp_path):
    p = _csv(tmp_path, "t_s,ax\n0,1\n0.1,2\n0.2,3\n")
    with pytest.raises(InputError, match="line 1: column 'ax' has no unit"):
        read_csv(p)
    (rec,) = read_csv(p, units="cm/s2")
    assert rec.units == "cm/s^2"
    np.testing.assert_allclose(rec.accel, [0.01, 0.02, 0.03])


def test_csv_bad_units(tmp_path):
    p = _csv(tmp_path, "t_s,accel_g\n0,1\n0.1,2\n")
    with pytest.raises(InputError, match="unknown acceleration unit 'furlong'"):
        read_csv(p, units="furlong")
    with pytest.raises(InputError, match="file gives units 'g' but units='m/s\\^2'"):
        read_csv(p, units="m/s^2")
    p2 = _csv(tmp_path, "t_s,disp_cm\n0,1\n0.1,2\n", "disp.csv")
    with pytest.raises(InputError, match="line 1: column 'disp_cm' is in displacement units"):
        read_csv(p2)


def test_csv_non_uniform_time(tmp_path):
    p = _csv(tmp_path, "t_s,accel_g\n0.00,1\n0.01,2\n0.02,3\n0.04,4\n0.05,5\n")
    with pytest.raises(InputError, match=r"rec\.csv, line 5: step 0\.02 -> 0\.04 s .*uniform"):
        read_csv(p)
    p = _csv(tmp_path, "t_s,accel_g\n0.00,1\n0.01,2\n0.01,3\n", "back.csv")
    with pytest.raises(InputError, match="line 4: t_s is not increasing"):
        read_csv(p)


def test_csv_rounded_times_are_uniform(tmp_path):
    # dt = 1/300 s printed to 5 decimals: rounding, not a gap.
    rows = "".join(f"{k / 300:.5f},{k}\n" for k in range(50))
    (rec,) = read_csv(_csv(tmp_path, "t_s,accel_g\n" + rows))
    assert rec.dt == pytest.approx(1 / 300, rel=1e-5)


def test_csv_exponent_times_are_uniform(tmp_path):
    rows = "".join(f"{k * 0.01:.6e},{k}\n" for k in range(2000))  # 7 significant digits
    (rec,) = read_csv(_csv(tmp_path, "t_s,accel_mps2\n" + rows))
    assert rec.n == 2000 and rec.dt == pytest.approx(0.01, rel=1e-9)


@pytest.mark.parametrize(
    "body",
    [
        "".join(f"{k * 0.005:.3f},{float(np.sin(k)) * 0.3!r},{-k * 1e-3:.6e}\n" for k in range(3000)),  # plain: in bulk
        "# a comment\n" + "".join(f"{k * 0.01:.2f}, {k}\n" + ("\n# mid\n" if k == 5 else "") for k in range(20)),
        "".join(f"{k * 0.01:.2f},{k}.5d-2\n" for k in range(20)),  # Fortran exponents: row by row
        "".join(f'{k * 0.01:.2f},"{k}"\n' for k in range(20)),  # quoted: row by row
    ],
)
def test_csv_in_bulk_reads_what_row_by_row_reads(tmp_path, monkeypatch, body):
    """The bulk parser of plain files against the row-by-row one (the reference, which names errors)."""
    from capaman_opt.io.records import table

    header = "t_s,accel_g" + (",accel2_mps2" if body.count(",") > body.count("\n") + 5 else "") + "\n"
    path = _csv(tmp_path, header + body)
    got = read_csv(path)
    monkeypatch.setattr(table, "_csv_rows_in_bulk", lambda *a: None)
    ref = read_csv(path)
    assert len(got) == len(ref)
    for a, b in zip(got, ref, strict=True):
        assert a.dt == b.dt and a.component == b.component and a.units == b.units
        np.testing.assert_array_equal(a.accel, b.accel)


def test_csv_errors_are_named_by_the_row_by_row_reader(tmp_path):
    rows = "".join(f"{k * 0.01:.2f},{k}\n" for k in range(3000))
    with pytest.raises(InputError, match=r"line 1502: expected 2 fields, found 3"):
        read_csv(_csv(tmp_path, "t_s,accel_g\n" + rows.replace("15.00,1500\n", "15.00,1500,7\n")))
    with pytest.raises(InputError, match=r"line 12: .*'x1' is not a number"):
        read_csv(_csv(tmp_path, "t_s,accel_g\n" + rows.replace("0.10,10\n", "0.10,x1\n"), "b.csv"))


def test_csv_slow_drift_is_not_uniform(tmp_path):
    # Every step is within one printed digit (1e-8 s) of DT, so no single step
    # stands out, but the times drift 50 digits off a uniform grid.
    steps = [0.01000001] * 50 + [0.00999999] * 50
    t = np.concatenate([[0.0], np.cumsum(steps)])
    rows = "".join(f"{x:.8f},1\n" for x in t)
    with pytest.raises(InputError, match="off the uniform grid"):
        read_csv(_csv(tmp_path, "t_s,accel_g\n" + rows))
    exact = "".join(f"{k * 0.01:.8f},1\n" for k in range(101))
    (rec,) = read_csv(_csv(tmp_path, "t_s,accel_g\n" + exact, "ok.csv"))
    assert rec.dt == pytest.approx(0.01, rel=1e-12)


def test_csv_structure_errors(tmp_path):
    with pytest.raises(InputError, match="line 2: no 't_s' time column.*is 't_x' meant to be 't_s'"):
        read_csv(_csv(tmp_path, "# c\nt_x,accel_g\n0,1\n1,2\n", "a.csv"))
    with pytest.raises(InputError, match="line 3: expected 2 fields, found 3"):
        read_csv(_csv(tmp_path, "t_s,accel_g\n0,1\n1,2,3\n", "b.csv"))
    with pytest.raises(InputError, match="line 3: 'x' is not a number"):
        read_csv(_csv(tmp_path, "t_s,accel_g\n0,1\n1,x\n", "c.csv"))
    with pytest.raises(InputError, match="need at least 2"):
        read_csv(_csv(tmp_path, "t_s,accel_g\n0,1\n", "d.csv"))
    with pytest.raises(InputError, match="no acceleration column"):
        read_csv(_csv(tmp_path, "t_s\n0\n1\n", "e.csv"))


# --------------------------------------------------------------------------- malformed AT2


def test_one_value_removed(tmp_path):
    lines = _lines("elCentro.AT2")
    assert len(lines) == 4 + 195  # README layout
    lines[-1] = lines[-1].rsplit(b" ", 1)[0]  # drop the final 0.00000
    p = _write(tmp_path, "short.AT2", lines)
    with pytest.raises(InputError) as exc:
        read_at2(p)
    assert str(exc.value) == (f"{p}: header says NPTS=1559 but 1558 values follow (last value on line 199)")


def test_one_value_removed_mid_file(tmp_path):
    lines = _lines("A-ELC180.AT2")
    body = lines[56].rstrip(b"\n").split()
    lines[56] = b"  ".join(body[1:]) + b"\n"
    p = _write(tmp_path, "mid.AT2", lines)
    with pytest.raises(InputError, match=r"NPTS=4000 but 3999 values .*line 804\)$"):
        read_at2(p)


def test_one_extra_value(tmp_path):
    lines = _lines("RSN57_SFERN_ORR021.AT2")
    assert len(lines) == 4 + 1237
    lines[99] = lines[99].rstrip(b"\r\n") + b"  .1000000E-02\r\n"
    p = _write(tmp_path, "long.AT2", lines)
    with pytest.raises(InputError, match=r"NPTS=6181 but 6182 values follow \(value 6182 on line 1241\)"):
        read_at2(p)


@pytest.mark.parametrize(
    ("name", "lineno", "token"),
    [
        ("A-ELC180.AT2", 57, b"abc"),  # LF
        ("RSN57_SFERN_ORR021.AT2", 300, b"1.2.3"),  # CRLF
        ("Oak_2_50_5_FN.AT2", 8, b"0.00x1"),  # first data line after a 7-line header
        ("elCentro.AT2", 199, b"nan"),  # last line, no final newline
        ("ROC-NS.AT2", 1000, b"inf"),
    ],
)
def test_garbage_token_line_number(tmp_path, name, lineno, token):
    lines = _lines(name)
    lines[lineno - 1] = _replace_token(lines[lineno - 1], 1, token)
    p = _write(tmp_path, name, lines)
    with pytest.raises(InputError) as exc:
        read_record(p)
    msg = str(exc.value)
    assert msg.startswith(f"{p}, line {lineno}: '{token.decode()}' is not a")
    assert "\n" not in msg


def test_no_npts_card(tmp_path):
    lines = _lines("A-ELC180.AT2")
    del lines[3]
    p = _write(tmp_path, "nocard.AT2", lines)
    with pytest.raises(InputError, match=r"line 4: no NPTS/DT card found in the first 10 lines"):
        read_at2(p)


@pytest.mark.parametrize(
    ("card", "pattern"),
    [
        (b"NPTS=  4000, DT= 0.0 SEC\n", "line 4: DT=0.0 s: the step must be positive"),
        (b"NPTS=  4000, DT= -.01 SEC\n", "line 4: DT=-.01 s"),
        (b"NPTS=  4000\n", "line 4: NPTS card has no 'DT=' value"),
        (b"NPTS=  4000, DT= abc\n", "line 4: DT 'abc' is not a number"),
        (b"NPTS=  40x0, DT= .01\n", "line 4: NPTS '40x0' is not a whole number"),
        (b"NPTS=  0, DT= .01\n", "line 4: NPTS=0"),
        (b"NPTS=  " + b"9" * 5000 + b", DT= .01\n", "line 4: NPTS '9999"),
    ],
)
def test_bad_card(tmp_path, card, pattern):
    lines = _lines("A-ELC180.AT2")
    lines[3] = card
    with pytest.raises(InputError, match=pattern):
        read_at2(_write(tmp_path, "card.AT2", lines))


def test_card_variants_parse(tmp_path):
    lines = _lines("A-ELC180.AT2")
    for card in (
        b"npts=4000,dt=.01\n",
        b"NPTS = 4000 , DT = 1.0E-02 SEC,   \n",
        b"4000 .01 NPTS, DT\n",
    ):
        lines[3] = card
        rec = read_at2(_write(tmp_path, "v.AT2", lines))
        assert rec.n == 4000 and rec.dt == pytest.approx(0.01)


def test_empty_missing_binary(tmp_path):
    empty = _write(tmp_path, "empty.AT2", b"")
    with pytest.raises(InputError, match="empty.AT2: file is empty"):
        read_record(empty)
    blank = _write(tmp_path, "blank.AT2", b"\n  \r\n\n")
    with pytest.raises(InputError, match="only blank lines"):
        read_record(blank)
    missing = tmp_path / "nope.AT2"
    with pytest.raises(InputError, match=f"{missing}: file not found"):
        read_record(missing)
    with pytest.raises(InputError, match="is a directory"):
        read_record(tmp_path)
    binary = _write(tmp_path, "bin.AT2", bytes(range(256)) * 4)
    with pytest.raises(InputError, match="line 1: binary data"):
        read_record(binary)
    latin = _write(tmp_path, "latin.AT2", b"\xff\xfe\xe9\n" * 20)
    with pytest.raises(InputError):
        read_record(latin)


# --------------------------------------------------------------------------- malformed V2


def test_v2_garbage_field_touching(tmp_path):
    lines = _lines(V2)
    line = lines[99]
    lines[99] = line[:20] + b"abcdefghij" + line[30:]  # field 3 of a line inside chan 1 accel
    with pytest.raises(InputError, match=r"line 100: 'abcdefghij' is not a number"):
        read_v2(_write(tmp_path, "g.v2", lines))


def test_v2_garbage_in_channel_3_displacement(tmp_path):
    lines = _lines(V2)
    # channel 3 displacement descriptor on line 10250, its data from line 10251
    assert b"points of displ data" in lines[10249]
    lines[10299] = b"-0.0142078-0.01427x0" + lines[10299][20:]
    with pytest.raises(InputError, match=r"line 10300: '-0.01427x0' is not a number"):
        read_v2_series(_write(tmp_path, "g3.v2", lines))


def test_v2_truncated_and_missing_end(tmp_path):
    lines = _lines(V2)
    with pytest.raises(InputError, match="file ends after .* of the 10100 veloc values"):
        read_v2(_write(tmp_path, "t.v2", lines[:2000]))
    no_end = lines[:3837]  # channel 1 without its '/&' line
    with pytest.raises(InputError, match="line 3837: expected the '/&"):
        read_v2(_write(tmp_path, "e.v2", no_end))
    one = read_v2(_write(tmp_path, "one.v2", lines[:3838]))  # channel 1 alone is a valid file
    assert len(one) == 1 and one[0].peak / 0.01 == pytest.approx(-388.16556, rel=1e-12)


def test_v2_bad_descriptor_and_short_line(tmp_path):
    lines = _lines(V2)
    lines[45] = lines[45].replace(b"(8f10.5)", b"(8f10.5")
    with pytest.raises(InputError, match="line 46: malformed data descriptor"):
        read_v2(_write(tmp_path, "d.v2", lines))
    lines = _lines(V2)
    lines[46] = lines[46][:70] + b"\r\n"  # 8th field cut off
    with pytest.raises(InputError, match="line 47: field 8 .* is blank"):
        read_v2(_write(tmp_path, "s.v2", lines))
    lines = _lines(V2)
    lines[45] = lines[45].replace(b"cm/sec2", b"cm/sec ")
    with pytest.raises(InputError, match="line 46: 'cm/sec' is not a unit of acceleration"):
        read_v2(_write(tmp_path, "u.v2", lines))


def test_v2_units_argument_must_agree():
    assert len(read_record(SHARED / V2, units="gal")) == 3
    with pytest.raises(InputError, match="units 'cm/s\\^2' but units='g'"):
        read_record(SHARED / V2, units="g")


# --------------------------------------------------------------------------- Record


def test_record_is_frozen_and_read_only():
    rec = read_at2(SHARED / "elCentro.AT2")
    with pytest.raises(dataclasses.FrozenInstanceError):
        rec.dt = 1.0  # type: ignore[misc]
    with pytest.raises(ValueError):
        rec.accel[0] = 1.0
    np.testing.assert_allclose(rec.t[:3], [0.0, 0.02, 0.04])
    assert rec.t.shape == (1559,)


def test_record_copies_input():
    a = np.array([1.0, -3.0, 2.0])
    rec = Record(a, 0.5, "x", "c", "m/s^2", "", ())
    a[1] = 0.0
    assert rec.peak == -3.0 and rec.peak_index == 1 and rec.duration == 1.5
    with pytest.raises(InputError):
        Record(np.zeros((2, 2)), 0.5, "x", "c", "m/s^2", "", ())
