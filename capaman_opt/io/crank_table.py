"""The one crank-table CSV reader: every table the package writes, and any CSV with the crank columns.

``read_crank_table(path)`` -> ``CrankTable`` (SI); ``write_crank_table(path, crank_table_columns(ev))``
the one writer of the tables the package makes. ``t_s`` and ``alpha{k}_deg`` are required,
the torque columns (all three or none) and any other numeric column are kept when present,
an empty field is "no value" (NaN). Errors are ``InputError`` carrying the file and line as
data (its ``file`` and ``line`` fields), the column in the message.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from capaman_opt.errors import InputError

if TYPE_CHECKING:
    from capaman_opt.model.model import Evaluation
    from capaman_opt.playback.run import CrankTable

CRANK_COLUMNS = ("t_s", "alpha1_deg", "alpha2_deg", "alpha3_deg")
TAU_COLUMNS = ("tau1_Nm", "tau2_Nm", "tau3_Nm")
DEG = math.pi / 180.0


def read_crank_table(path: str | Path) -> CrankTable:
    """Read a crank table CSV (simulate, optimise, quake outputs, or any CSV with the crank columns).

    Parameters
    ----------
    path : the CSV file: ``t_s, alpha1_deg, alpha2_deg, alpha3_deg`` required; ``tau{k}_Nm``
        (all three or none) and any other numeric column used when present.

    Returns
    -------
    CrankTable in SI (angles ``alpha{k}_deg * DEG``). Errors name the file and line as data.
    """
    p = Path(path)
    f = str(p)
    try:
        with open(p, newline="", encoding="utf-8") as fh:
            rows = [(i, r) for i, r in enumerate(csv.reader(fh), 1) if r and not r[0].lstrip().startswith("#")]
    except FileNotFoundError:
        raise InputError("no such crank table", file=f) from None
    except (OSError, csv.Error, UnicodeDecodeError) as e:
        raise InputError(f"cannot read the crank table ({e})", file=f) from None
    if not rows:
        raise InputError("empty crank table", file=f)
    hline, header = rows[0]
    header = [h.strip() for h in header]
    missing = [c for c in CRANK_COLUMNS if c not in header]
    if missing:
        raise InputError(f"missing column(s) {', '.join(missing)}; expected {', '.join(CRANK_COLUMNS)}", file=f,
                         line=hline)  # fmt: skip
    tau_present = [c for c in TAU_COLUMNS if c in header]
    if tau_present and len(tau_present) < 3:
        raise InputError(f"torque columns {', '.join(tau_present)} without the others of {', '.join(TAU_COLUMNS)}",
                         file=f, line=hline)  # fmt: skip
    required = set(CRANK_COLUMNS) | set(tau_present)
    data = numbers_of(f, rows[1:], header, required)
    if data.shape[0] < 4:
        raise InputError(f"expected at least 4 data rows, got {data.shape[0]}", file=f)
    col = {h: data[:, j] for j, h in enumerate(header)}
    t = col["t_s"]
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        raise InputError(f"t_s must increase ({t[bad[0] + 1]} after {t[bad[0]]})", file=f, line=rows[bad[0] + 2][0])
    return table_of_columns(col, f)


def table_of_columns(col: dict[str, np.ndarray], source: str) -> CrankTable:
    """The CrankTable of named columns in export units, as the reader makes it of a file's columns (so a table
    built here plays exactly as the same table written and read back)."""
    from capaman_opt.playback.run import CrankTable

    tau_present = all(c in col for c in TAU_COLUMNS)
    required = set(CRANK_COLUMNS) | (set(TAU_COLUMNS) if tau_present else set())
    alpha = np.column_stack([col[c] for c in CRANK_COLUMNS[1:]]) * DEG
    tau = np.column_stack([col[c] for c in TAU_COLUMNS]) if tau_present else None
    extra = {h: np.asarray(v, float) for h, v in col.items() if h not in required}
    return CrankTable(t=np.asarray(col["t_s"], float), alpha=alpha, tau=tau, columns=extra, source=source)


def crank_table_columns(ev: Evaluation, t_record: np.ndarray | None = None,
                        platform: dict[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
    """The columns of a crank table: the simulate columns of ``ev`` (``export.trajectory_columns``), the
    platform columns replaced by ``platform`` where given (a compensated table keeps its target's), then
    ``t_record_s`` for an earthquake table (NaN: no record time, written blank)."""
    from capaman_opt.io.export import trajectory_columns

    cols = trajectory_columns(ev)
    for name, v in (platform or {}).items():
        if name not in cols:
            raise KeyError(f"{name} is not a crank-table column")
        cols[name] = v
    if t_record is not None:
        cols["t_record_s"] = t_record
    return cols


def numbers_of(f: str | Path, body: list[tuple[int, list[str]]], header: list[str], required: set[str]) -> np.ndarray:
    """(rows, columns) floats of CSV rows ``(line, fields)``, NaN for an empty field of a column not in
    ``required``; errors carry the file ``f`` and the line, the column in the message."""
    f = str(f)
    for line, r in body:
        if len(r) != len(header):
            raise InputError(f"expected {len(header)} fields (as the header), got {len(r)}", file=f, line=line)
    out = np.full((len(body), len(header)), np.nan)
    for j, col in enumerate(zip(*(r for _, r in body), strict=True)):
        try:
            out[:, j] = np.array(col, dtype=float)  # numpy parses the strings: fast path, no empty field
        except ValueError:
            out[:, j] = [_field(f, body[i][0], header[j], v, header[j] in required) for i, v in enumerate(col)]
        bad = np.flatnonzero(~np.isfinite(out[:, j]))
        bad = [i for i in bad if col[i].strip()]  # a NaN from an empty field means "no value"; a typed one is refused
        if bad:
            raise InputError(f"non-finite value {col[bad[0]]!r} in column {header[j]}", file=f, line=body[bad[0]][0])
    return out


def _field(f: str, line: int, name: str, v: str, required: bool) -> float:
    v = v.strip()
    if not v:
        if required:
            raise InputError(f"column {name} is empty", file=f, line=line)
        return math.nan
    try:
        return float(v)
    except ValueError:
        raise InputError(f"expected numbers in column {name}, got {v!r}", file=f, line=line) from None


def write_crank_table(path: Path, columns: dict[str, np.ndarray]) -> None:
    """Write a crank table (the one writer: optimise, quake, playback's compensation) of the columns
    ``crank_table_columns`` makes. Atomic; NaN only as a blank ``t_record_s``."""
    from capaman_opt.io.export import write_csv

    write_csv(path, columns, blank_nan=("t_record_s",))
