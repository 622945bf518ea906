"""PEER AT2 records (and PEER VT2/DT2 series)."""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass

import numpy as np

from capaman_opt.errors import InputError
from capaman_opt.ground_motion.record import Record
from capaman_opt.io.records.base import (
    _ACCEL_NAMES,
    _CANONICAL,
    _CARD_SEARCH_LINES,
    _accel_unit_arg,
    _canon_unit,
    _fail,
    _load,
    _number,
    _settle_units,
    _show,
    _Text,
    _value,
)

# --------------------------------------------------------------------------- PEER / AT2

_NPTS_EQ = re.compile(r"\bNPTS\s*=\s*([^\s,;]*)", re.I)
_DT_EQ = re.compile(r"\bDT\s*=\s*([^\s,;]*)", re.I)
_CARD_NUMBERS_FIRST = re.compile(r"^\s*(\S+?),?\s+(\S+?),?\s+NPTS\s*,?\s*DT\b", re.I)
_UNIT_PATTERNS = (
    re.compile(r"\bunits?\s+of\s+\(?\s*([a-z][\w/^*]*)", re.I),
    re.compile(r"\bunits?\s*(?:are|is|:|=)\s*\(?\s*([a-z][\w/^*]*)", re.I),
    re.compile(
        r"\b(?:acceleration|velocity|displacement)s?\s+(?:is\s+|are\s+)?in\s+\(?\s*([a-z][\w/^*]*)",
        re.I,
    ),
)


@dataclass
class _Series:
    values: np.ndarray  # in the file's units
    dt: float
    units: str  # canonical
    header: tuple[str, ...]
    component: str
    description: str


def _find_card(txt: _Text) -> tuple[int, int, float]:
    """Locate the NPTS/DT card; return (0-based line index, npts, dt)."""
    name = txt.name
    for i, line in enumerate(txt.lines[:_CARD_SEARCH_LINES]):
        if "npts" not in line.lower():
            continue
        lineno = i + 1
        m_n, m_d = _NPTS_EQ.search(line), _DT_EQ.search(line)
        m_first = _CARD_NUMBERS_FIRST.match(line)
        if m_n is not None:
            if m_d is None:
                raise _fail(
                    name, "NPTS card has no 'DT=' value (expected 'NPTS= n, DT= dt')", lineno
                )
            n_tok, dt_tok = m_n.group(1), m_d.group(1)
        elif m_first is not None:
            n_tok, dt_tok = m_first.group(1), m_first.group(2)
        else:
            raise _fail(
                name,
                f"{_show(line.strip())} mentions NPTS but is neither 'NPTS= n, DT= dt' "
                "nor 'n dt NPTS, DT'",
                lineno,
            )
        if re.fullmatch(r"\+?\d{1,12}", n_tok) is None:
            raise _fail(name, f"NPTS {_show(n_tok)} is not a whole number", lineno)
        npts = int(n_tok)
        if npts < 1:
            raise _fail(name, f"NPTS={npts}: a record needs at least one point", lineno)
        dt = _number(dt_tok)
        if dt is None:
            raise _fail(name, f"DT {_show(dt_tok)} is not a number (expected seconds)", lineno)
        if not (math.isfinite(dt) and dt > 0.0):
            raise _fail(name, f"DT={dt_tok} s: the step must be positive and finite", lineno)
        return i, npts, dt
    nl = len(txt.lines)
    raise _fail(
        name,
        f"no NPTS/DT card found in the first {min(nl, _CARD_SEARCH_LINES)} lines "
        "(expected 'NPTS= n, DT= dt', as PEER files have on line 4, or 'n dt NPTS, DT')",
        min(4, nl),
    )


def _header_units(header: tuple[str, ...]) -> tuple[str | None, int, str | None, int]:
    """Units named in a header: (canonical, line, first unknown spelling, its line)."""
    unknown: str | None = None
    unknown_line = 0
    for i, line in enumerate(header):
        for pat in _UNIT_PATTERNS:
            for m in pat.finditer(line):
                canon = _canon_unit(m.group(1))
                if canon is not None:
                    return canon, i + 1, unknown, unknown_line
                if unknown is None:
                    unknown, unknown_line = m.group(1), i + 1
    return None, 0, unknown, unknown_line


def _peer_component(header: tuple[str, ...]) -> str:
    """Channel name from an AT2 header; '' if none is stated."""
    if len(header) > 1 and header[0].lstrip().upper().startswith("PEER"):
        # PEER line 2: 'event, date, station, component (extra)'
        last = header[1].split(",")[-1]
        return re.sub(r"\(.*?\)", "", last).strip()
    text = " ".join(header)
    if re.search(r"north[\s-]*south", text, re.I):
        return "NS"
    if re.search(r"east[\s-]*west", text, re.I):
        return "EW"
    m = re.search(r"\b([A-Za-z]{2}|\d{1,3})\s+component\b", text, re.I)
    if m is not None:
        return m.group(1).upper()
    if re.search(r"\bvertical\b", text, re.I):
        return "UP"
    return ""


def _peer_description(header: tuple[str, ...]) -> str:
    body = [ln.strip() for ln in header[:-1] if ln.strip()]
    if not body:
        return ""
    if body[0].upper().startswith("PEER") and len(body) > 1:
        return body[1]  # PEER line 1 is boilerplate; line 2 names event and station
    return body[0]


def _parse_peer(txt: _Text, units: str | None, kind: str | None) -> _Series:
    """Parse an AT2-layout file. ``kind``: required physical kind, or None for any."""
    name = txt.name
    if kind == "acceleration":
        given = _accel_unit_arg(name, units)
    else:
        given = None if units is None else _canon_unit(str(units))
        if units is not None and given is None:
            raise InputError(
                f"{name}: unknown unit {units!r} given as units=; use one of {sorted(_CANONICAL)}"
            )
    card, npts, dt = _find_card(txt)
    header = tuple(txt.lines[: card + 1])

    found, found_line, unknown, unknown_line = _header_units(header)
    if unknown is not None and found is None:
        missing = (
            f"{name}, line {unknown_line}: header names units {_show(unknown)}, which is not "
            f"one of {_ACCEL_NAMES}; pass units="
        )
    else:
        missing = (
            f"{name}: no units found in the header lines 1-{card + 1} (expected e.g. "
            "'UNITS OF G', 'units are (g)', 'Acceleration in g'); pass units='g' or similar"
        )
    unit = _settle_units(found, f"{name}, line {found_line}", given, missing)
    if kind is not None and _CANONICAL[unit][1] != kind:
        raise _fail(
            name,
            f"header gives {_CANONICAL[unit][1]} units {unit!r}, expected {kind}: this is a PEER "
            f"{_CANONICAL[unit][1]} history (.VT2/.DT2), not a record to reproduce; give its .AT2 instead "
            "(a .DT2 beside the .AT2 is read for the displacement comparison)",
            found_line or None,
        )

    values: list[float] = []
    last_line = card + 1
    extra_line = 0
    for i in range(card + 1, len(txt.lines)):
        toks = txt.lines[i].split()
        for tok in toks:
            values.append(_value(name, tok, i + 1))
            if len(values) == npts + 1:
                extra_line = i + 1
        if toks:
            last_line = i + 1
    if len(values) != npts:
        if not values:
            detail = f"no values follow the card on line {card + 1}"
        elif len(values) > npts:
            detail = f"{len(values)} values follow (value {npts + 1} on line {extra_line})"
        else:
            detail = f"{len(values)} values follow (last value on line {last_line})"
        raise InputError(f"{name}: header says NPTS={npts} but {detail}")
    return _Series(
        values=np.asarray(values, dtype=np.float64),
        dt=dt,
        units=unit,
        header=header,
        component=_peer_component(header),
        description=_peer_description(header),
    )


def read_at2(path: str | os.PathLike[str], *, units: str | None = None) -> Record:
    """Read a PEER-style AT2 acceleration file (also ``.acc``/``.txt`` with that header).

    Parameters
    ----------
    path : str or path-like
        The file.
    units : str, optional
        Acceleration unit of the values (see :data:`UNITS`). Needed only when
        the header names none; if both exist they must agree.

    Returns
    -------
    Record
        The channel in m/s^2.

    Raises
    ------
    InputError
        For any malformed file: no NPTS/DT card in the first 10 lines, a
        value that is not a finite number, a count that differs from NPTS,
        missing or non-acceleration units, and so on.
    """
    txt = _load(path)
    return _record_from_peer(txt, units)


def _peer_processing(header: tuple[str, ...]) -> str:
    """PEER's processing note of an AT2 header ('' when the header does not say PEER made the file).

    PEER's files say so on line 1: ``PEER NGA STRONG MOTION DATABASE RECORD`` (NGA-West2: filtered
    and baseline-corrected by PEER, corners per record), ``PEER STRONG MOTION DATABASE RECORD.
    PROCESSING BY PACIFIC ENGINEERING.`` (the older database; its line 3 gives the filter points),
    or ``Orig PEER filename = ...`` (a PEER record scaled by PEER's tool).
    """
    first = header[0].strip() if header else ""
    if not (first.upper().startswith("PEER") or first.upper().startswith("ORIG PEER FILENAME")):
        return ""
    corners = next((m.group(0) for ln in header for m in [re.search(r"FILTER POINTS:.*", ln, re.I)] if m), "")
    return first + (f" ({corners.strip()})" if corners else "")


def _record_from_peer(txt: _Text, units: str | None) -> Record:
    s = _parse_peer(txt, units, "acceleration")
    return Record(
        accel=s.values * _CANONICAL[s.units][0],
        dt=s.dt,
        source=txt.name,
        component=s.component,
        units=s.units,
        description=s.description,
        header=s.header,
        processed_by=_peer_processing(s.header),
    )


def read_peer_series(
    path: str | os.PathLike[str], *, units: str | None = None
) -> tuple[np.ndarray, float, str]:
    """Read any PEER AT2-layout series (AT2 acceleration, VT2 velocity, DT2 displacement).

    Parameters
    ----------
    path : str or path-like
        The file.
    units : str, optional
        Unit of the values, needed only when the header names none
        (e.g. ``"g"``, ``"cm/s"``, ``"cm"``); must agree with the header if both exist.

    Returns
    -------
    values : numpy.ndarray
        The series in SI: m/s^2, m/s or m according to the units.
    dt : float
        Sample step in s.
    units : str
        The file's unit, canonical spelling (``"g"``, ``"cm/s^2"``, ``"cm/s"``, ``"cm"``...).

    Raises
    ------
    InputError
        For any malformed file, as :func:`read_at2`.
    """
    txt = _load(path)
    s = _parse_peer(txt, units, None)
    return s.values * _CANONICAL[s.units][0], s.dt, s.units


