"""Bounded caches of built CasADi objects (NLPs, mapped Functions), with counters.

A solver is built once per problem *structure* (grid layout, objective kind, which limit
families exist); limit values, path data and durations are parameters and bounds. The
caches keep the most recently used few, so a long session (a survey of many problems)
does not grow without bound.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Hashable
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class CacheInfo:
    """Counters of one cache: builds (misses), hits, entries held and the bound."""

    builds: int
    hits: int
    size: int
    maxsize: int


class BoundedCache:
    """A least-recently-used map of at most ``maxsize`` entries, built on demand."""

    def __init__(self, maxsize: int) -> None:
        self.maxsize = int(maxsize)
        self._items: OrderedDict[Hashable, Any] = OrderedDict()
        self.builds = 0
        self.hits = 0

    def get(self, key: Hashable, build: Callable[[], Any]) -> Any:
        """The entry of ``key``, built by ``build()`` when absent (evicting the oldest beyond the bound)."""
        if key in self._items:
            self._items.move_to_end(key)
            self.hits += 1
            return self._items[key]
        value = build()
        self.builds += 1
        self._items[key] = value
        while len(self._items) > self.maxsize:
            self._items.popitem(last=False)
        return value

    def info(self) -> CacheInfo:
        """The current counters."""
        return CacheInfo(self.builds, self.hits, len(self._items), self.maxsize)

    def clear(self) -> None:
        """Drop every entry (the counters stay)."""
        self._items.clear()


# The NLP caches of the two methods (one solver of a 1000-interval grid holds ~10 MB).
PATH_NLPS = BoundedCache(16)
CUBIC_NLPS = BoundedCache(32)
PER_CRANK_NLPS = BoundedCache(32)  # keyed by the model too: one per order of the cranks' events


def cache_info() -> dict[str, CacheInfo]:
    """Counters of the timing NLP caches: ``path``, ``cubic`` and ``per_crank``.

    ``builds`` grows by one each time a solver is built, so a test can check that
    repeated solves of the same structure reuse it.
    """
    return {"path": PATH_NLPS.info(), "cubic": CUBIC_NLPS.info(), "per_crank": PER_CRANK_NLPS.info()}
