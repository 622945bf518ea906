"""Catalogue surveys: many record sets checked as independent Dask tasks, one row each.

A **record set** is the components of one station and event, checked together (like one
``quake check`` with several records): from files grouped by their headers
(:func:`group_sets`) or from a catalogue (``io.catalogue``). Each set is one task
(``survey.task.run_set``: read, ``quake check`` machinery, one **row**, a flat dict
of the columns in :data:`COLUMNS`, SI with units in the names). A task never raises: a
failure is a row with ``status = "failed"`` and the message in ``error``; a set that
kills two workers becomes ``status = "killed"`` here.

The engine (:func:`run_survey`) is Dask distributed, one code path: ``client.submit``
per set (``pure=False, retries=1``) of :func:`encoded_row` (the task's row pickled in the
task, so that every cluster hands back the same rows) and ``as_completed``; rows go to a
callback as they finish (the io layer writes each one atomically), progress to another. The client is a
``LocalCluster`` of worker processes, an in-process cluster, or a running cluster
(:func:`dask_client`). This module writes no file and prints nothing.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import pickle
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from capaman_opt.errors import InputError
from capaman_opt.nlp import Progress
from capaman_opt.survey.sets import RecordSet, RunSpec, base_row, killed_row


# --------------------------------------------------------------------------- the engine
def progress_text(info: dict) -> str:
    """The survey's progress event (``{"phase": "survey", "done", "total", "reused", "errors", "elapsed_s",
    "eta_s", "last"}``) as one line: sets done, reused, errors, elapsed time, ETA, the last set."""
    e = info["errors"]
    return (f"survey: {info['done']}/{info['total']} sets ({info['reused']} reused), {e} error{'s' if e != 1 else ''}, "
            f"{_clock(info['elapsed_s'])} elapsed, ETA {_clock(info['eta_s'])} [{info['last']}]")  # fmt: skip


def _clock(s: float | None) -> str:
    if s is None or not math.isfinite(s):
        return "-"
    s = int(round(s))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"


@contextlib.contextmanager
def dask_client(workers: int | None = None, scheduler: str | None = None) -> Iterator[Any]:
    """A Dask client: a running cluster at ``scheduler``, else a ``LocalCluster`` of ``workers`` processes.

    ``workers`` None: the machine's cores; 0: no worker process, the tasks run in this
    process (an in-process cluster with one thread: debugging, tests). The local
    scheduler marks a task that killed two workers as failed (``allowed-failures = 1``);
    a running cluster keeps its own setting (see the README).
    """
    import dask
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as e:
            raise InputError(f"cannot reach the Dask scheduler at {scheduler}: {e}", key="--scheduler") from None
        try:
            yield client
        finally:
            client.close()
        return
    n = (os.cpu_count() or 1) if workers is None else workers
    quiet = logging.getLogger("distributed")
    level = quiet.level
    quiet.setLevel(logging.ERROR)  # the cluster's start and stop chatter (its workers: silence_logs)
    try:
        with dask.config.set({"distributed.scheduler.allowed-failures": 1}):
            # a random dashboard port: other surveys (or users) on this machine may hold 8787
            cluster = LocalCluster(
                n_workers=max(n, 1), processes=n > 0, threads_per_worker=1, dashboard_address=":0",
                silence_logs=logging.ERROR,
            )  # fmt: skip
        try:
            with Client(cluster) as client:
                yield client
        finally:
            cluster.close()
    finally:
        quiet.setLevel(level)


def encoded_row(task: Callable[[RunSpec, RecordSet], dict], spec: RunSpec, rset: RecordSet) -> bytes:
    """What a worker runs for one set: ``task(spec, rset)``'s row, pickled (the client decodes it).

    The row is serialised here, in the task, by the same code whether the task runs in a worker
    process or in the client's (an in-process cluster hands results over without pickling them):
    a task that raises, or a row that cannot be pickled, becomes the same ``failed`` row on any
    cluster, instead of an error that depends on where the task ran.
    """
    try:
        row = task(spec, rset)
    except Exception as e:  # run_set never raises; a replacement task might
        row = _failed_row(rset, f"task failed: {type(e).__name__}: {e}")
    try:
        return pickle.dumps(row, protocol=pickle.HIGHEST_PROTOCOL)
    except Exception as e:  # e.g. a value that is no plain data (a lock, an open file)
        return pickle.dumps(_failed_row(rset, f"task failed: its row cannot be serialised: {type(e).__name__}: {e}"))


def _failed_row(rset: RecordSet, message: str) -> dict:
    row = base_row(rset, "failed", message)
    row.update(elapsed_s=None, worker=None, error_kind="exception")
    return row


def run_survey(
    client: Any,
    spec: RunSpec,
    sets: Sequence[RecordSet],
    todo: Sequence[int],
    on_row: Callable[[int, dict], None],
    on_progress: Progress | None = None,
    task: Callable[[RunSpec, RecordSet], dict] | None = None,
    reused_errors: int = 0,
) -> int:
    """Submit the sets ``todo`` (indices into ``sets``), hand each row to ``on_row(index, row)`` as it finishes.

    One task per set (``pure=False``, ``retries=1``), run through :func:`encoded_row`: a set whose
    task raised or returned a row that cannot be pickled gets a ``failed`` row, a set whose task
    killed two workers a ``killed_row``, on any cluster alike. Returns the number of rows
    computed. ``task`` (default ``survey.task.run_set``) is replaceable for tests (it must be
    picklable); ``reused_errors`` counts the error rows among the reused ones, for the progress
    line. An exception raised here (by ``on_row``, ``on_progress``, a KeyboardInterrupt) reaches
    the caller as it is, the sets not yet finished cancelled.
    """
    from distributed import as_completed
    from distributed.scheduler import KilledWorker

    if task is None:
        from capaman_opt.survey.task import run_set as task

    total = len(sets)
    reused = total - len(todo)
    t0 = time.perf_counter()
    futures = {client.submit(encoded_row, task, spec, sets[i], pure=False, retries=1): i for i in todo}
    done, errors = 0, reused_errors
    try:
        for fut in as_completed(futures):
            i = futures.pop(fut)
            try:
                row = pickle.loads(fut.result())
            except KilledWorker as e:
                row = killed_row(sets[i], str(e))
            except Exception as e:  # Dask's own failure to run the task (encoded_row returns every row)
                row = _failed_row(sets[i], f"task failed: {type(e).__name__}: {e}")
            done += 1
            errors += row.get("status") != "ok"
            on_row(i, row)
            if on_progress is not None:
                el = time.perf_counter() - t0
                left = len(todo) - done
                on_progress({"phase": "survey", "done": reused + done, "total": total, "reused": reused,
                             "errors": errors, "elapsed_s": el, "eta_s": el / done * left if left else 0.0,
                             "last": sets[i].id})  # fmt: skip
    finally:
        if futures:  # left early: the tasks still queued or running are of no use to anyone
            with contextlib.suppress(Exception):
                client.cancel(list(futures))
    return done
