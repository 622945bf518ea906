"""Shared test fixtures.

The strong-motion records the readers and the earthquake tests read are in the
repository, in ``tests/data/records/`` (copied byte for byte from the project's
shared folder, provenance in its README): a plain clone runs every test.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from testdata import RECORDS


@pytest.fixture
def records_dir() -> Path:
    """The test records folder (``tests/data/records``)."""
    return RECORDS
