"""Where the tests' data files are: all inside the repository."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RECORDS = ROOT / "tests" / "data" / "records"  # copies of the shared records, provenance in its README
PROBLEMS = ROOT / "problems"
