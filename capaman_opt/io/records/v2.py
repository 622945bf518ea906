"""CSMIP/CGS V2 corrected records."""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass

import numpy as np

from capaman_opt.errors import InputError
from capaman_opt.ground_motion.record import Record
from capaman_opt.io.records.base import (
    _CANONICAL,
    _canon_unit,
    _fail,
    _load,
    _number,
    _show,
    _Text,
    _value,
)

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
#: A V2 file is the agency's corrected record (filtered, baseline-corrected, with the velocity and
#: displacement it integrated; the uncorrected V1 has no such blocks and is not read as V2).
V2_PROCESSING = "CSMIP/CGS V2 corrected record"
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
    path : the ``.v2`` file.

    Returns
    -------
    One Record per channel, in file order, accelerations in m/s^2. The component is the
    header's ``Chan N:`` text (e.g. ``"180 Deg"``, ``"Up"``).

    Raises
    ------
    InputError for any malformed file: missing or malformed block descriptor, a field
    that is not a number, a block shorter than announced, a missing end-of-channel line.
    """
    return _records_from_v2(_load(path))


def _si(block: _V2Block) -> np.ndarray:
    """A block's values in SI (m/s^2, m/s, m)."""
    return block.values * _CANONICAL[block.units][0]


def _records_from_v2(txt: _Text) -> list[Record]:
    return [
        Record(_si(ch.blocks["accel"]), ch.blocks["accel"].dt, txt.name, ch.component, ch.blocks["accel"].units,
               ch.description, ch.header, V2_PROCESSING)  # fmt: skip
        for ch in _parse_v2(txt)
    ]


def read_v2_series(path: str | os.PathLike[str]) -> list[dict]:
    """Acceleration, velocity and displacement of every channel of a V2 file (raises as :func:`read_v2`).

    Returns
    -------
    One dict per channel: ``"accel"`` (m/s^2), ``"vel"`` (m/s), ``"disp"`` (m) as float64
    arrays, ``"dt"`` (s) and ``"component"``.
    """
    return [
        {"accel": _si(b["accel"]), "vel": _si(b["veloc"]), "disp": _si(b["displ"]), "dt": b["accel"].dt,
         "component": ch.component}  # fmt: skip
        for ch in _parse_v2(_load(path))
        for b in (ch.blocks,)
    ]
