"""Shared test fixtures.

The strong-motion records the readers and the earthquake tests read are in the
repository, in ``tests/data/records/`` (copied byte for byte from the project's
shared folder, provenance in its README): a plain clone runs every test.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest
from testdata import RECORDS

# The disk caches of the session live in a private folder, set before capaman_opt is imported
# anywhere (the test modules import it after this file; subprocesses inherit it): no test reads
# or writes the user's ~/.cache.
SESSION_CACHE = Path(tempfile.mkdtemp(prefix="capaman_opt-tests-"))
os.environ["CAPAMAN_OPT_CACHE"] = str(SESSION_CACHE)


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    shutil.rmtree(SESSION_CACHE, ignore_errors=True)


@pytest.fixture
def session_cache() -> Path:
    """The session's private disk-cache folder (``CAPAMAN_OPT_CACHE``)."""
    return SESSION_CACHE


@pytest.fixture(autouse=True)
def _no_cached_records_or_rooms() -> Iterator[None]:
    """Every test processes its records and chooses its home poses itself: a processed record or a
    home's rooms left on disk by an earlier test must not stand in for the code under test. The
    compiled libraries stay for the session (compiling them for every test would be slow)."""
    for sub in ("processed", "rooms"):
        shutil.rmtree(SESSION_CACHE / sub, ignore_errors=True)
    yield


@pytest.fixture(autouse=True)
def _no_background_builds(monkeypatch: pytest.MonkeyPatch) -> None:
    """The CLI lets a fit compile its Hessian kernel at -O1 in the background for later runs: in the
    session's cache (removed at its end) that is a minute of a core for nothing, and a compiler that
    outlives pytest. tests/model/test_compiled.py tests the background builds themselves."""
    monkeypatch.setattr("capaman_opt.quake.fit.kernel.allow_background_compile", lambda on=True: None)


@pytest.fixture
def records_dir() -> Path:
    """The test records folder (``tests/data/records``)."""
    return RECORDS
