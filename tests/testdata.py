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


PEER_DOWNLOAD = ROOT / "tests" / "data" / "peer_download"  # a real PEER NGA-West2 download, as it came


def peer_section(title: str) -> list[list[str]]:
    """The csv rows of one section of the shared download's ``_SearchResults.csv`` (the lines after the one
    naming ``title``, up to the first blank one), read with the csv module, independently of the package."""
    import csv
    import io

    lines = (PEER_DOWNLOAD / "_SearchResults.csv").read_text().splitlines()
    start = next(i for i, ln in enumerate(lines) if title in ln) + 1
    block = []
    for ln in lines[start:]:
        if not ln.strip():
            break
        block.append(ln)
    return list(csv.reader(io.StringIO("\n".join(block)), skipinitialspace=True))


def peer_metadata() -> dict[str, dict[str, str]]:
    """PEER's metadata rows of the shared download's ``_SearchResults.csv`` by RSN (``peer_section``): the
    reference the catalogue and intensity tests compare with."""
    rows = peer_section("Summary of Metadata of Selected Records")
    head = [h.strip() for h in rows[0]]
    out = [dict(zip(head, (c.strip() for c in r), strict=False)) for r in rows[1:]]
    return {r["Record Sequence Number"]: r for r in out}
