"""Shared test fixtures.

The strong-motion records the readers and the earthquake tests read are in the
repository, in ``tests/data/records/`` (copied byte for byte from the project's
shared folder, provenance in its README): a plain clone runs every test.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from testdata import RECORDS

# Every test processes its records and chooses its home poses itself: a processed record or a
# home's rooms cached on disk by an earlier test (or run) must not stand in for the code under
# test. tests/io/test_processed.py and tests/io/test_rooms.py turn the caches on in a private
# folder to test them.
os.environ["CAPAMAN_OPT_PROCESSED_CACHE"] = "0"
os.environ["CAPAMAN_OPT_ROOMS_CACHE"] = "0"


@pytest.fixture
def records_dir() -> Path:
    """The test records folder (``tests/data/records``)."""
    return RECORDS
