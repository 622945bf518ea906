"""Problem files (TOML) -> typed objects, with errors that name the file, line and key.

A problem file has the tables ``[robot]``, ``[payload]``, ``[load]``, ``[motion]``,
``[limits]``, ``[export]`` (read here) and the tables of the problem modules
(``[path]``, ``[objective]``, ``[timing]``, ``[solver]``, ``[quake]``,
``[processing]``), which those modules read through ``Problem.section`` so that
every key is checked the same way: an unknown key is refused with the nearest
valid one suggested.
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Iterable
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from capaman_opt.errors import InputError, suggest
from capaman_opt.io.crank_table import read_crank_table
from capaman_opt.limits import FILE_KEYS, RESERVE_KEY, Limits
from capaman_opt.model.params import Load, Payload, Robot
from capaman_opt.motion import Cubic, MotionLaw, Quintic, Sine, Table

DEG = math.pi / 180.0
TOP_LEVEL = (
    "name", "description", "robot", "payload", "load", "motion", "limits", "export",
    "path", "objective", "timing", "solver", "quake", "processing", "playback", "drive", "survey", "excitation",
)  # fmt: skip
_REQUIRED = object()


class Source:
    """The text of a problem file, to point errors at lines."""

    def __init__(self, path: Path | None, text: str) -> None:
        self.path = path
        self.lines = text.splitlines()

    @property
    def label(self) -> str:
        """File name as shown in messages."""
        return str(self.path) if self.path else "<problem>"

    def line_of(self, table: str | None, key: str | None) -> int | None:
        """1-based line where ``key`` is set inside ``[table]`` (or the table header)."""
        current = None
        header_line = None
        for i, line in enumerate(self.lines, 1):
            s = line.strip()
            m = re.match(r"^\[\s*([A-Za-z0-9_.\-]+)\s*\]", s)
            if m:
                current = m.group(1)
                if current == table:
                    header_line = i
                if table is None and key is not None and current.split(".")[0] == key:
                    return i  # a top-level table named by the key
                continue
            if key and current == table and re.match(rf"^{re.escape(key)}\s*=", s):
                return i
        return header_line

    def error(self, table: str | None, key: str | None, message: str) -> InputError:
        """An InputError ``file:line: [table] key: message`` (the location as fields)."""
        return InputError(message, file=self.label, line=self.line_of(table, key), table=table, key=key)

    def locate(self, e: InputError, table: str | None = None, key: str | None = None) -> InputError:
        """The error ``e`` of a domain object, placed in this file (its own table and key win)."""
        table = e.table or table
        key = e.key or key
        return e.located(file=self.label, line=self.line_of(table, key), table=table, key=key)


class Section:
    """Typed, checked access to one table of a problem file.

    Every getter removes its key from the pending set; ``finish()`` refuses any
    key left over, suggesting the nearest valid name.
    """

    def __init__(self, src: Source, name: str, data: Any, allowed: Iterable[str] | None = None) -> None:
        if data is None:
            data = {}
        if not isinstance(data, dict):
            raise src.error(None, name, f"expected a table [{name}], got {type(data).__name__}")
        self.src, self.name, self.data = src, name, data
        self.allowed = set(allowed) if allowed is not None else None
        self.used: set[str] = set()

    def __contains__(self, key: str) -> bool:
        return key in self.data

    def error(self, key: str | None, message: str) -> InputError:
        """An InputError pointing at this table's key."""
        return self.src.error(self.name, key, message)

    def locate(self, e: InputError, key: str | None = None) -> InputError:
        """A domain object's error placed in this table (its own table and key win)."""
        return self.src.locate(e, self.name, key)

    def raw(self, key: str, default: Any = _REQUIRED) -> Any:
        """The value as parsed, or the default; a missing required key is an error."""
        self.used.add(key)
        if key in self.data:
            return self.data[key]
        if default is _REQUIRED:
            raise self.error(key, "missing (required)")
        return default

    def number(
        self,
        key: str,
        default: Any = _REQUIRED,
        *,
        positive: bool = False,
        nonnegative: bool = False,
        integer: bool = False,
        lo: float | None = None,
        hi: float | None = None,
    ) -> Any:
        """A float (or int) with optional range checks."""
        v = self.raw(key, default)
        if v is None or (v is default and key not in self.data):
            return v
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.error(key, f"expected a number, got {v!r}")
        if integer and not float(v).is_integer():
            raise self.error(key, f"expected a whole number, got {v!r}")
        v = int(v) if integer else float(v)
        if not math.isfinite(v):
            raise self.error(key, f"expected a finite number, got {v}")
        if positive and v <= 0:
            raise self.error(key, f"expected a positive number, got {v:g}")
        if nonnegative and v < 0:
            raise self.error(key, f"expected a number >= 0, got {v:g}")
        if lo is not None and v < lo:
            raise self.error(key, f"expected a number >= {lo:g}, got {v:g}")
        if hi is not None and v > hi:
            raise self.error(key, f"expected a number <= {hi:g}, got {v:g}")
        return v

    def string(self, key: str, default: Any = _REQUIRED, choices: Iterable[str] | None = None) -> Any:
        """A string, optionally one of ``choices``."""
        v = self.raw(key, default)
        if v is None or (v is default and key not in self.data):
            return v
        if not isinstance(v, str):
            raise self.error(key, f"expected a string, got {v!r}")
        if choices is not None:
            choices = list(choices)
            if v not in choices:
                raise self.error(
                    key,
                    f"{v!r} is not allowed; expected one of {', '.join(repr(c) for c in choices)}"
                    + suggest(v, choices),
                )
        return v

    def boolean(self, key: str, default: Any = _REQUIRED) -> Any:
        """true or false."""
        v = self.raw(key, default)
        if v is not None and not isinstance(v, bool):
            raise self.error(key, f"expected true or false, got {v!r}")
        return v

    def array(self, key: str, default: Any = _REQUIRED, shape: tuple[int | None, ...] | None = None) -> Any:
        """A numeric array; ``shape`` entries of None match any length."""
        v = self.raw(key, default)
        if v is None or (v is default and key not in self.data):
            return v
        try:
            a = np.array(v, dtype=float)
        except (TypeError, ValueError):
            raise self.error(key, f"expected numbers in a regular array, got {v!r}") from None
        if shape is not None and (
            a.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, a.shape, strict=False))
        ):
            want = " x ".join("n" if s is None else str(s) for s in shape)
            raise self.error(key, f"expected an array of shape {want}, got {list(a.shape) or 'a scalar'}")
        if not np.all(np.isfinite(a)):
            raise self.error(key, "expected finite numbers")
        return a

    def vec3(self, key: str, default: Any = _REQUIRED) -> Any:
        """Three numbers, or one number meaning the same for all three legs."""
        if key not in self.data:
            v = self.raw(key, default)
            return None if v is None else np.broadcast_to(np.asarray(v, float), (3,)).copy()
        v = self.data[key]
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            return np.full(3, self.number(key))
        return self.array(key, shape=(3,))

    def expect(self, allowed: Iterable[str]) -> None:
        """Declare the valid keys now, refusing unknown ones before any missing one is reported."""
        self.allowed = set(allowed)
        self.finish()

    def finish(self) -> None:
        """Refuse keys nobody read (or not in ``allowed``)."""
        allowed = self.allowed if self.allowed is not None else self.used
        for key in self.data:
            if key not in allowed:
                raise self.error(key, f"unknown key{suggest(key, allowed)}; valid keys: {', '.join(sorted(allowed))}")


@dataclass(frozen=True)
class ExportSettings:
    """Attributes
    ----------
    rate_hz : sampling rate of exported tables (Hz), default 1000.
    """

    rate_hz: float = 1000.0


@dataclass
class Problem:
    """A parsed problem file.

    Attributes
    ----------
    name : the problem's name (file stem by default), used for result folders.
    path : where it was read from (None for a problem built in code).
    robot, payload, load : model parameters.
    motion : the ``[motion]`` law, or None when the file has none.
    limits : the ``[limits]`` resolved (``Limits.resolved``): the package's defaults where the
        file gives no key (``limits.given`` is empty when it has no ``[limits]``).
    export : export settings.
    raw : the TOML document as parsed.
    source : the file text, for error locations.
    """

    name: str
    path: Path | None
    robot: Robot
    payload: Payload | None
    load: Load | None
    motion: MotionLaw | None
    limits: Limits
    export: ExportSettings
    raw: dict
    source: Source
    motion_options: dict = field(default_factory=dict)

    def section(self, name: str, allowed: Iterable[str] | None = None) -> Section:
        """A checked reader for one of the problem modules' tables."""
        return Section(self.source, name, self.raw.get(name), allowed)

    def has(self, name: str) -> bool:
        """True when the file has table ``name``."""
        return name in self.raw

    def to_dict(self) -> dict:
        """The problem as parsed, JSON-friendly (for summaries and crank-table records)."""
        return {
            "name": self.name,
            "file": str(self.path) if self.path else None,
            "robot": self.robot.to_dict(),
            "payload": self.payload.to_dict() if self.payload else None,
            "load": self.load.to_dict() if self.load else None,
            "motion": self.motion.describe() if self.motion else None,
            "limits": self.limits.to_file_dict(given_only=True) if self.limits.given else None,
            "export": {"rate_hz": self.export.rate_hz},
            "document": _jsonable(self.raw),
        }


def load(path: str | Path) -> Problem:
    """Read and validate a problem file.

    Parameters
    ----------
    path : a TOML file.

    Returns
    -------
    Problem. Raises InputError with ``file:line: [table] key: what was expected``.
    """
    p = Path(path)
    return loads(read_text(p), p)


def read_text(p: Path) -> str:
    """The text of a problem file, or an InputError naming it."""
    try:
        return p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"{p}: no such problem file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{p}: cannot read the problem file ({e})") from None


def loads(text: str, path: Path | None = None) -> Problem:
    """Parse problem-file text (see ``load``)."""
    src = Source(path, text)
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        line = getattr(e, "lineno", None)
        raise InputError(f"not valid TOML: {e}", file=src.label, line=line) from None
    for key in doc:
        if key not in TOP_LEVEL:
            raise src.error(None, key, f"unknown table or key{suggest(key, TOP_LEVEL)}; valid: {', '.join(TOP_LEVEL)}")
    name = doc.get("name", path.stem if path else "problem")
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_.\-]+", name):
        raise src.error(None, "name", f"expected a name of letters, digits, '_', '-', '.', got {name!r}")
    if "description" in doc and not isinstance(doc["description"], str):
        raise src.error(None, "description", "expected a string")
    robot = _robot(Section(src, "robot", doc.get("robot")))
    payload = _payload(Section(src, "payload", doc.get("payload"))) if "payload" in doc else None
    load_ = _load(Section(src, "load", doc.get("load"))) if "load" in doc else None
    limits = parse_limits(Section(src, "limits", doc.get("limits"))) if "limits" in doc else Limits.resolved(None)
    ex = Section(src, "export", doc.get("export"))
    export = ExportSettings(rate_hz=ex.number("rate_hz", 1000.0, positive=True))
    ex.finish()
    options: dict = {}
    motion = None
    if "motion" in doc:
        base = path.parent if path else Path.cwd()
        motion = parse_motion(Section(src, "motion", doc["motion"]), base, options)
    return Problem(name, path, robot, payload, load_, motion, limits, export, doc, src, options)


# ---------------------------------------------------------------------- tables
def _robot(sec: Section) -> Robot:
    sec.expect(f.name for f in fields(Robot))
    kw: dict[str, Any] = {}
    for f in fields(Robot):
        if f.name not in sec:
            continue
        if f.name == "platform_inertia_kgm2":
            kw[f.name] = _inertia(sec, f.name)
        elif isinstance(f.default, tuple):
            kw[f.name] = tuple(float(x) for x in sec.vec3(f.name))
        else:
            kw[f.name] = sec.number(f.name)
    sec.finish()
    try:
        return Robot(**kw)
    except InputError as e:
        raise sec.locate(e) from None


def _inertia(sec: Section, key: str) -> tuple:
    a = sec.array(key)
    if a.shape == (3,):
        a = np.diag(a)
    if a.shape != (3, 3):
        raise sec.error(key, f"expected 3 principal values or a 3x3 matrix, got shape {list(a.shape)}")
    return tuple(tuple(float(x) for x in row) for row in a)


def _payload(sec: Section) -> Payload:
    sec.expect(("mass_kg", "com_m", "inertia_kgm2"))
    mass = sec.number("mass_kg", nonnegative=True)
    com = sec.array("com_m", [0.0, 0.0, 0.0], shape=(3,))
    inertia = _inertia(sec, "inertia_kgm2") if "inertia_kgm2" in sec else ((0.0,) * 3,) * 3
    sec.finish()
    try:
        return Payload(mass, tuple(float(x) for x in com), inertia)
    except InputError as e:
        raise sec.locate(e) from None


def _load(sec: Section) -> Load:
    sec.expect(("force_N", "torque_Nm"))
    f = sec.array("force_N", [0.0, 0.0, 0.0], shape=(3,))
    n = sec.array("torque_Nm", [0.0, 0.0, 0.0], shape=(3,))
    sec.finish()
    return Load(tuple(float(x) for x in f), tuple(float(x) for x in n))


def parse_limits(sec: Section) -> Limits:
    """Read a ``[limits]`` table (user units) into Limits (SI).

    The keys the table gives stand; the package's defaults (``limits.DEFAULTS``: crank
    range, stroke, torque, speed and the structural limits) stand for the rest, marked as
    defaults so that every report says where each bound came from (``Limits.resolved``).
    """
    sec.expect([*(k for k, _ in FILE_KEYS.values()), RESERVE_KEY])
    d = {}
    for _name, (key, _f) in FILE_KEYS.items():
        if key in sec:
            d[key] = sec.number(key, positive=not key.startswith("alpha_"))
    if RESERVE_KEY in sec:
        d[RESERVE_KEY] = sec.number(RESERVE_KEY, nonnegative=True)
    sec.finish()
    if d.get("alpha_min_deg", -math.inf) >= d.get("alpha_max_deg", math.inf):
        raise sec.error(
            "alpha_min_deg", f"{d['alpha_min_deg']:g} deg must be below alpha_max_deg = {d['alpha_max_deg']:g} deg"
        )
    if ("stall_torque_Nm" in d) != ("no_load_speed_degps" in d):
        key = "stall_torque_Nm" if "stall_torque_Nm" in d else "no_load_speed_degps"
        raise sec.error(key, "the torque-speed line needs both stall_torque_Nm and no_load_speed_degps")
    try:
        return Limits.resolved(d)
    except InputError as e:  # a given key against a default (alpha_min_deg = 140 under 135)
        raise sec.locate(e) from None


MOTION_KEYS = {
    "cubic": ("law", "waypoints_deg", "times_s", "segment_bounds_s", "per_crank"),
    "quintic": ("law", "waypoints_deg", "times_s"),
    "sine": ("law", "offset_deg", "amplitude_deg", "freq_hz", "phase_deg", "duration_s"),
    "table": ("law", "file"),
}


def parse_motion(sec: Section, base: Path, options: dict) -> MotionLaw:
    """Read a ``[motion]`` table.

    ``times_s = "optimise"`` (cubic only) asks the timing module to choose the
    segment times: the law is then built with equal provisional times over
    ``duration_s`` or ``max_duration_s`` of ``[timing]`` and ``options["optimise_times"]``
    is set.
    """
    law = sec.string("law", choices=tuple(MOTION_KEYS))
    sec.expect(MOTION_KEYS[law])
    if law in ("cubic", "quintic"):
        w = sec.array("waypoints_deg", shape=(None, 3))
        if w.shape[0] < 2:
            raise sec.error("waypoints_deg", "expected at least two waypoints")
        times = sec.raw("times_s")
        if isinstance(times, str):
            if law != "cubic" or times.lower() not in ("optimise", "optimize"):
                raise sec.error("times_s", f'expected a list of times (s) or "optimise" (cubic law), got {times!r}')
            options["optimise_times"] = True
            if "segment_bounds_s" in sec:
                b = sec.array("segment_bounds_s", shape=(w.shape[0] - 1, 2))
                if np.any(b[:, 0] <= 0) or np.any(b[:, 1] < b[:, 0]):
                    raise sec.error("segment_bounds_s", "expected [min, max] pairs with 0 < min <= max (s)")
                options["segment_bounds_s"] = b
            options["per_crank"] = bool(sec.boolean("per_crank", False))
            t = np.linspace(0.0, 1.0, w.shape[0])  # provisional; the timing module rescales
        else:
            t = sec.array("times_s", shape=(w.shape[0],))
            if np.any(np.diff(t) <= 0):
                raise sec.error("times_s", f"times must increase, got {t.tolist()}")
        sec.finish()
        cls = Cubic if law == "cubic" else Quintic
        try:
            return cls(w * DEG, t, where="[motion]")
        except InputError as e:
            raise sec.locate(e) from None
    if law == "sine":
        vals = {k: sec.vec3(k) for k in ("offset_deg", "amplitude_deg", "freq_hz")}
        phase = sec.vec3("phase_deg", [0.0, 0.0, 0.0])
        dur = sec.number("duration_s", positive=True)
        sec.finish()
        try:
            return Sine(vals["offset_deg"] * DEG, vals["amplitude_deg"] * DEG, vals["freq_hz"], phase * DEG, dur)
        except InputError as e:
            raise sec.locate(e) from None
    # table
    rel = sec.string("file")
    sec.finish()
    fpath = (base / rel) if not Path(rel).is_absolute() else Path(rel)
    table = read_crank_table(fpath)
    return Table(table.t, table.alpha, source=table.source)


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if hasattr(x, "isoformat"):
        return x.isoformat()
    return x
