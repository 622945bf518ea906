"""Survey files: the catalogue CSV, record files from paths, the rows folder (resumption), the outputs.

Catalogue CSV
    A header row, then one row per record file (or per channel of a multi-channel file)::

        set,file,axis[,component]
        elcentro_180,../records/RSN6_IMPVALL.I_I-ELC180.AT2,x
        fortuna,ce89486SampleInput.v2,x y z

    ``set``: the set id; the rows of one set (one station and event) are checked
    together, in the order given (they need not be adjacent). ``file``: the record file,
    relative to the catalogue's folder unless absolute. ``axis``: x, y or z (or ``-`` to
    skip the file); for a multi-channel file (V2, CSV) either one axis per channel
    separated by blanks or ';' (``x y z``), or one row per channel naming it in the
    optional ``component`` column (e.g. ``90 Deg``). An empty axis on every row of a set
    maps its components by name (horizontals on x then y, vertical on z). Header names
    are case-insensitive; other columns are ignored; blank lines and lines starting with
    ``#`` are skipped. A malformed catalogue is refused (file:line); a file it names
    that is missing or unreadable becomes that set's error row.
Record paths
    Files are taken as given (a missing one becomes an error row); folders give their
    files (not recursive), zips every file inside them (read without extracting), globs
    (``*``, ``?``, ``[``; ``**`` recursive) the matching files (:func:`expand`). Records are
    the files whose names end in one of :data:`RECORD_SUFFIXES`; PEER's search report
    (``_SearchResults.csv``) is the download's catalogue, its VT2/DT2 files companions of
    the AT2 records; other files are named once and skipped.
Resumption
    The **run key** hashes what decides every row's answer: the problem file's text, the
    options (scales, axes, units, rate, home, window, search), and the package version.
    A row's key hashes the run key with its set (id, channels, axes, and each file's path
    and SHA-256). Each finished row is ``DIR/rows/<row key>.json``, written atomically;
    a later run reuses exactly the rows whose keys it computes again, so changed
    arguments or files never reuse a row, and rows of other runs are left alone. Rows
    that failed on their input (an unreadable file, a bad set) are answers and reused;
    rows whose task raised an unexpected exception or killed two workers (``killed``)
    are computed again, since their cause may not recur.
Outputs
    ``DIR/survey.csv`` (columns ``survey.engine.COLUMNS``, floats at 17 significant
    digits, booleans ``true``/``false``, empty cells where there is no value; never NaN)
    and ``DIR/survey.json``, both written atomically.
"""

from __future__ import annotations

import csv
import glob
import hashlib
import io
import json
import math
import os
from collections import OrderedDict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from capaman_opt.errors import InputError
from capaman_opt.io import archive
from capaman_opt.io.export import atomic_open, write_json
from capaman_opt.survey.sets import COLUMNS, Component, FileInfo, RecordSet, RunSpec

RECORD_SUFFIXES = (".at2", ".v2", ".acc", ".csv")
COMPANION_SUFFIXES = (".vt2", ".dt2")  # PEER's velocity and displacement beside an AT2: never a row
SEARCH_REPORT = "_searchresults.csv"  # PEER's search report beside a download
_REQUIRED = ("set", "file", "axis")
_AXES = ("x", "y", "z", "-")


# --------------------------------------------------------------------------- catalogue
def _rows(path: Path) -> Iterable[tuple[int, list[str]]]:
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise InputError("no such catalogue file", file=str(path)) from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"cannot read the catalogue ({e})", file=str(path)) from None
    reader = csv.reader(io.StringIO(text))
    try:
        for cells in reader:
            line = reader.line_num
            if not cells or all(not c.strip() for c in cells) or cells[0].lstrip().startswith("#"):
                continue
            yield line, [c.strip() for c in cells]
    except csv.Error as e:
        raise InputError(f"not a valid CSV ({e})", file=str(path), line=reader.line_num) from None


def _axes_cell(cell: str, path: Path, line: int) -> tuple[str, ...]:
    items = tuple(a.lower() for a in cell.replace(";", " ").split())
    for a in items:
        if a not in _AXES:
            raise InputError(f"unknown axis {a!r}; expected x, y, z or '-'", file=str(path), line=line, key="axis")
    return items


def read_catalogue(path: str | os.PathLike[str]) -> list[RecordSet]:
    """The record sets of a catalogue CSV (see the module docstring for the format).

    Raises
    ------
    InputError naming the file, line and column: no header, a missing required column,
    an empty set or file, an unknown axis, a set mixing given and empty axes, an axis
    used twice in a set, a file (channel) listed twice in a set.
    """
    p = Path(path)
    rows = iter(_rows(p))
    try:
        hline, header = next(rows)
    except StopIteration:
        raise InputError("empty catalogue: expected a header row 'set,file,axis'", file=str(p)) from None
    cols = [h.lower() for h in header]
    for need in _REQUIRED:
        if need not in cols:
            raise InputError(
                f"missing column {need!r}; the header must name set, file and axis (component optional), "
                f"got {','.join(header)}", file=str(p), line=hline,
            )  # fmt: skip
    ix = {c: cols.index(c) for c in (*_REQUIRED, "component") if c in cols}
    sets: OrderedDict[str, list[tuple[int, Component]]] = OrderedDict()
    for line, cells in rows:
        cells = cells + [""] * (len(cols) - len(cells))
        sid, f = cells[ix["set"]], cells[ix["file"]]
        chan = cells[ix["component"]] if "component" in ix and cells[ix["component"]] else None
        for name, v in (("set", sid), ("file", f)):
            if not v:
                raise InputError(f"empty {name}", file=str(p), line=line, key=name)
        axes = _axes_cell(cells[ix["axis"]], p, line)
        if chan is not None and len(axes) > 1:
            raise InputError("one axis for a named component", file=str(p), line=line, key="axis")
        full = Path(f) if Path(f).is_absolute() else p.parent / f
        sets.setdefault(sid, []).append((line, Component(str(full.resolve()), f, chan, axes)))
    if not sets:
        raise InputError("the catalogue lists no record file", file=str(p), line=hline)
    return [_check_set(sid, members, p) for sid, members in sets.items()]


def _check_set(sid: str, members: list[tuple[int, Component]], p: Path) -> RecordSet:
    given = [bool(c.axes) for _, c in members]
    if any(given) and not all(given):
        line = members[given.index(False) if given[0] else given.index(True)][0]
        raise InputError(f"set {sid!r} gives axes on some rows and not others", file=str(p), line=line, key="axis")
    seen_axes: set[str] = set()
    seen: set[tuple[str, str | None]] = set()
    for line, c in members:
        k = (c.file, c.channel)
        if k in seen or (c.file, None) in seen or (c.channel is None and any(s[0] == c.file for s in seen)):
            raise InputError(f"set {sid!r} lists {c.shown} twice", file=str(p), line=line, key="file")
        seen.add(k)
        for a in c.axes:
            if a != "-" and a in seen_axes:
                raise InputError(f"set {sid!r} maps two components to {a}", file=str(p), line=line, key="axis")
            seen_axes.add(a)
    if all(c.axes for _, c in members) and not seen_axes - {"-"}:
        raise InputError(f"set {sid!r} maps no component to an axis", file=str(p), line=members[0][0], key="axis")
    return RecordSet(sid, tuple(c for _, c in members), origin=f"{p}:{members[0][0]}")


# --------------------------------------------------------------------------- record files
@dataclass
class Download:
    """What a set of paths holds, as a user downloaded it (PEER folders and zips, record files).

    Attributes
    ----------
    records : (path the worker opens, path as shown) of each record file: AT2, V2, CSV, ACC.
    reports : (path, shown) of each PEER search report (``_SearchResults.csv``).
    companions : PEER's velocity and displacement files (``.VT2``, ``.DT2``) found beside the
        records: never a row (a DT2 feeds the check's comparison with PEER's displacement).
    skipped : other files, as shown: named once, never a row.
    """

    records: list[tuple[str, str]] = field(default_factory=list)
    reports: list[tuple[str, str]] = field(default_factory=list)
    companions: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)


def _kind(name: str) -> str:
    low = name.lower()
    if low.endswith(SEARCH_REPORT):
        return "report"
    if low.endswith(COMPANION_SUFFIXES):
        return "companion"
    return "record" if low.endswith(RECORD_SUFFIXES) else "other"


def expand(paths: Sequence[str], base: Path | None = None) -> Download:
    """What files, folders, zips and globs hold, in order (:class:`Download`).

    Relative paths are relative to ``base`` (default: the current folder) and shown as given.
    A folder gives its files (not recursive), a zip every file inside it (named
    ``download.zip/member``, read without extracting), a glob the matching files. Files are
    told apart by name: PEER's search report, its companions (VT2, DT2), records, and the rest
    (skipped). A file named explicitly that does not exist is kept as a record (its set becomes
    an error row); duplicates are dropped.
    """
    base = base or Path.cwd()
    found: OrderedDict[str, tuple[str, bool]] = OrderedDict()  # full -> (shown, named explicitly)
    for raw in paths:
        full = Path(raw) if Path(raw).is_absolute() else base / raw
        shown = raw if base == Path.cwd() or Path(raw).is_absolute() else str(Path(os.path.relpath(full)))
        if any(ch in raw for ch in "*?["):
            for f in sorted(glob.glob(str(full), recursive=True)):
                if Path(f).is_file():
                    found.setdefault(str(Path(f).resolve()), (os.path.relpath(f) if not Path(raw).is_absolute() else f,
                                                              False))  # fmt: skip
        elif full.is_dir():
            for f in sorted(full.iterdir()):
                if f.is_file() and not f.name.startswith("."):
                    found.setdefault(str(f.resolve()), (str(Path(shown) / f.name), False))
        else:
            found.setdefault(str(full.resolve()), (shown, True))
    out = Download()
    for full, (shown, named) in found.items():
        if full.lower().endswith(".zip") and Path(full).is_file():
            for m in archive.members(full):
                rel = m[len(full) + 1 :]
                _take(out, m, str(Path(shown) / rel), False)
        else:
            _take(out, full, shown, named)
    return out


def _take(out: Download, full: str, shown: str, named: bool) -> None:
    kind = _kind(Path(full).name)
    if kind == "report":
        out.reports.append((full, shown))
    elif kind == "companion":
        out.companions.append(shown)
    elif kind == "record" or named:  # each path once: ``expand`` took every file by its full path
        out.records.append((full, shown))
    elif not Path(full).name.startswith("."):
        out.skipped.append(shown)


def file_infos(files: Sequence[tuple[str, str]], units: str | None = None) -> list[FileInfo]:
    """Channel names and header line of each record file (to group them); a read error is kept, not raised."""
    from capaman_opt.io.records import read_record

    out = []
    for full, shown in files:
        try:
            recs = read_record(full, units=units)
        except InputError as e:
            out.append(FileInfo(full, shown, error=str(e)))
            continue
        desc = next((r.description for r in recs if r.description), "")
        out.append(FileInfo(full, shown, tuple(r.component for r in recs), desc))
    return out


# --------------------------------------------------------------------------- keys
def _sha(*parts: Any) -> str:
    h = hashlib.sha256()
    for p in parts:
        h.update(json.dumps(p, sort_keys=True, default=str).encode())
        h.update(b"\0")
    return h.hexdigest()


def run_key(spec_fields: dict, version: str) -> str:
    """The run key: SHA-256 of the problem text, the options and the package version (hex)."""
    return _sha(spec_fields, version)


def file_hash(path: str) -> str:
    """SHA-256 of a file's bytes (a zip member named as a path too), or ``"missing"`` / ``"unreadable"``."""
    h = hashlib.sha256()
    try:
        if archive.split(path) is not None:
            h.update(archive.read_bytes(path))
        else:
            with open(path, "rb") as fh:
                for chunk in iter(lambda: fh.read(1 << 20), b""):
                    h.update(chunk)
    except FileNotFoundError:
        return "missing"
    except OSError:
        return "unreadable"
    return h.hexdigest()


def row_key(spec: RunSpec, rset: RecordSet, hashes: dict[str, str]) -> str:
    """A row's key (24 hex digits): the run key, the set's id, channels, axes, files and their contents."""
    comps = [[c.file, c.shown, c.channel, list(c.axes), hashes.get(c.file, "")] for c in rset.components]
    return _sha(spec.key, rset.id, comps)[:24]


# --------------------------------------------------------------------------- rows folder
class RowStore:
    """``DIR/rows/<row key>.json``: one finished row per file, written atomically, read back by key."""

    def __init__(self, out: Path) -> None:
        self.dir = Path(out) / "rows"

    def path(self, key: str) -> Path:
        return self.dir / f"{key}.json"

    def load(self, key: str, run: str) -> dict | None:
        """The stored row of ``key`` made by run ``run`` (None: none, unreadable, another run, or to retry)."""
        try:
            doc = json.loads(self.path(key).read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None
        if not isinstance(doc, dict) or doc.get("key") != key or doc.get("run_key") != run:
            return None
        row = doc.get("row")
        if not isinstance(row, dict):
            return None
        # a failure of the input is the set's answer; an exception or a killed worker may not recur
        if row.get("status") == "ok" or (row.get("status") == "failed" and row.get("error_kind") == "input"):
            return row
        return None

    def save(self, key: str, run: str, row: dict) -> None:
        """Write one row (atomically: a killed survey leaves whole rows only)."""
        write_json(self.path(key), {"key": key, "run_key": run, "row": row})

    def count(self) -> int:
        """Row files in the folder (any run)."""
        return len(list(self.dir.glob("*.json"))) if self.dir.is_dir() else 0


# --------------------------------------------------------------------------- outputs
def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):  # float(): a NumPy scalar's repr names its type
        return repr(float(v)) if math.isfinite(v) else ""
    return str(v)


def write_survey_csv(path: Path, rows: Sequence[dict], columns: Sequence[str] = tuple(COLUMNS)) -> None:
    """survey.csv: one line per set, the ``columns`` in order (empty cells for no value), atomically."""
    with atomic_open(Path(path)) as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(columns)
        for r in rows:
            w.writerow([_cell(r.get(c)) for c in columns])


def read_survey_csv(path: Path) -> list[dict[str, str]]:
    """survey.csv back as dicts of strings (tests, plots of an earlier survey)."""
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def write_survey_json(path: Path, doc: dict) -> None:
    """survey.json (atomically; strict JSON: a NaN is written as null)."""
    write_json(Path(path), doc)
