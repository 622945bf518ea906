"""Entries of the disk caches (``io.processed``, ``io.rooms``): pickles read back when they can be,
written atomically, the least recently used beyond a bound removed, keyed by :func:`code_key`."""

from __future__ import annotations

import functools
import hashlib
import os
import pickle
from pathlib import Path
from types import ModuleType
from typing import Any

from capaman_opt import __version__


@functools.cache
def code_key(*modules: ModuleType) -> str:
    """A hash of the package version and of the code that computes a cached value.

    Parameters
    ----------
    modules : the modules whose result is cached: each of this package counts by its source,
        one of another package with a ``__version__`` (e.g. casadi) by that version.

    Returns
    -------
    A hex digest: an entry keyed by it is not read back once any of that code changes.
    """
    h = hashlib.sha256(__version__.encode())
    for mod in modules:
        version = getattr(mod, "__version__", None)
        h.update(b"\0")
        h.update(f"{mod.__name__} {version}".encode() if isinstance(version, str) else Path(mod.__file__).read_bytes())
    return h.hexdigest()


def load_entry(path: Path) -> Any:
    """A cache entry (a pickle), marked recently used; None when it is missing or cannot be read
    (another version, a truncated file): the caller computes it again."""
    try:
        with open(path, "rb") as fh:
            value = pickle.load(fh)
        os.utime(path)  # recently used: kept by the pruning
        return value
    except (OSError, pickle.UnpicklingError, EOFError, AttributeError, ImportError, TypeError, ValueError):
        return None


def store_entry(path: Path, value: Any, keep: int) -> None:
    """Write a cache entry atomically and remove the oldest beyond ``keep`` in its folder; a cache
    that cannot be written is no error."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        with open(tmp, "wb") as fh:
            pickle.dump(value, fh, protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(tmp, path)
        entries = sorted(path.parent.glob("*.pkl"), key=lambda p: p.stat().st_mtime)
        for old in entries[:-keep]:
            old.unlink(missing_ok=True)
    except OSError:
        pass
