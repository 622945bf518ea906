"""The one crank-table CSV reader: every table the package writes, and any CSV with the crank columns.

``read_crank_table(path)`` -> ``CrankTable`` (SI). ``t_s`` and ``alpha{k}_deg`` are required,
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
    # playback.run loads the model: imported here so that reading a problem file stays light
    from capaman_opt.playback.run import CrankTable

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
    alpha = np.column_stack([col[c] for c in CRANK_COLUMNS[1:]]) * DEG
    tau = np.column_stack([col[c] for c in TAU_COLUMNS]) if tau_present else None
    extra = {h: v for h, v in col.items() if h not in required}
    return CrankTable(t=t, alpha=alpha, tau=tau, columns=extra, source=f)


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
