"""The problem file of a survey: the ``[survey]`` table, and the rest as the quake reader takes it.

``[survey]`` (every key optional; the CLI's RECORDS and ``--catalogue`` win)
    ``catalogue`` : a catalogue CSV (``io.catalogue``), relative to the problem file.
    ``records`` : record files, folders or globs, relative to the problem file.
    ``group`` : ``"station"`` (default: files of one folder, event and station form one
    set) or ``"file"`` (each file a set).
Without ``[survey]`` records nor a catalogue, the survey takes ``[quake] records`` (each
file its own set unless grouped). Everything else (``[limits]``, ``[processing]``,
``[quake]`` scales and axes, ``[robot]`` ...) means what it means for ``quake check``.

The quake reader ignores ``[survey]`` (a table of the problem-file format like any other).
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from capaman_opt.errors import InputError
from capaman_opt.io.problem_file import Section, Source, read_text

SURVEY_KEYS = ("catalogue", "records", "group")


@dataclass
class SurveyProblem:
    """A survey's problem file.

    Attributes
    ----------
    path : the file.
    text : its text, whole (the run key hashes it; the workers parse it).
    catalogue : the ``[survey] catalogue`` path, resolved, or None.
    records : ``[survey] records``, resolved against the problem's folder.
    group : ``[survey] group`` or None.
    quake_records : ``[quake] records``, resolved (the fallback record list).
    """

    path: Path
    text: str
    catalogue: Path | None = None
    records: list[str] = field(default_factory=list)
    group: str | None = None
    quake_records: list[str] = field(default_factory=list)


def _paths(sec: Section, key: str, base: Path) -> list[str]:
    raw = sec.raw(key, None)
    if raw is None:
        return []
    items = [raw] if isinstance(raw, str) else raw
    if not isinstance(items, list) or not items or not all(isinstance(x, str) and x for x in items):
        raise sec.error(key, f"expected a list of paths, got {raw!r}")
    return [x if Path(x).is_absolute() else str(base / x) for x in items]


def read(path: str | Path) -> SurveyProblem:
    """Read a survey's problem file (the ``[survey]`` table checked; the rest is the quake reader's).

    Raises
    ------
    InputError with file, line and key for a bad ``[survey]`` table or invalid TOML.
    """
    p = Path(path)
    text = read_text(p)
    src = Source(p, text)
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise InputError(f"not valid TOML: {e}", file=str(p), line=getattr(e, "lineno", None)) from None
    sec = Section(src, "survey", doc.get("survey"), allowed=SURVEY_KEYS)
    base = p.parent
    cat = sec.raw("catalogue", None)
    if cat is not None and (not isinstance(cat, str) or not cat):
        raise sec.error("catalogue", f"expected the path of a catalogue CSV, got {cat!r}")
    group = sec.string("group", None, choices=("station", "file"))
    out = SurveyProblem(
        p, text, catalogue=None if cat is None else (Path(cat) if Path(cat).is_absolute() else base / cat),
        records=_paths(sec, "records", base), group=group,
    )  # fmt: skip
    sec.finish()
    q = doc.get("quake")
    if isinstance(q, dict) and "records" in q:
        out.quake_records = _paths(Section(src, "quake", q), "records", base)
    return out
