"""PEER's ``_SearchResults.csv``: the report the NGA-West2 web tool puts beside a download.

It is not a plain table: a text header, then sections that each start with a title line
(`` -- Summary of Metadata of Selected Records --``, `` -- Scaled Spectra used in Search &
Scaling --``, `` -- Unscaled Horizontal & Vertical Spectra, as recorded --``), cells padded
with spaces, quoted fields with commas inside, and ``-----`` where a component is missing.
:func:`read_search_results` finds the sections by their titles and the columns by their
trimmed names (never by line numbers) and gives one :class:`PeerEntry` per record set (RSN),
with its catalogue metadata and its three file names.
"""

from __future__ import annotations

import csv
import io
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

from capaman_opt.errors import InputError
from capaman_opt.io import archive

METADATA_TITLE = "Summary of Metadata of Selected Records"
UNSCALED_TITLE = "Unscaled Horizontal & Vertical Spectra"
MISSING = "-----"  # PEER's cell for a component the record set does not have
_TITLE = re.compile(r"^\s*--\s*(.*?)\s*--\s*$")

# catalogue column -> (PEER's column name, type); the names are a contract of survey rows
COLUMNS: dict[str, tuple[str, type]] = {
    "rsn": ("Record Sequence Number", int),
    "earthquake": ("Earthquake Name", str),
    "year": ("Year", int),
    "station": ("Station Name", str),
    "magnitude": ("Magnitude", float),
    "mechanism": ("Mechanism", str),
    "rjb_km": ("Rjb (km)", float),
    "rrup_km": ("Rrup (km)", float),
    "vs30_mps": ("Vs30 (m/sec)", float),
    "peer_d5_75_s": ("5-75% Duration (sec)", float),
    "peer_d5_95_s": ("5-95% Duration (sec)", float),
    "peer_arias_mps": ("Arias Intensity (m/sec)", float),
    "peer_scale_factor": ("Scale Factor", float),
    "peer_lowest_usable_hz": ("Lowest Useable Frequency (Hz)", float),
}
FILE_COLUMNS = ("Horizontal-1 Acc. Filename", "Horizontal-2 Acc. Filename", "Vertical Acc. Filename")


@dataclass(frozen=True)
class PeerEntry:
    """One record set of PEER's search report.

    Attributes
    ----------
    rsn : the Record Sequence Number.
    files : the acceleration files (``.AT2``) of the set, horizontal 1, horizontal 2, vertical,
        without the components PEER marks missing.
    missing : the components PEER marks missing (``"horizontal-1"``, ``"horizontal-2"``, ``"vertical"``).
    meta : the catalogue columns (:data:`COLUMNS` keys) PEER gives, typed; a cell PEER leaves
        empty or as ``-`` is None.
    line : the line of the report the entry comes from (1-based).
    """

    rsn: int
    files: tuple[str, ...]
    missing: tuple[str, ...] = ()
    meta: dict[str, object] = field(default_factory=dict)
    line: int = 0


def _sections(text: str) -> dict[str, tuple[int, list[str]]]:
    """Title -> (line number of its first body line, its body lines up to the next blank line)."""
    lines = text.splitlines()
    out: dict[str, tuple[int, list[str]]] = {}
    for i, ln in enumerate(lines):
        m = _TITLE.match(ln)
        if not m:
            continue
        body: list[str] = []
        for ln2 in lines[i + 1 :]:
            if not ln2.strip():
                break
            body.append(ln2)
        out[m.group(1)] = (i + 2, body)
    return out


def _typed(value: str, kind: type, path: Path, line: int, column: str) -> object:
    v = value.strip()
    if v in ("", "-", MISSING):
        return None
    if kind is str:
        return v
    try:
        x = kind(float(v)) if kind is int else float(v)
    except ValueError:
        raise InputError(f"{column!r}: expected a number, got {v!r}", file=str(path), line=line) from None
    return x if kind is int or math.isfinite(x) else None


def read_search_results(path: str | Path, text: str | None = None) -> list[PeerEntry]:
    """The record sets of a PEER ``_SearchResults.csv`` (a file or a zip's member; ``text``: its content).

    Raises InputError naming the file (and line) when the metadata section or one of its
    needed columns is missing, or a cell is not of its type.
    """
    path = Path(path)
    if text is None:
        try:
            text = archive.read_bytes(path).decode("utf-8-sig", errors="replace")  # a file, or a zip's member
        except OSError as e:
            raise InputError(f"cannot read it: {e.strerror or e}", file=str(path)) from None
    sections = _sections(text)
    meta = next((v for k, v in sections.items() if METADATA_TITLE.lower() in k.lower()), None)
    if meta is None or not meta[1]:
        raise InputError(f"no '-- {METADATA_TITLE} --' section: is this PEER's _SearchResults.csv?", file=str(path))
    first, body = meta
    rows = list(csv.reader(io.StringIO("\n".join(body)), skipinitialspace=True))
    head = [h.strip() for h in rows[0]]
    need = [COLUMNS["rsn"][0], *FILE_COLUMNS]
    absent = [c for c in need if c not in head]
    if absent:
        raise InputError(f"PEER's metadata has no column {absent[0]!r}", file=str(path), line=first)
    out = []
    for k, r in enumerate(rows[1:], start=first + 1):
        cells = dict(zip(head, (c.strip() for c in r), strict=False))
        rsn = _typed(cells.get(COLUMNS["rsn"][0], ""), int, path, k, COLUMNS["rsn"][0])
        if rsn is None:
            continue
        files, missing = [], []
        for col, name in zip(FILE_COLUMNS, ("horizontal-1", "horizontal-2", "vertical"), strict=True):
            f = cells.get(col, "").strip()
            if not f or f == MISSING:
                missing.append(name)
            else:
                files.append(f)
        data = {key: _typed(cells[col], kind, path, k, col) for key, (col, kind) in COLUMNS.items() if col in cells}
        out.append(PeerEntry(int(rsn), tuple(files), tuple(missing), data, k))
    return out
