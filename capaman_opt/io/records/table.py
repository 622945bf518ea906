"""CSV records: a ``t_s`` column and acceleration columns with their unit in the name."""

from __future__ import annotations

import csv
import math
import os
import re

import numpy as np

from capaman_opt.errors import InputError, suggest
from capaman_opt.ground_motion.record import Record
from capaman_opt.io.records.base import (
    _CANONICAL,
    _MAX_ABS,
    _NUM,
    _accel_unit_arg,
    _canon_unit,
    _fail,
    _load,
    _settle_units,
    _Text,
    _value,
)

# --------------------------------------------------------------------------- CSV

#: A CSV's processing note: a comment line before the header row such as ``# processing: PEER NGA,
#: filtered 0.1-25 Hz``  or ``# processed by CESMD`` marks the record as already processed.
_RAW_NOTES = ("none", "raw", "no", "off", "unprocessed")
_NOTE = re.compile(r"^process(?:ed|ing)\b\s*[:=]?\s*(.*)$", re.I)


def _column_unit(col: str) -> tuple[str | None, str | None]:
    """(canonical unit, unknown-kind unit) from a column name like 'accel_g' or 'H1 [m/s^2]'."""
    m = re.search(r"[\[(]([^\[\]()]+)[\])]\s*$", col)
    cand = m.group(1) if m is not None else (col.rsplit("_", 1)[1] if "_" in col else "")
    canon = _canon_unit(cand) if cand else None
    if canon is None:
        return None, None
    if _CANONICAL[canon][1] != "acceleration":
        return None, canon
    return canon, None


def _resolution(tok: str) -> float:
    """One unit of the last printed digit of a number token ('0.015' -> 1e-3, '1.5e-2' -> 1e-3)."""
    mant, _, exp = tok.lower().replace("d", "e").partition("e")
    decimals = len(mant.split(".", 1)[1]) if "." in mant else 0
    return 10.0 ** (int(exp or 0) - decimals)


def read_csv(path: str | os.PathLike[str], *, units: str | None = None) -> list[Record]:
    """Read a CSV file with a uniform time column ``t_s`` and acceleration columns.

    Parameters
    ----------
    path : str or path-like
        The file: optional ``#`` comment lines, a header row, then numeric rows. A comment
        line ``# processing: <note>`` (or ``# processed by ...``) says the record was
        already processed: it is kept in ``Record.processed_by`` (``none``/``raw``: not).
    units : str, optional
        Acceleration unit for columns whose name carries none (``accel_g``,
        ``a_x_mps2``, ``acc_cmps2``, ``H1_m/s^2``, ``H1 [g]`` carry one). A
        unit in a name must agree with ``units=`` if both are given.

    Returns
    -------
    list of Record
        One record per acceleration column, in m/s^2; the component is the
        column name and DT the mean step of ``t_s``.

    Raises
    ------
    InputError
        For a missing ``t_s`` column, no acceleration column, unknown units,
        a row with the wrong number of fields, a bad number, fewer than two
        rows, or a time column that is not increasing and uniform.
    """
    txt = _load(path)
    return _records_from_csv(txt, units)


def _split_csv(name: str, line: str, lineno: int) -> list[str]:
    try:
        rows = list(csv.reader([line]))
    except csv.Error as exc:
        raise _fail(name, f"not a CSV row ({exc})", lineno) from None
    return [f.strip() for f in rows[0]] if rows else []


def _records_from_csv(txt: _Text, units: str | None) -> list[Record]:
    name, lines = txt.name, txt.lines
    i, cols, t_col, acc_cols, col_units = _csv_header(txt, units)
    header = tuple(lines[: i + 1])
    comments = [ln.strip().lstrip("#").strip() for ln in lines[:i] if ln.strip()]
    note = next((m.group(1).strip() or "processed (CSV note)" for c in comments for m in [_NOTE.match(c)] if m), "")
    if note.lower().rstrip(".") in _RAW_NOTES:  # '# processing: none' says the record is raw
        note = ""
    data, row_lines, resolution = _csv_rows(txt, i, cols, t_col)
    dt = _csv_step(name, data[:, t_col], row_lines, resolution)
    return [
        Record(
            accel=data[:, k] * _CANONICAL[col_units[k]][0],
            dt=dt,
            source=name,
            component=cols[k],
            units=col_units[k],
            description=comments[0] if comments else "",
            header=header,
            processed_by=note,
        )
        for k in acc_cols
    ]




def _csv_header(txt: _Text, units: str | None) -> tuple[int, list[str], int, list[int], dict[int, str]]:
    """The header row: its index, the columns, the time column, the acceleration columns and their units."""
    name, lines = txt.name, txt.lines
    given = _accel_unit_arg(name, units)
    i = 0
    while i < len(lines) and (not lines[i].strip() or lines[i].lstrip().startswith("#")):
        i += 1
    if i >= len(lines):
        raise InputError(f"{name}: no header row (expected e.g. 't_s,accel_g')")
    head_no = i + 1
    cols = _split_csv(name, lines[i], head_no)
    if len(set(cols)) != len(cols):
        dup = next(c for c in cols if cols.count(c) > 1)
        raise _fail(name, f"column {dup!r} appears twice", head_no)
    lower = [c.lower() for c in cols]
    if "t_s" not in lower:
        near = next((f"; is {c!r} meant to be 't_s'?" for c in cols if suggest(c, ["t_s"])), "")
        raise _fail(name, f"no 't_s' time column among {cols}{near}", head_no)
    t_col = lower.index("t_s")
    acc_cols = [k for k in range(len(cols)) if k != t_col]
    if not acc_cols:
        raise _fail(name, "no acceleration column besides 't_s'", head_no)
    col_units: dict[int, str] = {}
    for k in acc_cols:
        found, other = _column_unit(cols[k])
        if other is not None:
            raise _fail(
                name,
                f"column {cols[k]!r} is in {_CANONICAL[other][1]} units, not acceleration",
                head_no,
            )
        col_units[k] = _settle_units(
            found,
            f"{name}, line {head_no}, column {cols[k]!r}",
            given,
            f"{name}, line {head_no}: column {cols[k]!r} has no unit in its name (e.g. "
            "'accel_g', 'a_x_mps2', 'H1_m/s^2') and no units= was given",
        )

    return i, cols, t_col, acc_cols, col_units


def _csv_rows(txt: _Text, i: int, cols: list[str], t_col: int) -> tuple[np.ndarray, list[int], float]:
    """The data rows after header row ``i``: values, their line numbers, the time column's printed resolution."""
    fast = _csv_rows_in_bulk(txt, i, cols, t_col)
    if fast is not None:
        return fast
    name, lines = txt.name, txt.lines
    rows: list[list[float]] = []
    row_lines: list[int] = []
    resolution = 0.0
    for j in range(i + 1, len(lines)):
        if not lines[j].strip() or lines[j].lstrip().startswith("#"):
            continue
        fields = _split_csv(name, lines[j], j + 1)
        if len(fields) != len(cols):
            raise _fail(name, f"expected {len(cols)} fields, found {len(fields)}", j + 1)
        rows.append([_value(name, f, j + 1) for f in fields])
        row_lines.append(j + 1)
        resolution = max(resolution, _resolution(fields[t_col]))
    if len(rows) < 2:
        raise InputError(f"{name}: {len(rows)} data row(s); need at least 2 to get DT from t_s")
    return np.asarray(rows, dtype=np.float64), row_lines, resolution


def _csv_rows_in_bulk(txt: _Text, i: int, cols: list[str], t_col: int) -> tuple[np.ndarray, list[int], float] | None:
    """``_csv_rows`` of a plain file in bulk (a 90 s record at 200 Hz: 0.05 s instead of 0.3 s): every
    row with the same number of fields, no quotes, every field a number ``_value`` takes as it is
    written (no Fortran ``d`` exponent), within range. Anything else gives None, and the file is
    read row by row, which names what is wrong and where."""
    lines = txt.lines
    row_lines = [j + 1 for j in range(i + 1, len(lines)) if lines[j].strip() and not lines[j].lstrip().startswith("#")]
    if len(row_lines) < 2:
        return None
    rows = [lines[j - 1] for j in row_lines]
    if any(r.count(",") != len(cols) - 1 for r in rows):
        return None
    tokens = [f.strip() for f in ",".join(rows).split(",")]
    if any(_NUM.fullmatch(t) is None or "d" in t or "D" in t for t in tokens):
        return None
    data = np.array(tokens, dtype=np.float64).reshape(len(rows), len(cols))
    if not np.all(np.abs(data) <= _MAX_ABS):
        return None
    resolution = max(_resolution(t) for t in tokens[t_col :: len(cols)])
    return data, row_lines, resolution


def _csv_step(name: str, t: np.ndarray, row_lines: list[int], resolution: float) -> float:
    """DT of the t_s column, refusing a non-uniform grid."""
    steps = np.diff(t)
    if not np.all(steps > 0):
        k = int(np.argmax(~(steps > 0)))
        raise _fail(name, f"t_s is not increasing ({t[k]:g} then {t[k + 1]:g})", row_lines[k + 1])
    # DT and t0 by least squares: the printed times are rounded, and a fit through
    # all of them is far closer to the true step than the first and last alone.
    idx = np.arange(len(t), dtype=np.float64)
    di = idx - idx.mean()
    dt = float(np.dot(di, t - t.mean()) / np.dot(di, di))
    t0 = float(t.mean() - dt * idx.mean())
    if not (math.isfinite(dt) and math.isfinite(t0) and dt > 0.0):
        raise _fail(name, f"t_s values give no usable step (DT = {dt:g} s)", row_lines[0])
    # Rounding of the printed times makes steps jitter by up to one unit of the
    # last printed digit; allow that, but never more than 1 % of DT (coarser
    # times cannot tell a uniform grid from one with a gap), plus float slop.
    slop = 1e-9 * dt + 8 * np.finfo(float).eps * float(np.abs(t).max())
    tol = min(resolution, 0.01 * dt) + slop
    for check, dev, offset in (
        ("step", steps - dt, 1),
        ("grid", t - (t0 + idx * dt), 0),
    ):
        # Report the worst offender: for a single gap that is the gap itself.
        k = int(np.argmax(np.abs(dev)))
        if abs(dev[k]) > (tol if check == "step" else 2 * tol):
            what = (
                f"step {t[k]:g} -> {t[k + 1]:g} s"
                if check == "step"
                else f"t_s = {t[k]:g} s is {dev[k]:+.3g} s off the uniform grid and"
            )
            raise _fail(
                name,
                f"{what} differs from DT = {dt:.6g} s (fitted to all times); "
                "t_s must be uniformly spaced",
                row_lines[k + offset],
            )
    return dt
