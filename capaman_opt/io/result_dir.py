"""A verb's output folder, replaced as a whole: the files of one result, never half of two.

Every verb writes its files into a hidden staging folder inside DIR (``.staging-<pid>-<rand>``)
through :func:`result_dir`. When the block ends normally the staged files replace the previous
result's files in DIR: those named in the previous result's manifest (:data:`MANIFEST`, a small
hidden JSON file listing the files of the last result), so a file of the old result that the new
one does not have (a crank table of an earlier feasible check, say) goes too; the manifest is then
rewritten. When the block raises, DIR is left as it was and the staging folder is removed. A file
that no manifest names (the user's, or a survey's ``rows/`` resume store) is never touched.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

MANIFEST = ".capaman_result.json"  # the files of the last result written into the folder
_STAGING = ".staging-"


def manifest_files(d: Path) -> list[str]:
    """The files of the last result written into ``d`` (its manifest), or [] without a readable manifest.

    Only plain names are taken (no folder part, no hidden name): a manifest edited by hand can
    never make the commit remove a file outside ``d``, or the manifest itself.
    """
    try:
        doc = json.loads((Path(d) / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return []
    files = doc.get("files") if isinstance(doc, dict) else None
    if not isinstance(files, list):
        return []
    return [f for f in files if isinstance(f, str) and f and Path(f).name == f and not f.startswith(".")]


@contextlib.contextmanager
def result_dir(d: Path) -> Iterator[Path]:
    """Stage a result's files in a hidden folder inside ``d``; on a normal exit, make them ``d``'s result.

    Parameters
    ----------
    d : the output folder (made if missing; may be ``.``).

    Yields
    ------
    The staging folder: write every file of the result there, by its final name.

    On a normal exit the staged files are moved into ``d`` (each a rename, on the same file
    system), the files of the previous result that this one lacks are removed, and the manifest
    is rewritten. On an exception (KeyboardInterrupt included) nothing in ``d`` changes.
    """
    d = Path(d)
    d.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f"{_STAGING}{os.getpid()}-", dir=d))
    try:
        yield staging
        _commit(d, staging)
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def _commit(d: Path, staging: Path) -> None:
    """Move the staged files into ``d`` and drop the previous result's other files."""
    new = sorted(p.name for p in staging.iterdir())
    old = manifest_files(d)
    # The manifest names both results while they are swapped: a crash part way leaves no file of
    # either that the next result would not know to replace.
    _write_manifest(d, sorted({*old, *new}))
    for name in new:
        os.replace(staging / name, d / name)
    for name in old:
        if name not in new:
            with contextlib.suppress(FileNotFoundError):
                (d / name).unlink()
    _write_manifest(d, new)


def _write_manifest(d: Path, files: list[str]) -> None:
    from capaman_opt.io.export import atomic_open

    with atomic_open(d / MANIFEST) as fh:
        fh.write(json.dumps({"files": files}, indent=1) + "\n")
