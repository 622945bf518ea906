"""Shared parts of the record readers: units, text loading and number parsing (the ``Record`` they make is
``ground_motion.record``'s)."""

from __future__ import annotations

import os
import re
from dataclasses import dataclass

from capaman_opt.errors import InputError, suggest
from capaman_opt.io import archive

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
        data = archive.read_bytes(name)  # a plain file, or a member of a zip named as a path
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


