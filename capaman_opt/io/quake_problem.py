"""Reading a quake run: the ``[quake]``, ``[quake.fit]`` and ``[processing]`` tables, CLI options, records.

``read(options)`` resolves the CLI options (they win), the problem file and the defaults
into a ``quake.runs.QuakeJob``; errors name the file, line, table and key (domain objects
raise ``InputError`` with table and key as fields; ``Section.locate`` places them).

``[quake]``
    ``records`` (list of paths, relative to the problem file), ``units`` (for CSV
    records without units), ``axes`` (list or "x,y,z"; "-" skips a component),
    ``length_scale`` (1.0), ``time_scale`` (sqrt(length_scale)), ``amplitude_scale``
    (instead of length_scale), ``home_alpha_deg`` (one or three numbers; default:
    chosen), ``rate_hz`` (solve rate; default the record's samples), ``record_window_s``
    ([start, end] of record time), ``ik_cond_max`` (1000), ``search`` (true: compute
    max_length_scale and min_time_scale), ``scale_tol`` (1e-3), ``ramp`` (true),
    ``ramp_max_accel_fraction`` (0.1: the ramp's platform |accel| per axis / the record's PGA there),
    ``allow_singular_home`` (false: a home at, beyond or too near the alpha = 90 deg
    singularity is refused, ``quake.home.singular_home``), and a
    ``[quake.fit]`` sub-table for ``fit`` (the fields of ``FitSettings``;
    ``drift_bound_m = false`` for no bound; ``[quake.fit.ipopt]`` passes IPOPT options).
``[processing]``
    The fields of ``processing.ProcessingSettings``; ``"off"`` for a step that is off.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from capaman_opt.errors import InputError
from capaman_opt.ground_motion.processing import ProcessingSettings
from capaman_opt.ground_motion.record import Record
from capaman_opt.io import problem_file, processed, rooms
from capaman_opt.io.problem_file import Problem, Section
from capaman_opt.io.records import read_peer_series, read_record
from capaman_opt.model.model import Model
from capaman_opt.model.params import Robot
from capaman_opt.quake.defaults import DEFAULT_LIMITS, IK_COND_MAX, SCALE_TOL
from capaman_opt.quake.fit import FitSettings
from capaman_opt.quake.fit.settings import BOUNDS
from capaman_opt.quake.ground import parse_axes
from capaman_opt.quake.home import ALLOW_KEY, singular_home
from capaman_opt.quake.ramp import MAX_ACCEL_FRACTION
from capaman_opt.quake.runs import QuakeJob
from capaman_opt.quake.similitude import Similitude

QUAKE_KEYS = (
    "records", "units", "axes", "length_scale", "time_scale", "amplitude_scale", "home_alpha_deg",
    "rate_hz", "record_window_s", "ik_cond_max", "search", "scale_tol", "ramp", "ramp_max_accel_fraction", "fit",
    "allow_singular_home",
)  # fmt: skip
_OFF = ("off", "none", "null")


@dataclass
class Options:
    """The quake CLI's options, as typed (strings; None when not given)."""

    records: list[str]
    problem: str | None = None
    axes: str | None = None
    length_scale: str | None = None
    time_scale: str | None = None
    amplitude_scale: str | None = None
    units: str | None = None
    rate: str | None = None
    home_alpha_deg: str | None = None
    record_window: str | None = None
    no_search: bool = False
    allow_singular_home: bool = False


def cli_number(text: str | None, what: str, positive: bool = True) -> float | None:
    """A CLI number (None when not given); ``what`` names the option in errors."""
    if text is None:
        return None
    try:
        v = float(text)
    except ValueError:
        raise InputError(f"{what}: expected a number, got {text!r}") from None
    if not math.isfinite(v) or (positive and v <= 0):
        raise InputError(f"{what}: expected a finite number > 0, got {text!r}")
    return v


def cli_numbers(text: str, what: str, n: tuple[int, ...]) -> list[float]:
    """Comma- or blank-separated CLI numbers, ``n`` the counts allowed."""
    parts = [s for s in re.split(r"[,\s]+", text.strip()) if s]
    if len(parts) not in n:
        raise InputError(f"{what}: expected {' or '.join(map(str, n))} number(s), got {text!r}")
    return [cli_number(p, what, positive=False) for p in parts]  # type: ignore[misc]


def fit_settings(sec: Section) -> FitSettings:
    """``FitSettings`` from a ``[quake.fit]`` table.

    Every key is optional (defaults of ``FitSettings``); ``drift_bound_m = false`` removes
    the drift bound; ``[quake.fit.ipopt]`` passes IPOPT options through. Unknown keys are
    refused with the nearest valid name.

    Raises
    ------
    InputError naming the file, line and key.
    """
    d = FitSettings()
    kw: dict[str, Any] = {
        # typed here, ranged by FitSettings (its BOUNDS): each range declared once
        **{k: sec.number(k, getattr(d, k), integer=k == "max_iter") for k in BOUNDS if k != "drift_bound_m"},
        "end_at_rest": sec.boolean("end_at_rest", d.end_at_rest),
        "jit": sec.boolean("jit", d.jit),
    }
    if "drift_bound_m" in sec and sec.raw("drift_bound_m") is False:
        kw["drift_bound_m"] = None
    elif "drift_bound_m" in sec and isinstance(sec.raw("drift_bound_m"), bool):
        raise sec.error("drift_bound_m", "expected a positive bound (m), or false for no bound, got true")
    else:
        kw["drift_bound_m"] = sec.number("drift_bound_m", d.drift_bound_m)
    per = sec.array("periods_s", None, shape=(2,))
    if per is not None:
        if not 0 < per[0] < per[1]:
            raise sec.error("periods_s", f"expected [shortest, longest] with 0 < shortest < longest, got {per}")
        kw["periods_s"] = (float(per[0]), float(per[1]))
    kw["ipopt"] = sec.raw("ipopt", {})
    sec.finish()
    try:  # the ranges and the IPOPT table are FitSettings' own checks (settings.BOUNDS, nlp.ipopt_table)
        return FitSettings(**kw)
    except InputError as e:  # cross-field checks (e.g. overlap_s >= window_s): the error names its key
        raise sec.locate(e) from None


def processing_settings(problem: Problem | None) -> dict:
    """The ``[processing]`` table as ``ProcessingSettings`` fields (``"off"`` -> None), checked."""
    if problem is None or not problem.has("processing"):
        return {}
    names = [f.name for f in fields(ProcessingSettings)]
    sec = problem.section("processing", allowed=names)
    d: dict[str, Any] = {}
    for key in list(sec.data):
        if key not in names:
            continue
        v = sec.raw(key)
        if isinstance(v, str) and v.lower() in _OFF:
            v = None
        elif isinstance(v, list):
            v = [None if isinstance(x, str) and x.lower() in _OFF else x for x in v]
        d[key] = v
    sec.finish()
    try:
        ProcessingSettings.from_dict(d)
    except InputError as e:
        raise sec.locate(e) from None
    except TypeError as e:
        raise sec.error(None, f"bad value ({e})") from None
    return d


def peer_series(records: list[Record]) -> dict[str, dict]:
    """PEER's processed displacement (a ``.DT2`` file beside an ``.AT2`` record), by record file.

    PEER NGA ships its processed displacement (cm) beside some records; the report compares
    the package's integrated displacement with it (``quake.report.peer_displacement``).
    """
    out: dict[str, dict] = {}
    for r in records:
        src = Path(r.source)
        if src.suffix.lower() != ".at2" or r.source in out:
            continue
        dt2 = next((p for p in (src.with_suffix(".DT2"), src.with_suffix(".dt2")) if p.is_file()), None)
        if dt2 is None:
            continue
        try:
            d2, dt, _ = read_peer_series(dt2)
        except InputError as e:
            out[r.source] = {"file": str(dt2), "error": str(e)}
            continue
        out[r.source] = {"file": str(dt2), "disp": d2, "dt": dt}
    return out


class _Quake:
    """The ``[quake]`` table (or none) with the CLI's values winning."""

    def __init__(self, problem: Problem | None) -> None:
        self.problem = problem
        self.sec = problem.section("quake", allowed=QUAKE_KEYS) if problem is not None else None
        path = problem.path if problem is not None else None
        self.base = path.parent if path is not None else Path.cwd()

    def has(self, key: str) -> bool:
        return self.sec is not None and key in self.sec

    def get(self, key: str, cli: Any, reader: str, **kw: Any) -> Any:
        """The CLI's value, else the table's (read with ``Section.<reader>``), else None."""
        if cli is not None:
            return cli
        return getattr(self.sec, reader)(key, **kw) if self.has(key) else None

    def records(self, opts: Options) -> tuple[list[str], list[Record]]:
        files: list[str] = list(opts.records or [])
        if not files and self.has("records"):
            raw = self.sec.raw("records")
            items = [raw] if isinstance(raw, str) else raw
            if not isinstance(items, list) or not items or not all(isinstance(x, str) for x in items):
                raise self.sec.error("records", f"expected a list of record file paths, got {raw!r}")
            files = [str(p if Path(p).is_absolute() else self.base / p) for p in items]
        if not files:
            raise InputError("no RECORD given (name record files, or give --problem with [quake] records)")
        units = self.get("units", opts.units, "string")
        records: list[Record] = []
        from_file = not opts.records
        for f in files:
            if from_file and not Path(f).is_file():  # name where it was written, and how it was resolved
                raise self.sec.error("records", f"{f}: file not found (paths are relative to the problem file)")
            records.extend(read_record(f, units=units))
        return files, records

    def axes(self, opts: Options) -> Any:
        if opts.axes is not None or not self.has("axes"):
            return opts.axes
        raw = self.sec.raw("axes")
        if not (isinstance(raw, str) or (isinstance(raw, list) and all(isinstance(x, str) for x in raw))):
            raise self.sec.error("axes", f'expected a list of axis names or "x,y,z", got {raw!r}')
        return raw

    def check_axes(self, axes: Any, opts: Options, records: list[Record]) -> None:
        """Refuse bad axes now, where they were written (the file's line, or --axes)."""
        if axes is None:
            return
        try:
            parse_axes(axes, len(records), [r.component for r in records])
        except InputError as e:
            if opts.axes is not None:
                raise InputError(e.message, key="--axes") from None
            raise self.sec.locate(e, "axes") from None

    def similitude(self, opts: Options) -> tuple[Similitude, float | None]:
        L = self.get("length_scale", cli_number(opts.length_scale, "--length-scale"), "number", positive=True)
        T = self.get("time_scale", cli_number(opts.time_scale, "--time-scale"), "number", positive=True)
        A = self.get("amplitude_scale", cli_number(opts.amplitude_scale, "--amplitude-scale"), "number", positive=True)
        if A is not None and L is not None:
            raise InputError("give either a length scale or an amplitude scale, not both")
        sim = Similitude(length_scale=1.0 if L is None else L, time_scale=T, amplitude_scale=A)
        sim.validate()
        return sim, None if (T is None and A is None) else sim.resolved_time_scale()

    def home(self, opts: Options) -> np.ndarray | None:
        if opts.home_alpha_deg is not None:
            v = cli_numbers(opts.home_alpha_deg, "--home-alpha-deg", (1, 3))
            return np.radians(np.broadcast_to(np.array(v, float), (3,)).copy())
        return np.radians(self.sec.vec3("home_alpha_deg")) if self.has("home_alpha_deg") else None

    def window(self, opts: Options) -> tuple[float, float] | None:
        if opts.record_window is not None:
            w = cli_numbers(opts.record_window, "--record-window", (2,))
            return (w[0], w[1])
        if self.has("record_window_s"):
            w = self.sec.array("record_window_s", shape=(2,))
            return (float(w[0]), float(w[1]))
        return None

    def check_home(self, kw: dict, opts: Options, model: Model) -> None:
        """Refuse a home at, beyond or too near the singularity now, where it was written (the file's
        line, or --home-alpha-deg), unless ``allow_singular_home``."""
        if kw["home"] is None or kw["allow_singular_home"]:
            return
        why = singular_home(model, kw["home"], kw["ik_cond_max"])
        if why is None:
            return
        if opts.home_alpha_deg is not None:
            raise InputError(why, key="--home-alpha-deg")
        raise self.sec.locate(InputError(why, table="quake", key="home_alpha_deg"))

    def fit(self) -> FitSettings | None:
        if not self.has("fit"):
            return None
        return fit_settings(Section(self.problem.source, "quake.fit", self.sec.raw("fit")))


def read(opts: Options, problem: Problem | None = None) -> QuakeJob:
    """Resolve the CLI options, the problem file and defaults (the CLI wins over ``[quake]``).

    ``problem``: the problem already parsed (e.g. from its text on a survey worker); else
    ``opts.problem`` is read. A mistyped ``[quake.fit]`` key is refused by ``quake check``
    too, not only at the next ``quake fit``.
    """
    if problem is None and opts.problem:
        problem = problem_file.load(opts.problem)
    q = _Quake(problem)
    files, records = q.records(opts)
    sim, time_rule = q.similitude(opts)
    kw: dict[str, Any] = {
        "axes": q.axes(opts),
        "similitude": sim,
        "time_rule": time_rule,
        "home": q.home(opts),
        "rate_hz": q.get("rate_hz", cli_number(opts.rate, "--rate"), "number", positive=True),
        "window": q.window(opts),
        "ramp": True if not q.has("ramp") else q.sec.boolean("ramp"),
        "ramp_accel_fraction": MAX_ACCEL_FRACTION if not q.has("ramp_max_accel_fraction")
        else q.sec.number("ramp_max_accel_fraction", positive=True, hi=1.0),
        "ik_cond_max": IK_COND_MAX if not q.has("ik_cond_max") else q.sec.number("ik_cond_max", positive=True),
        "search": (True if not q.has("search") else q.sec.boolean("search")) and not opts.no_search,
        "tol": SCALE_TOL if not q.has("scale_tol") else q.sec.number("scale_tol", positive=True, hi=0.5),
        "fit": q.fit(),
        "allow_singular_home": opts.allow_singular_home or (q.has(ALLOW_KEY) and bool(q.sec.boolean(ALLOW_KEY))),
    }
    if q.sec is not None:
        q.sec.finish()
    q.check_axes(kw["axes"], opts, records)
    kw["processing"] = processing_settings(problem)
    if problem is not None:
        if problem.limits.feedback_reserve:
            raise problem.source.error(
                "limits", "feedback_reserve", "a quake check judges the record against the full limits; the "
                "feedback reserve is for the tables optimise plans (remove the key here)",
            )  # fmt: skip
        limits, source = problem.limits, "problem" if problem.limits.given else "default"
        model = Model(problem.robot, problem.payload, problem.load)
        name, export_rate, as_dict = problem.name, problem.export.rate_hz, problem.to_dict()
    else:
        limits, source, model = DEFAULT_LIMITS, "default", Model(Robot())
        export_rate, as_dict = problem_file.ExportSettings().rate_hz, None
        name = "quake_" + re.sub(r"[^A-Za-z0-9_.\-]+", "_", Path(files[0]).stem)
    q.check_home(kw, opts, model)
    return QuakeJob(
        name=name, records=records, model=model, limits=limits, limits_source=source, export_rate_hz=export_rate,
        problem=as_dict, peer=peer_series(records), processed=processed.prepare, home_resolver=rooms.resolve_home, **kw,
    )  # fmt: skip
