"""Where the tests' data files are: all inside the repository."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RECORDS = ROOT / "tests" / "data" / "records"  # copies of the shared records, provenance in its README
PROBLEMS = ROOT / "problems"


def private_cache(monkeypatch, folder: Path, owner, name: str, count=lambda *a, **k: 1) -> list:
    """The disk caches in a private ``folder`` (``CAPAMAN_OPT_CACHE``). ``owner.name`` (the work the
    cache saves) is wrapped: each real run appends ``count(*args)`` to the list returned, so a test
    counts what was computed and not read back."""
    monkeypatch.setenv("CAPAMAN_OPT_CACHE", str(folder))
    runs: list = []
    real = getattr(owner, name)

    def counted(*a, **k):
        runs.append(count(*a, **k))
        return real(*a, **k)

    monkeypatch.setattr(owner, name, counted)
    return runs
