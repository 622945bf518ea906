"""Readers for strong-motion acceleration records: PEER AT2, CSMIP/CGS V2 and CSV.

Every reader returns accelerations in SI (m/s^2) together with the sample
step, the channel name and the raw header, as :class:`Record` objects.

Malformed input of any kind (missing file, binary data, a bad number, a
sample count that disagrees with the header, non-uniform time, unknown
units) raises :class:`capaman_opt.errors.InputError` with a one-line message
that names the file, the 1-based line number where that makes sense, and
what was expected. No lower-level exception is allowed to escape.

Formats
-------
AT2 (also ``.acc``, ``.txt``, and PEER ``.VT2``/``.DT2`` via
:func:`read_peer_series`)
    Free-text header lines, then a card giving the number of points and the
    step, either ``NPTS=  1559, DT= .02000 SEC`` (any case, with or without
    ``SEC`` and trailing commas) or ``7997 0.0050 NPTS, DT``, within the first
    10 lines. Then blank-separated numbers. Units come from the header text
    (``UNITS OF G``, ``units are (g)``, ``Acceleration in g``) or ``units=``.
V2 (CSMIP/CGS corrected record)
    One or more channels, each a text header, integer and real header
    blocks, then acceleration, velocity and displacement blocks, each
    introduced by a line like ``10100 points of accel data equally spaced at
    0.010 sec, in cm/sec2. (8f10.5)`` and read as fixed-width fields, and a
    closing ``/& ... End of data for channel N`` line.
CSV
    A header row with a ``t_s`` column and one or more acceleration columns
    whose unit is in the name (``accel_g``, ``a_x_mps2``, ``H1_m/s^2``) or
    given as ``units=``. Lines starting with ``#`` before the header row are
    kept as header text; one of them, ``# processing: <note>``, marks the record
    as already processed (``Record.processed_by``).

Each reader says whether the file was already processed by an agency (``Record.processed_by``):
PEER's AT2 headers and every V2 file say so; other AT2 files and CSV files without a note are raw.
"""


from __future__ import annotations

import os
from pathlib import Path

from capaman_opt.errors import InputError, suggest
from capaman_opt.ground_motion.record import Record
from capaman_opt.io.records.base import (
    _CARD_SEARCH_LINES,
    G0,
    UNITS,
    _accel_unit_arg,
    _load,
    _settle_units,
    _Text,
)
from capaman_opt.io.records.peer import _record_from_peer, read_at2, read_peer_series
from capaman_opt.io.records.table import _records_from_csv, read_csv
from capaman_opt.io.records.v2 import _V2_DESCRIPTOR_LOOSE, _records_from_v2, read_v2, read_v2_series

__all__ = [
    "G0",
    "UNITS",
    "read_record",
    "read_at2",
    "read_v2",
    "read_v2_series",
    "read_csv",
    "read_peer_series",
]

# --------------------------------------------------------------------------- dispatch

_FORMATS = ("at2", "v2", "csv")


def _sniff(txt: _Text) -> str | None:
    head = txt.lines[:80]
    if any(_V2_DESCRIPTOR_LOOSE.match(ln) for ln in head):
        return "v2"
    if any("npts" in ln.lower() for ln in head[:_CARD_SEARCH_LINES]):
        return "at2"
    for ln in head:
        if ln.strip() and not ln.lstrip().startswith("#"):
            return "csv" if "," in ln and "t_s" in ln.lower() else None
    return None


def read_record(
    path: str | os.PathLike[str], *, units: str | None = None, fmt: str | None = None
) -> list[Record]:
    """Read any supported strong-motion file; one Record per acceleration channel.

    Parameters
    ----------
    path : str or path-like
        The file. ``.v2`` is read as V2, ``.csv`` as CSV, ``.at2`` as AT2;
        other names (``.acc``, ``.txt``...) are told apart by content and
        default to AT2.
    units : str, optional
        Acceleration unit when the file names none (AT2, CSV). For V2 the
        file's own units are used and ``units=`` must agree with them.
    fmt : {"at2", "v2", "csv"}, optional
        Force the format instead of guessing it.

    Returns
    -------
    list of Record
        One element for AT2, one per channel for V2, one per acceleration
        column for CSV.

    Raises
    ------
    InputError
        For an unknown ``fmt`` or any malformed file.
    """
    name = os.fspath(path)
    if fmt is not None and str(fmt).lower() not in _FORMATS:
        raise InputError(
            f"{name}: unknown format {fmt!r}; use one of {list(_FORMATS)}"
            f"{suggest(str(fmt).lower(), _FORMATS)}"
        )
    txt = _load(path)
    if fmt is not None:
        kind = str(fmt).lower()
    else:
        ext = Path(name).suffix.lower()
        kind = {".at2": "at2", ".v2": "v2", ".csv": "csv"}.get(ext) or _sniff(txt) or "at2"
    if kind == "v2":
        recs = _records_from_v2(txt)
        given = _accel_unit_arg(name, units)
        for r in recs:
            _settle_units(r.units, name, given, "")
        return recs
    if kind == "csv":
        return _records_from_csv(txt, units)
    return [_record_from_peer(txt, units)]
