"""Survey benchmark for ``capaman-opt bench``: records per minute on Dask with 1 and 2 worker processes, and
(full runs from a clone) a ~100-set PEER download surveyed as it came (:func:`peer_download_line`).

The same record sets are surveyed twice side by side, on a fresh ``LocalCluster`` of one
and of two worker processes (``survey.engine.dask_client`` / ``run_survey``: the survey's own
code path, no rows written). Each set is one real record on its default axis, checked at
length scale 0.1 with the max_length_scale / min_time_scale searches (``quick``: the
three shipped records without the searches). The records: the three El Centro 1940
components shipped with the package and, when run from a clone, the single-component AT2
records of ``tests/data/records``. Printed: sets per minute counting the cluster's start
(what a user waits for) and from the first submission on (the engine's throughput).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from importlib import resources
from pathlib import Path

from capaman_opt import __version__
from capaman_opt.io import catalogue as cat
from capaman_opt.survey import engine as sv
from capaman_opt.survey.sets import RecordSet, RunSpec, group_sets

LENGTH_SCALE = "0.1"
_REPO_RECORDS = ("A-ELC180.AT2", "ROC-NS.AT2", "RSN57_SFERN_ORR021.AT2", "elCentro.AT2", "Oak_2_50_5_FN.AT2")


def record_sets(quick: bool) -> list[RecordSet]:
    """One set per record: the shipped El Centro components, plus the repository's test records when present."""
    shipped = Path(str(resources.files("capaman_opt") / "data" / "records"))
    files = sorted(shipped.glob("*.AT2"))
    repo = Path(__file__).resolve().parents[2] / "tests" / "data" / "records"
    if not quick and repo.is_dir():
        files += [repo / n for n in _REPO_RECORDS if (repo / n).is_file()]
    return group_sets(cat.file_infos([(str(f), f.name) for f in files]), by="file")


def survey_rate(sets: list[RecordSet], spec: RunSpec, workers: int) -> tuple[float, float, int]:
    """(wall time with the cluster's start, wall time from the first submission, error rows) of one survey."""
    t0 = time.perf_counter()
    errors = 0

    def on_row(i: int, row: dict) -> None:
        nonlocal errors
        errors += row.get("status") != "ok"

    with sv.dask_client(workers) as client:
        t1 = time.perf_counter()
        sv.run_survey(client, spec, sets, list(range(len(sets))), on_row)
        t2 = time.perf_counter()
    return t2 - t0, t2 - t1, errors


def run(print_line: Callable[[str], None] = print, quick: bool = False) -> None:
    """The survey benchmark lines: sets per minute with 1 and 2 worker processes, side by side."""
    sets = record_sets(quick)
    opts = {"length_scale": LENGTH_SCALE, "no_search": quick}
    # a fresh key per run: every worker process builds its set-up once, as in a real survey
    spec = RunSpec(key=cat.run_key({**opts, "bench": time.time()}, __version__), cli=tuple(opts.items()))
    what = f"{len(sets)} records, L = {LENGTH_SCALE}, {'no search' if quick else 'with the scale searches'}"
    base = None
    for w in (1, 2):
        total, engine, errors = survey_rate(sets, spec, w)
        rate, rate_e = 60 * len(sets) / total, 60 * len(sets) / engine
        base = base or rate_e
        print_line(
            f"quake survey: {what}, {w} worker(s): {rate:.1f} records/min with the cluster's start "
            f"({total:.1f} s), {rate_e:.1f} records/min from the first submission ({engine:.1f} s), "
            f"x{rate_e / base:.2f}; {errors} error row(s)"
        )
    if not quick:
        peer_download_line(print_line)


def peer_download_line(print_line: Callable[[str], None] = print, copies: int = 17, workers: int = 2) -> None:
    """A PEER NGA-West2 download of ~100 three-component sets surveyed as it came, on ``workers`` processes with
    both searches: the shared download (``tests/data/peer_download``, 6 sets) written ``copies`` times into
    folders of their own, each file's header marked with its copy (distinct files, the same samples), each
    folder with PEER's report beside it. Printed: the wall time of the whole ``quake survey`` (goal 60 s)."""
    import shutil
    import subprocess
    import sys
    import tempfile

    src = Path(__file__).resolve().parents[2] / "tests" / "data" / "peer_download"
    if not src.is_dir():
        print_line("quake survey of a PEER download: skipped (run from a clone: it reads tests/data/peer_download)")
        return
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(copies):
            d = Path(tmp) / f"download{k:02d}"
            d.mkdir()
            shutil.copy(src / "_SearchResults.csv", d)
            for f in src.glob("*.AT2"):
                lines = f.read_text().splitlines(keepends=True)
                lines[1] = lines[1].rstrip("\r\n") + f" (copy {k})\n"  # the header's description line
                (d / f.name).write_text("".join(lines))
        args = [sys.executable, "-c", "import sys; from capaman_opt.cli import main; sys.exit(main())", "quake",
                "survey", *sorted(str(d) for d in Path(tmp).iterdir()), "--length-scale", "0.05",
                "--workers", str(workers), "--out", f"{tmp}/out"]  # fmt: skip
        t0 = time.perf_counter()
        done = subprocess.run(args, capture_output=True, text=True, check=False)
        wall = time.perf_counter() - t0
    n = 6 * copies
    print_line(f"quake survey of a PEER download: {n} three-component sets (the shared 6, {copies} copies), "
               f"{workers} workers, both searches: {wall:.1f} s ({60 * n / wall:.1f} sets/min; goal 60 s); "
               f"exit {done.returncode}")  # fmt: skip
