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
    kept as header text.
"""

from __future__ import annotations

import csv
import math
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from capaman_opt.errors import InputError, suggest

__all__ = [
    "G0",
    "UNITS",
    "Record",
    "read_record",
    "read_at2",
    "read_v2",
    "read_v2_series",
    "read_csv",
    "read_peer_series",
]

G0 = 9.80665  # m/s^2 per g (standard gravity)

# Canonical unit -> (factor to SI, physical kind). Velocity and displacement
# units are here only for V2 blocks and PEER VT2/DT2 files.
_CANONICAL: dict[str, tuple[float, str]] = {
    "g": (G0, "acceleration"),
    "cm/s^2": (0.01, "acceleration"),
    "m/s^2": (1.0, "acceleration"),
    "cm/s": (0.01, "velocity"),
    "m/s": (1.0, "velocity"),
    "cm": (0.01, "displacement"),
    "m": (1.0, "displacement"),
    "mm": (0.001, "displacement"),
}

# Spellings seen in headers and column names (lower case, blanks removed).
_ALIASES: dict[str, str] = {
    "g": "g",
    "cm/s^2": "cm/s^2",
    "cm/s2": "cm/s^2",
    "cm/sec2": "cm/s^2",
    "cm/sec^2": "cm/s^2",
    "cm/sec/sec": "cm/s^2",
    "cm/s/s": "cm/s^2",
    "gal": "cm/s^2",
    "cmps2": "cm/s^2",
    "m/s^2": "m/s^2",
    "m/s2": "m/s^2",
    "m/sec2": "m/s^2",
    "m/sec^2": "m/s^2",
    "m/sec/sec": "m/s^2",
    "m/s/s": "m/s^2",
    "mps2": "m/s^2",
    "cm/s": "cm/s",
    "cm/sec": "cm/s",
    "cmps": "cm/s",
    "m/s": "m/s",
    "m/sec": "m/s",
    "mps": "m/s",
    "cm": "cm",
    "m": "m",
    "mm": "mm",
}

#: Acceleration units accepted by ``units=``: name or alias -> factor to m/s^2.
UNITS: dict[str, float] = {
    alias: _CANONICAL[canon][0]
    for alias, canon in _ALIASES.items()
    if _CANONICAL[canon][1] == "acceleration"
}

_ACCEL_NAMES = (
    "'g', 'cm/s^2', 'm/s^2' (aliases: cm/s2, cm/sec2, cm/sec/sec, gal, m/s2, mps2, cmps2)"
)

# A Fortran-style real: optional sign, digits with optional point (or a
# leading point), optional E/D exponent. Stricter than float(), which would
# also take 'nan', 'inf' and '1_000'.
_NUM = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eEdD][+-]?\d+)?")
_MAX_ABS = 1e300  # beyond this the SI conversion could overflow to inf
_CARD_SEARCH_LINES = 10


@dataclass(frozen=True, eq=False)
class Record:
    """One acceleration channel, in SI.

    Attributes
    ----------
    accel : numpy.ndarray
        Shape ``(n,)``, m/s^2, float64, read-only.
    dt : float
        Sample step in s.
    source : str
        Path of the file as given to the reader.
    component : str
        Channel name, e.g. ``"180"``, ``"UP"``, ``"NS"``, ``"90 Deg"``, ``"FN"``
        or the CSV column name; ``""`` if the header names none.
    units : str
        Units the file stores the values in: ``"g"``, ``"cm/s^2"`` or ``"m/s^2"``.
    description : str
        One line naming event/station as found in the header (may be ``""``).
    header : tuple of str
        Raw header lines, line ends removed.

    Notes
    -----
    ``eq=False``: records compare by identity, since comparing arrays
    element-wise has no single truth value.
    """

    accel: np.ndarray
    dt: float
    source: str
    component: str
    units: str
    description: str
    header: tuple[str, ...]

    def __post_init__(self) -> None:
        a = np.array(self.accel, dtype=np.float64)  # a copy, so the caller's array stays theirs
        if a.ndim != 1 or a.size == 0:
            raise InputError(f"{self.source}: a record needs a non-empty 1-D series, got {a.shape}")
        a.setflags(write=False)  # frozen means the samples too
        object.__setattr__(self, "accel", a)
        object.__setattr__(self, "dt", float(self.dt))
        object.__setattr__(self, "header", tuple(self.header))

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.accel.size)

    @property
    def duration(self) -> float:
        """``n * dt`` in s."""
        return self.n * self.dt

    @property
    def t(self) -> np.ndarray:
        """Sample times in s, first sample at 0."""
        return np.arange(self.n) * self.dt

    @property
    def peak_index(self) -> int:
        """Index of the largest absolute acceleration (first one if tied)."""
        return int(np.argmax(np.abs(self.accel)))

    @property
    def peak(self) -> float:
        """Signed value of the largest absolute acceleration, m/s^2."""
        return float(self.accel[self.peak_index])


# --------------------------------------------------------------------------- helpers


@dataclass
class _Text:
    name: str
    lines: list[str]


def _fail(name: str, msg: str, line: int | None = None) -> InputError:
    where = f"{name}, line {line}" if line is not None else name
    return InputError(f"{where}: {msg}")


def _show(tok: str) -> str:
    """Quote a token for a message, short and on one line."""
    return repr(tok if len(tok) <= 30 else tok[:27] + "...")


def _load(path: str | os.PathLike[str]) -> _Text:
    name = os.fspath(path)
    try:
        data = Path(name).read_bytes()
    except FileNotFoundError:
        raise InputError(f"{name}: file not found") from None
    except IsADirectoryError:
        raise InputError(f"{name}: is a directory, not a record file") from None
    except OSError as exc:
        raise InputError(f"{name}: cannot read the file ({exc.strerror or exc})") from None
    if not data:
        raise InputError(f"{name}: file is empty (expected a strong-motion record)")
    nul = data.find(b"\x00")
    if nul >= 0:
        line = data.count(b"\n", 0, nul) + 1
        raise _fail(name, "binary data (NUL byte), not a text record", line)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        # Old headers may carry latin-1 station names; every byte decodes, and
        # any garbage left is caught by the number parser with its line number.
        text = data.decode("latin-1")
    text = text.removeprefix("\ufeff")
    # Split on LF (CRLF handled below); str.splitlines would also split on
    # form feeds etc. and put line numbers out of step with an editor's.
    sep = "\r" if ("\n" not in text and "\r" in text) else "\n"
    lines = text.split(sep)
    if lines[-1] == "":
        lines.pop()  # the final line end; files without one keep their last line
    lines = [ln[:-1] if ln.endswith("\r") else ln for ln in lines]
    if not any(ln.strip() for ln in lines):
        raise InputError(f"{name}: file holds only blank lines (expected a strong-motion record)")
    return _Text(name, lines)


def _number(tok: str) -> float | None:
    """Parse a Fortran-style real, or return None if ``tok`` is not one."""
    if _NUM.fullmatch(tok) is None:
        return None
    return float(tok.replace("d", "e").replace("D", "e"))


def _value(name: str, tok: str, line: int) -> float:
    v = _number(tok)
    if v is None:
        low = tok.lower().lstrip("+-")
        if low in ("nan", "inf", "infinity"):
            raise _fail(name, f"{_show(tok)} is not a finite number", line)
        raise _fail(name, f"{_show(tok)} is not a number", line)
    if not abs(v) <= _MAX_ABS:
        raise _fail(name, f"{_show(tok)} is out of range (|value| > {_MAX_ABS:g})", line)
    return v


def _canon_unit(text: str) -> str | None:
    """Canonical name for a unit spelling, or None if unknown."""
    key = re.sub(r"\s+", "", text).lower().replace("**", "^").strip(".,;:()[]")
    return _ALIASES.get(key)


def _accel_unit_arg(name: str, units: str | None) -> str | None:
    """Validate a ``units=`` argument; return its canonical name."""
    if units is None:
        return None
    canon = _canon_unit(str(units))
    if canon is None or _CANONICAL[canon][1] != "acceleration":
        raise InputError(
            f"{name}: unknown acceleration unit {units!r} given as units=; use one of "
            f"{_ACCEL_NAMES}{suggest(str(units), UNITS)}"
        )
    return canon


def _settle_units(found: str | None, where: str, given: str | None, missing_msg: str) -> str:
    """Combine a unit found in the file with ``units=``; they must agree if both exist."""
    if found is not None and given is not None and found != given:
        raise InputError(
            f"{where}: the file gives units {found!r} but units={given!r} was passed; "
            "drop units= or fix the file"
        )
    unit = found if found is not None else given
    if unit is None:
        raise InputError(missing_msg)
    return unit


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
            f"header gives {_CANONICAL[unit][1]} units {unit!r}, expected {kind} "
            "(read velocity/displacement files with read_peer_series)",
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


# --------------------------------------------------------------------------- V2

_V2_DESCRIPTOR_LOOSE = re.compile(r"^\s*\d+\s+points\s+of\s+(accel|veloc|displ)\w*\s+data\b", re.I)
_V2_DESCRIPTOR = re.compile(
    r"^\s*(\d{1,12})\s+points\s+of\s+(accel|veloc|displ)\w*\s+data\s+equally\s+spaced\s+at\s+"
    r"(\S+?)\s*sec\w*\.?\s*,?\s*in\s+(.+?)\.?\s*\(\s*(\d{1,3})\s*[fFeEgG]\s*(\d{1,3})\s*"
    r"(?:\.\s*\d{1,3}\s*)?\)",
    re.I,
)
_V2_BLOCKS = ("accel", "veloc", "displ")
_V2_KIND = {"accel": "acceleration", "veloc": "velocity", "displ": "displacement"}
_V2_DESCRIPTOR_FORM = (
    "'<n> points of accel data equally spaced at <dt> sec, in <units>. (<k>f<w>.<d>)'"
)


@dataclass
class _V2Block:
    values: np.ndarray  # file units
    dt: float
    units: str


@dataclass
class _V2Channel:
    header: tuple[str, ...]
    component: str
    description: str
    blocks: dict[str, _V2Block]


def _v2_block(txt: _Text, i: int, want: str) -> tuple[_V2Block, int]:
    """Read the block whose descriptor is on line index ``i``; return it and the next index."""
    name, lines = txt.name, txt.lines
    lineno = i + 1
    m = _V2_DESCRIPTOR.match(lines[i])
    if m is None:
        raise _fail(
            name,
            f"malformed data descriptor {_show(lines[i].strip())} "
            f"(expected {_V2_DESCRIPTOR_FORM.replace('accel', want)})",
            lineno,
        )
    kind = m.group(2).lower()
    if kind != want:
        raise _fail(name, f"found a {kind} block where the {want} block was expected", lineno)
    n = int(m.group(1))
    dt = _number(m.group(3))
    if dt is None or not (math.isfinite(dt) and dt > 0.0):
        raise _fail(name, f"step {_show(m.group(3))} sec must be a positive number", lineno)
    unit = _canon_unit(m.group(4))
    if unit is None or _CANONICAL[unit][1] != _V2_KIND[want]:
        raise _fail(name, f"{_show(m.group(4).strip())} is not a unit of {_V2_KIND[want]}", lineno)
    per_line, width = int(m.group(5)), int(m.group(6))
    if n < 1 or per_line < 1 or width < 1:
        raise _fail(name, "point count, fields per line and field width must be positive", lineno)

    values: list[float] = []
    j = i + 1
    while len(values) < n:
        if j >= len(lines):
            raise _fail(
                name,
                f"file ends after {len(values)} of the {n} {want} values announced "
                f"on line {lineno}",
                j,
            )
        line = lines[j]
        k = min(per_line, n - len(values))
        # Fields may touch ('-0.0142078-0.0142760'): cut by width, never split on blanks.
        for f in range(k):
            field = line[f * width : (f + 1) * width].strip()
            if not field:
                raise _fail(
                    name,
                    f"field {f + 1} (columns {f * width + 1}-{(f + 1) * width}) is blank; "
                    f"expected {k} {want} values of width {width}",
                    j + 1,
                )
            values.append(_value(name, field, j + 1))
        rest = line[k * width :]
        if rest.strip():
            raise _fail(
                name,
                f"unexpected text {_show(rest.strip())} after {k} fields of width {width}",
                j + 1,
            )
        j += 1
    return _V2Block(np.asarray(values, dtype=np.float64), dt, unit), j


def _v2_component(header: tuple[str, ...]) -> str:
    for line in header:
        m = re.match(r"\s*Chan\s+\d+\s*:\s*(.*\S)", line, re.I)
        if m is not None:
            return re.sub(r"\s+", " ", m.group(1))
    for line in header:
        m = re.search(r"\bChan\s+\d+\s*:\s*(\S+(?: \S+)*)", line, re.I)
        if m is not None:
            return m.group(1).removesuffix(" from").strip()
    return ""


def _v2_description(header: tuple[str, ...]) -> str:
    parts: list[str] = []
    for i, line in enumerate(header):
        if line.lstrip().startswith("Rcrd of") and not parts:
            parts.append(re.split(r"\s{2,}", line.strip())[0])
        if line.lstrip().startswith("Station No.") and i + 1 < len(header):
            station = re.split(r"\s{2,}", header[i + 1].strip())[0]
            if station:
                parts.append(station)
            break
    return ", ".join(parts)


def _parse_v2(txt: _Text) -> list[_V2Channel]:
    name, lines = txt.name, txt.lines
    channels: list[_V2Channel] = []
    i = 0
    while i < len(lines):
        if not lines[i].strip():
            i += 1
            continue
        start = i
        # The text, integer and real header blocks run up to the accel descriptor.
        while i < len(lines) and _V2_DESCRIPTOR_LOOSE.match(lines[i]) is None:
            if lines[i].startswith("/&"):
                raise _fail(name, "end-of-channel line before any accel data block", i + 1)
            i += 1
        if i >= len(lines):
            raise _fail(
                name,
                f"channel {len(channels) + 1} (from line {start + 1}) has no data descriptor "
                f"(expected {_V2_DESCRIPTOR_FORM})",
                start + 1,
            )
        header = tuple(lines[start:i])
        blocks: dict[str, _V2Block] = {}
        for want in _V2_BLOCKS:
            while i < len(lines) and not lines[i].strip():
                i += 1
            if i >= len(lines):
                raise _fail(name, f"file ends before the {want} block", len(lines))
            if _V2_DESCRIPTOR_LOOSE.match(lines[i]) is None:
                raise _fail(
                    name,
                    f"expected the {want} data descriptor, found {_show(lines[i].strip())}",
                    i + 1,
                )
            desc_line = i + 1
            blocks[want], i = _v2_block(txt, i, want)
            acc = blocks["accel"]
            if blocks[want].values.size != acc.values.size or blocks[want].dt != acc.dt:
                raise _fail(
                    name,
                    f"{want} block has {blocks[want].values.size} points at {blocks[want].dt} s, "
                    f"the accel block {acc.values.size} at {acc.dt} s",
                    desc_line,
                )
        while i < len(lines) and not lines[i].strip():
            i += 1
        if i >= len(lines) or not lines[i].startswith("/&"):
            found = _show(lines[i].strip()) if i < len(lines) else "end of file"
            raise _fail(
                name,
                f"expected the '/&  ----------  End of data for channel' line, found {found}",
                min(i + 1, len(lines)),
            )
        i += 1
        channels.append(_V2Channel(header, _v2_component(header), _v2_description(header), blocks))
    if not channels:
        raise InputError(f"{name}: no V2 channel found")
    return channels


def read_v2(path: str | os.PathLike[str]) -> list[Record]:
    """Read the acceleration channels of a CSMIP/CGS V2 corrected-record file.

    Parameters
    ----------
    path : str or path-like
        The ``.v2`` file.

    Returns
    -------
    list of Record
        One record per channel, in file order, accelerations in m/s^2. The
        component is the header's ``Chan N:`` text (e.g. ``"180 Deg"``, ``"Up"``).

    Raises
    ------
    InputError
        For any malformed file: missing or malformed block descriptor, a
        field that is not a number, a block shorter than announced, a missing
        end-of-channel line.
    """
    txt = _load(path)
    return _records_from_v2(txt)


def _records_from_v2(txt: _Text) -> list[Record]:
    out = []
    for ch in _parse_v2(txt):
        acc = ch.blocks["accel"]
        out.append(
            Record(
                accel=acc.values * _CANONICAL[acc.units][0],
                dt=acc.dt,
                source=txt.name,
                component=ch.component,
                units=acc.units,
                description=ch.description,
                header=ch.header,
            )
        )
    return out


def read_v2_series(path: str | os.PathLike[str]) -> list[dict]:
    """Read acceleration, velocity and displacement of every channel of a V2 file.

    Parameters
    ----------
    path : str or path-like
        The ``.v2`` file.

    Returns
    -------
    list of dict
        One dict per channel with keys ``"accel"`` (m/s^2), ``"vel"`` (m/s),
        ``"disp"`` (m) as float64 arrays, ``"dt"`` (s) and ``"component"``.

    Raises
    ------
    InputError
        As :func:`read_v2`.
    """
    txt = _load(path)
    out = []
    for ch in _parse_v2(txt):
        b = ch.blocks
        out.append(
            {
                "accel": b["accel"].values * _CANONICAL[b["accel"].units][0],
                "vel": b["veloc"].values * _CANONICAL[b["veloc"].units][0],
                "disp": b["displ"].values * _CANONICAL[b["displ"].units][0],
                "dt": b["accel"].dt,
                "component": ch.component,
            }
        )
    return out


# --------------------------------------------------------------------------- CSV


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
        The file: optional ``#`` comment lines, a header row, then numeric rows.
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
    given = _accel_unit_arg(name, units)
    i = 0
    while i < len(lines) and (not lines[i].strip() or lines[i].lstrip().startswith("#")):
        i += 1
    if i >= len(lines):
        raise InputError(f"{name}: no header row (expected e.g. 't_s,accel_g')")
    head_no = i + 1
    cols = _split_csv(name, lines[i], head_no)
    header = tuple(lines[: i + 1])
    comments = [ln.strip().lstrip("#").strip() for ln in lines[:i] if ln.strip()]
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
    data = np.asarray(rows, dtype=np.float64)
    t = data[:, t_col]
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
    return [
        Record(
            accel=data[:, k] * _CANONICAL[col_units[k]][0],
            dt=dt,
            source=name,
            component=cols[k],
            units=col_units[k],
            description=comments[0] if comments else "",
            header=header,
        )
        for k in acc_cols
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
