"""Entries of the disk caches (``io.processed``, ``io.rooms``): pickles read back when they can be,
written atomically, the least recently used beyond a bound removed."""

from __future__ import annotations

import os
import pickle
from pathlib import Path
from typing import Any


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
