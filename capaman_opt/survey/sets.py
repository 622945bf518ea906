"""Record sets and rows: what one task of a survey takes and gives back.

A **record set** is the components of one station and event, checked together (like one
``quake check`` with several records): from files grouped by their headers
(:func:`group_sets`, in the order of the files' paths) or from a catalogue (``io.catalogue``).
A **row** is a flat dict of the columns in :data:`COLUMNS`, SI with units in the names
(``survey.task`` makes it; :func:`base_row` and :func:`killed_row` are the rows of a set
before or without its check).
"""

from __future__ import annotations

import os
import re
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from capaman_opt.errors import InputError

AXES = ("x", "y", "z")

#: survey.csv columns, in order: name -> meaning. The first seven are the issue's contract.
#: Empty cells: no value (a failed row, a figure that does not exist, a search not run).
COLUMNS: dict[str, str] = {
    "record": "the set's record files, ';'-separated, as given (relative to the catalogue for a catalogue)",
    "set": "set id (catalogue's set column; else the file stem, or the stems' common prefix for a group)",
    "feasible": "true/false: every limit holds at the given scales (quake check's verdict, both grids)",
    "max_length_scale": "largest feasible length scale (time scale by the run's rule)",
    "binding_limit": "the limit that fails just above max_length_scale (at the smallest scale tried when none)",
    "min_time_scale": "fastest feasible time scale at the given length scale",
    "error": "empty, or why the row has no answer (unreadable file, bad set, no feasible length scale, ...)",
    "status": "ok (checked), failed (an error in the task), killed (the set killed two workers)",
    "event": "event, from the record header where it names one",
    "station": "station, from the record header where it names one",
    "components": "component names of the checked channels, ';'-separated",
    "axes": "axis of each checked component, ';'-separated",
    "npts": "samples checked (the shortest component, within the record window)",
    "dt_s": "record sample step (s)",
    "duration_s": "record time spanned by the samples checked, (npts - 1) dt (s)",
    "pga_mps2": "peak |ground acceleration| after processing, largest over the components (m/s^2)",
    "pgv_mps": "peak |ground velocity| after processing, largest over the components (m/s)",
    "pgd_m": "peak |ground displacement| after processing, largest over the components (m)",
    **{
        f"pg{q}_{a}_{u}": f"as pg{q}, the component on axis {a}"
        for a in AXES
        for q, u in (("a", "mps2"), ("v", "mps"), ("d", "m"))
    },
    "pga_raw_mps2": "peak |acceleration| of the record as read (m/s^2)",
    "pgv_raw_mps": "peak |velocity| of the record as read, integrated from rest without processing (m/s)",
    "pgd_raw_m": "peak |displacement| of the record as read, integrated twice without processing (m)",
    "pga_removed_pct": "100 (1 - pga / pga_raw): share of the peak acceleration processing removed (%)",
    "pgv_removed_pct": "100 (1 - pgv / pgv_raw) (%)",
    "pgd_removed_pct": "100 (1 - pgd / pgd_raw): mostly the drift of the uncorrected integral (%)",
    "length_scale": "length scale of the check (table / ground)",
    "time_scale": "time scale of the check (table time / record time)",
    "worst_limit": "the worst violated limit at the given scales (empty when feasible)",
    "peak_torque_Nm": "peak |crank torque| at the given scales, any crank: the record's demand, away from its "
    "unreachable spans and their approach (empty when the IK stopped before the record's end)",
    "peak_speed_degps": "peak |crank speed| at the given scales, away from the spans as peak_torque_Nm (deg/s)",
    "peak_stroke_m": "peak |prismatic stroke| at the given scales (m)",
    "approach_peak_torque_Nm": "peak |crank torque| on the approach to an unreachable span (empty without one)",
    "peak_rotation_deg": "largest platform rotation from home (deg): what parasitic_rotation_deg bounds",
    "rms_torque_Nm": "RMS crank torque over the record, largest crank (N m); continuous_torque_Nm bounds both",
    "rms_torque_d5_95_Nm": "RMS crank torque over the record's D5-95 window, largest crank (N m)",
    **{f"rms_torque{k}_Nm": f"RMS torque of crank {k} over the record (N m)" for k in (1, 2, 3)},
    **{f"rms_torque{k}_d5_95_Nm": f"RMS torque of crank {k} over the D5-95 window (N m)" for k in (1, 2, 3)},
    "stall_torque_needed_Nm": "least stall torque of the motor line at its no-load speed (only with a line)",
    "feasible_except_torque": "true when every limit but the torque limit holds at the given scales",
    "feasible_except_continuous": "true when every limit but the continuous (RMS) torque limit holds",
    "feasible_except_speed": "true when every limit but the speed limit holds",
    "feasible_except_line": "true when every limit but the motor line holds (empty without a line)",
    "feasible_any_motor": "true when every limit but torque (peak and continuous), speed and the motor line holds",
    "time_binding_limit": "the limit that fails just below min_time_scale",
    "max_length_scale_is_bound": "true when max_length_scale is the search's upper bound (feasible there: at least it)",
    "min_time_scale_is_bound": "true when min_time_scale is the search's lower bound (feasible there: at most it)",
    "notes": "what the row should be read with: a component PEER lists as missing, a DOWN channel flipped up",
    # the catalogue's columns (PEER's _SearchResults.csv where the download has one; rsn also from the file names)
    "rsn": "PEER's Record Sequence Number",
    "earthquake": "earthquake name (PEER's catalogue)",
    "year": "year of the earthquake (PEER's catalogue)",
    "magnitude": "moment magnitude (PEER's catalogue)",
    "mechanism": "fault mechanism (PEER's catalogue)",
    "rjb_km": "Joyner-Boore distance (km, PEER's catalogue)",
    "rrup_km": "rupture distance (km, PEER's catalogue)",
    "vs30_mps": "Vs30 of the station (m/s, PEER's catalogue)",
    "peer_d5_95_s": "PEER's listed 5-95 % significant duration (s): the larger horizontal's, as recorded",
    "peer_arias_mps": "PEER's listed Arias intensity (m/s): the larger horizontal's, rounded to 0.1",
    "peer_scale_factor": "PEER's scale factor of the download (1 for unscaled records)",
    # the package's intensity measures of the set: each the larger horizontal's (PEER's rule)
    "arias_mps": "Arias intensity of the record as read (m/s)",
    "d5_75_s": "5-75 % significant duration of the record as read (s)",
    "d5_95_s": "5-95 % significant duration of the record as read (s)",
    "cav_mps": "cumulative absolute velocity of the record as read (m/s)",
    "arias_processed_mps": "Arias intensity after processing, in the checked window (m/s)",
    "d5_95_processed_s": "5-95 % significant duration after processing, in the checked window (s)",
    "cav_processed_mps": "cumulative absolute velocity after processing, in the checked window (m/s)",
}


# --------------------------------------------------------------------------- sets
@dataclass(frozen=True)
class Component:
    """One file of a record set.

    Attributes
    ----------
    file : path the worker opens (absolute).
    shown : the path as the user gave it (for the ``record`` column).
    channel : the channel to take from a multi-channel file (V2, CSV), None for all.
    axes : the axis of each channel taken ("x", "y", "z" or "-" to skip), or () for the default.
    """

    file: str
    shown: str
    channel: str | None = None
    axes: tuple[str, ...] = ()


@dataclass(frozen=True)
class RecordSet:
    """The components of one station and event, checked together; ``origin`` says where it was declared."""

    id: str
    components: tuple[Component, ...]
    origin: str = ""
    meta: tuple[tuple[str, Any], ...] = ()  # catalogue columns (COLUMNS keys) known before the check
    notes: tuple[str, ...] = ()  # what the row should be read with (a missing component, ...)

    @property
    def files(self) -> list[str]:
        """The distinct files, in order."""
        return list(dict.fromkeys(c.file for c in self.components))

    @property
    def record(self) -> str:
        """The ``record`` column: the files as given, ';'-separated."""
        return ";".join(dict.fromkeys(c.shown for c in self.components))


@dataclass(frozen=True)
class FileInfo:
    """What the client learnt about one record file, to group files into sets.

    ``components`` are the channel names; ``error`` says why the file could not be read
    (it then forms a set alone and its task reports the error).
    """

    file: str
    shown: str
    components: tuple[str, ...] = ()
    description: str = ""
    error: str = ""


_DATE = re.compile(r"\b\d{1,4}[/-]\d{1,2}[/-]\d{1,4}\b")
_TIME = re.compile(r"\d{1,2}:\d{2}(:\d{2}(\.\d+)?)?|\d{4}")
_V2 = re.compile(r"^Rcrd of (.*?\d{1,2}:\d{2}\S*(?:\s+[A-Z]{2,4})?)\s*,\s*(.+)$")


def event_station(description: str, component: str = "") -> tuple[str, str]:
    """(event, station) from a record's header line, or ("", "") when it names neither.

    PEER NGA (``Imperial Valley-02, 5/19/1940, El Centro Array #9, UP``), older PEER
    (``BORREGO MOUNTAIN 04/09/68 0230, EL CENTRO ARRAY #9, 180 (USGS STATION 117)``)
    and CSMIP V2 (``Rcrd of <time>, <station>``: the event is named by its time). The
    comma-separated parts lose the component (last part), dates and times; the first
    part left is the event, the last the station. A line with '=' (a note) names none.
    """
    d = " ".join(description.split())
    if not d or "=" in d:
        return "", ""
    m = _V2.match(d)
    if m:
        return m.group(1).strip(), m.group(2).strip()
    parts = [p.strip() for p in d.split(",") if p.strip()]
    comp = component.strip().lower()
    if len(parts) > 1 and comp and parts[-1].lower().startswith(comp):
        parts = parts[:-1]
    parts = [p for p in parts if not (_DATE.fullmatch(p) or _TIME.fullmatch(p))]
    if len(parts) < 2:
        return "", ""
    event = _DATE.sub("", parts[0])
    event = re.sub(rf"(\s+(?:{_TIME.pattern}))+$", "", event).strip()
    return event or parts[0], parts[-1]


def _stem(path: str) -> str:
    return Path(path).stem or Path(path).name


def unique_id(name: str, taken: set[str]) -> str:
    base, k = name, 2
    while name in taken:
        name, k = f"{base}-{k}", k + 1
    taken.add(name)
    return name


def group_sets(infos: Sequence[FileInfo], by: str = "station", taken: set[str] | None = None) -> list[RecordSet]:
    """Record sets from files: one station and event's files together (``by="station"``), or one per file.

    Files group when they sit in the same folder and their headers name the same event
    and station (:func:`event_station`); a file whose header names neither, or that
    could not be read, is a set alone. The files are taken in the order of their paths,
    whatever order they were given in, so that the sets, their ids and their components'
    order do not depend on it: sets come in the order of their first file; a set's id is
    its file's stem, or the stems' common prefix (trailing separators cut), made unique in
    that order (and from the ids in ``taken``, which it extends). Every channel of every file is
    taken, on the default axes (or the run's ``axes``).
    """
    if by not in ("station", "file"):
        raise InputError(f"unknown grouping {by!r}; expected 'station' or 'file'", key="group")
    infos = sorted(infos, key=lambda f: (f.file, f.shown))
    groups: OrderedDict[Any, list[FileInfo]] = OrderedDict()
    for i, f in enumerate(infos):
        ev, st = event_station(f.description, f.components[0] if f.components else "") if not f.error else ("", "")
        key: Any = (str(Path(f.file).parent), ev.lower(), st.lower()) if (by == "station" and ev and st) else i
        groups.setdefault(key, []).append(f)
    taken = set() if taken is None else taken
    out = []
    for members in groups.values():
        name = set_name([m.shown for m in members], members[0].description)
        comps = tuple(Component(m.file, m.shown) for m in members)
        out.append(RecordSet(unique_id(name, taken), comps, origin="files", meta=rsn_meta([m.shown for m in members])))
    return out


_RSN = re.compile(r"^RSN(\d+)_", re.I)


def rsn_meta(shown: Sequence[str]) -> tuple[tuple[str, Any], ...]:
    """``(("rsn", n),)`` when every file is named as PEER names its files (``RSN<n>_...``) with one n."""
    found = {m.group(1) for m in (_RSN.match(Path(f).name) for f in shown) if m}
    named = all(_RSN.match(Path(f).name) for f in shown)
    return (("rsn", int(found.pop())),) if named and len(found) == 1 else ()


def set_name(shown: Sequence[str], description: str = "") -> str:
    """A set's id: its file's stem, or the stems' common prefix (trailing separators cut); the header's
    event and station when that prefix is too short to name anything."""
    stems = [_stem(f) for f in shown]
    name = os.path.commonprefix(stems).rstrip("-_. ") if len(stems) > 1 else stems[0]
    if len(name) < 3:
        ev, st = event_station(description)
        name = re.sub(r"[^A-Za-z0-9_.\-]+", "_", f"{ev}_{st}").strip("_") or stems[0]
    return name


# --------------------------------------------------------------------------- the run
@dataclass(frozen=True)
class RunSpec:
    """What every task of one survey shares (small and picklable: it travels with each task).

    ``cli``: the CLI options as typed, ``(name, value)`` pairs named as the fields of
    ``io.quake_problem.Options`` (strings, None when not given; the flags as booleans), those
    not given taking Options' defaults; ``problem_text`` is the problem file without its
    ``[survey]`` table, ``problem_file`` its path (named in messages). ``key`` is the run key.
    """

    key: str
    problem_text: str | None = None
    problem_file: str | None = None
    cli: tuple[tuple[str, Any], ...] = ()

    def options(self, files: list[str], problem: str | None) -> Any:
        """``io.quake_problem.Options`` for these record files and problem path."""
        from capaman_opt.io.quake_problem import Options

        return Options(records=files, problem=problem, **dict(self.cli))


def base_row(rset: RecordSet, status: str = "", error: str = "") -> dict:
    """The row of a set before (or without) its check: every column empty but record and set."""
    row: dict[str, Any] = dict.fromkeys(COLUMNS)
    row.update(record=rset.record, set=rset.id, status=status, error=error)
    row.update({k: v for k, v in rset.meta if k in COLUMNS})
    if rset.notes:
        row["notes"] = "; ".join(rset.notes)
    comps = [c.channel for c in rset.components if c.channel]
    if comps:
        row["components"] = ";".join(comps)
    return row


def killed_row(rset: RecordSet, message: str) -> dict:
    """The row of a set whose task killed two workers (Dask's ``KilledWorker``)."""
    row = base_row(rset, "killed", f"the set killed two workers (out of memory, or a crash): {message}")
    row.update(elapsed_s=None, worker=None, error_kind="killed")
    return row
