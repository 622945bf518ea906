"""The bounded caches of the timing methods' built NLPs, with counters.

A solver is built once per problem *structure* (grid layout, objective kind, which limit
families exist); limit values, path data and durations are parameters and bounds. The
caches keep the most recently used few, so a long session (a survey of many problems)
does not grow without bound.
"""

from __future__ import annotations

from capaman_opt.caching import LRU, CacheInfo

# The NLP caches of the two methods (one solver of a 1000-interval grid holds ~10 MB).
PATH_NLPS = LRU(16)
CUBIC_NLPS = LRU(32)
PER_CRANK_NLPS = LRU(32)  # keyed by the model too: one per order of the cranks' events


def cache_info() -> dict[str, CacheInfo]:
    """Counters of the timing NLP caches: ``path``, ``cubic`` and ``per_crank``.

    ``builds`` grows by one each time a solver is built, so a test can check that
    repeated solves of the same structure reuse it.
    """
    return {"path": PATH_NLPS.info(), "cubic": CUBIC_NLPS.info(), "per_crank": PER_CRANK_NLPS.info()}
