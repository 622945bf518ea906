"""A process forked early that loads heavy libraries while this one computes, then runs one job.

The figures of a verb need matplotlib (a third of a second to import, more on a busy
machine) and only the result: ``Prefork(("matplotlib.figure", ...))`` forks at once, the child
imports those modules while the parent solves, ``submit(fn, *args)`` hands it the job (pickled
through a pipe; ``fn`` a module-level function), and ``result()`` returns what ``fn`` returned
(pickled back) or raises ``CapamanError`` with the child's error. ``close()`` lets an unused
child go (it exits on an empty pipe) and reaps it; use ``with``.

Without ``fork``, or with ``CAPAMAN_OPT_FORK=0``, nothing is forked: ``result()`` runs the job
in this process.
"""

from __future__ import annotations

import contextlib
import importlib
import os
import pickle
import sys
from collections.abc import Callable, Sequence
from typing import Any

from capaman_opt.errors import CapamanError


def fork_enabled() -> bool:
    """True where ``os.fork`` exists and ``CAPAMAN_OPT_FORK`` is not 0/false/off/no."""
    return hasattr(os, "fork") and os.environ.get("CAPAMAN_OPT_FORK", "1").strip().lower() not in (
        "0", "false", "off", "no",
    )  # fmt: skip


class Prefork:
    """One job run by a child forked at construction, which imports ``modules`` first.

    Parameters
    ----------
    modules : modules the child imports while it waits for the job.
    what : the job in words, for the error (e.g. "drawing the figures").
    then : run by the child after the imports, still before the job comes (e.g.
        ``plots.warm_up``); its errors are left for the job to meet.
    """

    def __init__(self, modules: Sequence[str], what: str = "drawing the figures",
                 then: Callable[[], Any] | None = None) -> None:  # fmt: skip
        self.what = what
        self.pid: int | None = None
        self._job: tuple[Callable[..., Any], tuple] | None = None
        self._w_in = self._r_out = -1
        if not fork_enabled():
            return
        sys.stdout.flush()
        sys.stderr.flush()
        r_in, w_in = os.pipe()
        r_out, w_out = os.pipe()
        pid = os.fork()
        if pid == 0:  # the child: never returns into the caller
            os.close(w_in)
            os.close(r_out)
            _serve(tuple(modules), r_in, w_out, then)
        os.close(r_in)
        os.close(w_out)
        self.pid, self._w_in, self._r_out = pid, w_in, r_out

    def __enter__(self) -> Prefork:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def submit(self, fn: Callable[..., Any], *args: Any) -> None:
        """Hand the job ``fn(*args)`` over (once); ``result`` waits for it."""
        self._job = (fn, args)
        if self.pid is not None:
            with os.fdopen(self._w_in, "wb") as fh:
                self._w_in = -1
                fh.write(pickle.dumps(self._job, protocol=pickle.HIGHEST_PROTOCOL))

    def result(self) -> Any:
        """What the job returned; raises ``CapamanError`` if it raised (or the child died)."""
        if self._job is None:
            raise RuntimeError("Prefork.result before submit")
        if self.pid is None:
            fn, args = self._job
            try:
                return fn(*args)
            except Exception as e:  # the same words as from a child
                raise CapamanError(f"{self.what} failed: {type(e).__name__}: {e}") from e
        got = self._join()
        ok, value = got if got is not None else (False, "the process was killed")
        if not ok:
            raise CapamanError(f"{self.what} failed: {value}")
        return value

    def _join(self) -> tuple[bool, Any] | None:
        with os.fdopen(self._r_out, "rb") as fh:
            self._r_out = -1
            data = fh.read()
        os.waitpid(self.pid, 0)
        self.pid = None
        return pickle.loads(data) if data else None

    def close(self) -> None:
        """Let the child go if its result was not taken (it exits on an empty pipe), and reap it."""
        if self.pid is None:
            return
        if self._w_in >= 0:
            os.close(self._w_in)
            self._w_in = -1
        self._join()


def _serve(modules: tuple[str, ...], r_in: int, w_out: int, then: Callable[[], Any] | None = None) -> None:
    """The child: import, warm up (``then``), wait for the job, run it, send its outcome back, exit."""

    def job() -> Any:
        for name in modules:
            importlib.import_module(name)
        if then is not None:
            with contextlib.suppress(Exception):
                then()
        with os.fdopen(r_in, "rb") as fh:
            data = fh.read()
        if not data:  # empty: the parent has nothing for us
            return _NOTHING
        fn, args = pickle.loads(data)
        return fn(*args)

    _run_and_exit(job, w_out)


_NOTHING = object()  # a child with no job sends nothing back


def _run_and_exit(work: Callable[[], Any], w_out: int) -> None:
    """In a child: run ``work``, send ``(True, result)`` or ``(False, "Error: message")`` through
    ``w_out`` (pickled), and exit without returning into the caller's code."""
    code, out = 0, b""
    try:
        result = work()
        if result is not _NOTHING:
            out = pickle.dumps((True, result), protocol=pickle.HIGHEST_PROTOCOL)
    except BaseException as e:  # noqa: BLE001 - whatever it is, the parent says it
        out, code = pickle.dumps((False, f"{type(e).__name__}: {e}")), 1
    try:
        with os.fdopen(w_out, "wb") as fh:
            fh.write(out)
    finally:
        os._exit(code)


def in_child(work: Callable[[], Any], what: str = "drawing the figures") -> Callable[[], Any]:
    """Run ``work`` in a process forked now while this one goes on; returns the join, which gives
    its result (pickled back through a pipe) or raises what it raised, as a ``CapamanError``.

    Unlike :class:`Prefork` the child has this process's state as it is now (nothing is
    pickled to it). Without ``fork`` (or with ``CAPAMAN_OPT_FORK=0``) ``work`` runs at once.
    The work is independent of what this process does meanwhile (figures, a table, a scale
    search) and its result small; ``what`` names it in the error.
    """
    if not fork_enabled():
        result = work()
        return lambda: result
    sys.stdout.flush()
    sys.stderr.flush()
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child
        os.close(r)
        _run_and_exit(work, w)
    os.close(w)

    def join() -> Any:
        with os.fdopen(r, "rb") as fh:
            data = fh.read()
        os.waitpid(pid, 0)
        ok, value = pickle.loads(data) if data else (False, "the process was killed")
        if not ok:
            raise CapamanError(f"{what} failed: {value}")
        return value

    return join


def in_two(jobs: dict[str, Callable[[], Any]], what: str = "drawing the figures") -> dict[str, Any]:
    """Run independent jobs in two processes, each taking the next job as soon as it is free: this
    one and a child forked now (it has this process's state; only the results are pickled back).

    Returns the results by name, in the order of ``jobs``; list the longest first (the figures of
    a fit take 0.2-0.6 s each, and a fixed half each left one process waiting 0.3 s). For work that
    would otherwise wait on one core while the other idles (a verb's figures at its end). Without
    ``fork`` every job runs here.
    """
    names = list(jobs)
    if len(names) > 255:
        raise ValueError(f"in_two takes at most 255 jobs, not {len(names)}")
    if len(names) < 2 or not fork_enabled():
        return {n: jobs[n]() for n in names}
    # The jobs' indices in a pipe: a read of one byte takes one job, whichever process reads it.
    r, w = os.pipe()
    os.write(w, bytes(range(len(names))))  # at most a few dozen: far below a pipe's buffer
    os.close(w)

    def take() -> dict[str, Any]:
        done = {}
        while got := os.read(r, 1):
            n = names[got[0]]
            done[n] = jobs[n]()
        return done

    join = in_child(take, what)
    here: dict[str, Any] = {}
    try:
        here = take()
    finally:
        got = join()  # reaped whatever happened here
        os.close(r)
    return {n: here[n] if n in here else got[n] for n in names}
