"""Processed records cached on disk: a record checked again (other scales, limits, home) is not processed again.

``quake.ground.prepare`` (demean, baselines, taper, band-pass, integration, what the
processing removed) costs the import of scipy.signal (0.5-0.8 s) and the filtering of
every component, and its result depends only on the record samples, the axes, the
processing settings and the window. :func:`prepare` keys it by all of these, by the
source of the modules that compute it and by the package version (``cache_entries.code_key``),
and keeps it beside the compiled model libraries, in ``caching.cache_root()/processed``
(``CAPAMAN_OPT_CACHE`` moves the folder; ``off``: nothing is kept). Entries are written
atomically; the oldest beyond ``MAX_ENTRIES`` are removed. An entry that cannot be read
(another version, a truncated file) is processed again and replaced.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence

import numpy as np

from capaman_opt.caching import cache_root
from capaman_opt.ground_motion import losses, processing
from capaman_opt.ground_motion.record import Record
from capaman_opt.io.cache_entries import code_key, load_entry, store_entry
from capaman_opt.quake import ground
from capaman_opt.quake.ground import RecordMotion

MAX_ENTRIES = 64  # a few MB at most: a 90 s record's motion is ~1.3 MB


def key(
    records: Sequence[Record],
    axes: Sequence[str | None] | str | None,
    settings: dict | None,
    window_s: tuple[float, float] | None,
) -> str:
    """The cache key of ``ground.prepare(records, axes, settings, window_s)``."""
    h = hashlib.sha256(code_key(ground, losses, processing).encode())
    for r in records:
        h.update(repr((r.source, r.component, r.units, r.dt, r.accel.shape, r.processed_by)).encode())
        h.update(np.ascontiguousarray(r.accel, dtype=float).tobytes())
    h.update(repr((axes, sorted((settings or {}).items()), window_s)).encode())
    return h.hexdigest()


def prepare(
    records: Sequence[Record],
    axes: Sequence[str | None] | str | None = None,
    settings: dict | None = None,
    window_s: tuple[float, float] | None = None,
) -> RecordMotion:
    """``quake.ground.prepare``, from the disk cache when the same record was processed the same way before.

    Parameters and result as ``ground.prepare``; errors are its errors (nothing is cached then).
    """
    root = cache_root()
    if root is None:  # no disk cache: nothing read or written
        return ground.prepare(records, axes, settings, window_s)
    path = root / "processed" / f"{key(records, axes, settings, window_s)}.pkl"
    motion = load_entry(path)
    if isinstance(motion, RecordMotion):
        return motion
    motion = ground.prepare(records, axes, settings, window_s)
    store_entry(path, motion, MAX_ENTRIES)
    return motion
