"""The package's one in-memory cache (``LRU``, ``PerModel``) and its environment switches.

Every object built once and reused (mapped Functions, NLPs, kernels, forward dynamics)
is kept in a bounded least-recently-used cache: a long session (a survey of many
records) does not grow without end, and the counters tell a test whether a solve reused
what an earlier one built. Caches of objects built for one model (or plant) are
``PerModel``: their entries go when the model does.

Two environment variables steer the package; :func:`switch` parses the boolean one and
:func:`cache_root` the folder of the disk caches:

- ``CAPAMAN_OPT_CACHE``: the folder of the disk caches (compiled model libraries,
  processed records, home rooms), or ``off`` for none;
- ``CAPAMAN_OPT_JIT``: ``0`` runs the model on CasADi's virtual machine.
"""

from __future__ import annotations

import os
import weakref
from collections import OrderedDict
from collections.abc import Callable, Hashable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from capaman_opt.errors import InputError

_FALSE = ("0", "false", "off", "no")
_TRUE = ("1", "true", "on", "yes")


@dataclass(frozen=True)
class CacheInfo:
    """Counters of one cache: builds (misses), hits, entries held and the bound."""

    builds: int
    hits: int
    size: int
    maxsize: int


class LRU:
    """A least-recently-used map of at most ``maxsize`` entries, built on demand, with counters.

    Parameters
    ----------
    maxsize : the most entries kept; beyond it the least recently used goes first.
    """

    def __init__(self, maxsize: int) -> None:
        self.maxsize = int(maxsize)
        self._items: OrderedDict[Hashable, Any] = OrderedDict()
        self._builds = 0
        self._hits = 0

    def get(self, key: Hashable, build: Callable[[], Any]) -> Any:
        """The entry of ``key``, built by ``build()`` when absent.

        Parameters
        ----------
        key : a hashable key.
        build : makes the entry (called only when ``key`` is absent).

        Returns
        -------
        The entry, now the most recently used; a build evicts the least recently used beyond ``maxsize``.
        """
        if key in self._items:
            self._items.move_to_end(key)
            self._hits += 1
            return self._items[key]
        value = build()
        self._builds += 1
        self.put(key, value)
        return value

    def peek(self, key: Hashable, default: Any = None) -> Any:
        """The entry of ``key``, or ``default``: nothing is built, reordered or counted."""
        return self._items.get(key, default)

    def put(self, key: Hashable, value: Any) -> None:
        """Keep ``value`` for ``key`` as the most recently used (not counted as a build)."""
        self._items[key] = value
        self._items.move_to_end(key)
        while len(self._items) > self.maxsize:
            self._items.popitem(last=False)

    def __contains__(self, key: Hashable) -> bool:
        return key in self._items

    def __len__(self) -> int:
        return len(self._items)

    def items(self) -> list[tuple[Hashable, Any]]:
        """The entries, least recently used first (a copy)."""
        return list(self._items.items())

    def info(self) -> CacheInfo:
        """The current counters."""
        return CacheInfo(self._builds, self._hits, len(self._items), self.maxsize)

    def clear(self) -> None:
        """Drop every entry (the counters stay)."""
        self._items.clear()


class PerModel:
    """An ``LRU`` per owner (a model, a plant), held weakly: an owner's entries go with it.

    Parameters
    ----------
    maxsize : the bound of each owner's ``LRU``.
    """

    def __init__(self, maxsize: int) -> None:
        self.maxsize = int(maxsize)
        self._by_owner: weakref.WeakKeyDictionary[Any, LRU] = weakref.WeakKeyDictionary()

    def of(self, owner: Any) -> LRU:
        """The ``LRU`` of ``owner`` (made on first use)."""
        lru = self._by_owner.get(owner)
        if lru is None:
            lru = self._by_owner[owner] = LRU(self.maxsize)
        return lru

    def get(self, owner: Any, key: Hashable, build: Callable[[], Any]) -> Any:
        """``self.of(owner).get(key, build)``."""
        return self.of(owner).get(key, build)

    def info(self) -> CacheInfo:
        """The counters summed over the owners alive (``maxsize`` is each owner's bound)."""
        infos = [lru.info() for lru in list(self._by_owner.values())]
        return CacheInfo(sum(i.builds for i in infos), sum(i.hits for i in infos), sum(i.size for i in infos),
                         self.maxsize)  # fmt: skip


def switch(name: str, default: bool) -> bool:
    """The boolean environment switch ``name``.

    Parameters
    ----------
    name : the variable, e.g. ``CAPAMAN_OPT_JIT``.
    default : the value when it is unset or empty.

    Returns
    -------
    False for 0/false/off/no, True for 1/true/on/yes (any case), else ``default`` when unset or empty.

    Raises
    ------
    InputError
        For any other value: it names the variable and the accepted words.
    """
    raw = os.environ.get(name, "").strip()
    if not raw:
        return default
    word = raw.lower()
    if word in _FALSE:
        return False
    if word in _TRUE:
        return True
    raise InputError(f"{name}={raw!r}: expected one of {', '.join(_TRUE)} (on) or {', '.join(_FALSE)} (off)")


def cache_root() -> Path | None:
    """The folder of the disk caches, or None for no disk cache at all.

    Returns
    -------
    ``$CAPAMAN_OPT_CACHE`` when it is a path; None when it is 0/false/off/no; else
    ``$XDG_CACHE_HOME/capaman_opt`` or ``~/.cache/capaman_opt`` (also for 1/true/on/yes).
    Read at every call: a test or a caller may change it.
    """
    raw = os.environ.get("CAPAMAN_OPT_CACHE", "").strip()
    if raw.lower() in _FALSE:
        return None
    if raw and raw.lower() not in _TRUE:
        return Path(raw)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "capaman_opt"
