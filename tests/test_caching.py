"""The one in-memory cache (``LRU``, ``PerModel``) and the one parser of environment switches."""

from __future__ import annotations

import gc
import tempfile
from pathlib import Path

import pytest

from capaman_opt import caching
from capaman_opt.caching import LRU, CacheInfo, PerModel
from capaman_opt.errors import InputError


def test_lru_evicts_the_least_recently_used_and_counts() -> None:
    c = LRU(2)
    made: list[str] = []
    for k in ("a", "b", "a", "c"):  # "a" used again before "c" arrives: "b" is the oldest
        c.get(k, lambda k=k: made.append(k) or k.upper())
    assert made == ["a", "b", "c"] and len(c) == 2
    assert "a" in c and "c" in c and "b" not in c
    assert c.items() == [("a", "A"), ("c", "C")]  # least recently used first
    assert c.info() == CacheInfo(builds=3, hits=1, size=2, maxsize=2)
    assert c.get("b", lambda: "new") == "new" and "a" not in c  # "a" was the oldest then


def test_peek_neither_builds_nor_reorders_nor_counts_and_put_is_no_build() -> None:
    c = LRU(2)
    c.get("a", lambda: 1)
    c.get("b", lambda: 2)
    assert c.peek("a") == 1 and c.peek("zz", "none") == "none"
    assert c.info() == CacheInfo(builds=2, hits=0, size=2, maxsize=2)
    c.put("c", 3)  # "a" is still the oldest: peeking did not touch it
    assert c.items() == [("b", 2), ("c", 3)]
    c.put("b", 20)  # put again: most recently used
    assert c.items() == [("c", 3), ("b", 20)] and c.info().builds == 2
    c.clear()
    assert len(c) == 0 and c.info() == CacheInfo(builds=2, hits=0, size=0, maxsize=2)


class _Owner:
    """A stand-in for a model: weakly referenceable."""


def test_per_model_keeps_one_lru_per_owner_and_drops_it_with_the_owner() -> None:
    cache = PerModel(3)
    a, b = _Owner(), _Owner()
    assert cache.get(a, "k", lambda: 1) == 1 and cache.get(b, "k", lambda: 2) == 2
    assert cache.get(a, "k", lambda: 99) == 1
    assert cache.of(a) is cache.of(a) and cache.of(a).maxsize == 3
    assert cache.info() == CacheInfo(builds=2, hits=1, size=2, maxsize=3)
    del a
    gc.collect()
    assert cache.info() == CacheInfo(builds=1, hits=0, size=1, maxsize=3)  # only b's LRU is left


@pytest.mark.parametrize(("word", "value"), [("0", False), ("false", False), ("OFF", False), (" no ", False),
                                             ("1", True), ("True", True), ("on", True), ("yes", True)])  # fmt: skip
def test_switch_accepts_the_words(monkeypatch: pytest.MonkeyPatch, word: str, value: bool) -> None:
    monkeypatch.setenv("CAPAMAN_OPT_PROBE", word)
    assert caching.switch("CAPAMAN_OPT_PROBE", not value) is value


@pytest.mark.parametrize("default", [True, False])
def test_switch_unset_or_empty_is_the_default(monkeypatch: pytest.MonkeyPatch, default: bool) -> None:
    monkeypatch.delenv("CAPAMAN_OPT_PROBE", raising=False)
    assert caching.switch("CAPAMAN_OPT_PROBE", default) is default
    monkeypatch.setenv("CAPAMAN_OPT_PROBE", "")
    assert caching.switch("CAPAMAN_OPT_PROBE", default) is default


def test_switch_refuses_other_words_and_names_the_variable(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CAPAMAN_OPT_PROBE", "maybe")
    with pytest.raises(InputError, match="CAPAMAN_OPT_PROBE") as err:
        caching.switch("CAPAMAN_OPT_PROBE", True)
    assert "'maybe'" in str(err.value) and "off" in str(err.value) and "yes" in str(err.value)


def test_cache_root_is_the_folder_set_none_when_off_else_the_user_cache(monkeypatch: pytest.MonkeyPatch,
                                                                        tmp_path: Path) -> None:  # fmt: skip
    monkeypatch.setenv("CAPAMAN_OPT_CACHE", str(tmp_path / "here"))
    assert caching.cache_root() == tmp_path / "here"
    for word in ("off", "0", "false", "No"):
        monkeypatch.setenv("CAPAMAN_OPT_CACHE", word)
        assert caching.cache_root() is None
    monkeypatch.delenv("CAPAMAN_OPT_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert caching.cache_root() == tmp_path / "xdg" / "capaman_opt"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert caching.cache_root() == tmp_path / "home" / ".cache" / "capaman_opt"


def test_the_tests_cache_is_the_sessions_private_folder(session_cache: Path) -> None:
    """conftest points every disk cache at a temporary folder of the session: no test touches ~/.cache."""
    root = caching.cache_root()
    assert root is not None and root.resolve().is_relative_to(session_cache.resolve())
    assert session_cache.resolve().is_relative_to(Path(tempfile.gettempdir()).resolve())
    assert not root.resolve().is_relative_to((Path.home() / ".cache").resolve())
