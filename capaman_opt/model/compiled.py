"""The model's numeric Functions compiled to C, cached on disk across processes.

CasADi's virtual machine runs the model's graphs (about 2,000-3,000 SX instructions a
sample) at ~5e4 samples/s; the same graph generated as C and compiled at ``-O2`` runs
about 10x faster, and compiling takes ~0.3 s. So every Function the model evaluates
numerically over many samples is compiled once per machine: the generated C source,
CasADi's version, the compiler's identity and the flags make the key of a shared library
in the cache folder, which any later process loads at once.

- Cache folder: ``caching.cache_root()`` (``$CAPAMAN_OPT_CACHE``, else
  ``$XDG_CACHE_HOME/capaman_opt``, else ``~/.cache/capaman_opt``; created on first use;
  libraries are written atomically, so concurrent processes and Dask workers may share it).
  With ``CAPAMAN_OPT_CACHE=off`` the model is still compiled, into a temporary folder of
  the process removed at its exit: nothing persists, and nothing is built in the background.
- ``CAPAMAN_OPT_JIT=0`` turns compilation off (the VM is used).
- Without a C compiler (or if compiling fails) the VM is used and a warning says so once.

Symbolic work (AD, NLPs) always uses the SX Functions; only numeric batch evaluation
goes through these libraries.
"""

from __future__ import annotations

import atexit
import contextlib
import functools
import hashlib
import logging
import os
import shlex
import shutil
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from capaman_opt import caching

log = logging.getLogger(__name__)
FLAGS = ("-O2", "-fPIC", "-shared")
_WARNED: list[str] = []


_PRIVATE: list[Path] = []  # this process's own folder of libraries when there is no disk cache


def cache_dir() -> Path:
    """The folder of compiled libraries: ``caching.cache_root()``, or with no disk cache a temporary
    folder of this process, made on first use and removed at its exit (see the module docstring)."""
    root = caching.cache_root()
    if root is not None:
        return root
    if not _PRIVATE:
        _PRIVATE.append(Path(tempfile.mkdtemp(prefix="capaman_opt-")))
        atexit.register(_remove_private, _PRIVATE[0], os.getpid())
    return _PRIVATE[0]


def _remove_private(folder: Path, owner_pid: int) -> None:
    if os.getpid() == owner_pid:  # a forked child inherits the exit hook: only the process that made it removes it
        shutil.rmtree(folder, ignore_errors=True)


def enabled() -> bool:
    """False when ``CAPAMAN_OPT_JIT`` is 0/false/off/no, or no C compiler is found (said once)."""
    if not caching.switch("CAPAMAN_OPT_JIT", True):
        return False
    if compiler() is None:
        _warn_once("no C compiler found (cc or gcc): the model runs on CasADi's virtual machine, ~10x slower")
        return False
    return True


@functools.lru_cache(maxsize=1)
def compiler() -> str | None:
    """Path of the system C compiler (``cc`` or ``gcc``), or None."""
    return shutil.which("cc") or shutil.which("gcc")


@functools.lru_cache(maxsize=1)
def _compiler_id() -> str:
    cc = compiler()
    try:
        out = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=30, check=False).stdout
    except (OSError, subprocess.SubprocessError):
        out = ""
    return f"{cc} {out.splitlines()[0] if out else ''}"


def _warn_once(message: str) -> None:
    if message not in _WARNED:
        _WARNED.append(message)
        log.warning(message)


def library_key(fun: ca.Function, opt: str = "-O2", reverse: bool = False, merge: bool = False) -> str:
    """The key a Function's library is named after, compiled at optimisation level ``opt``.

    It hashes the Function's serialised graph (a quarter of the time of generating its C, which
    only a build needs: :func:`c_source`), ``reverse``, CasADi's version, the compiler and the flags.
    """
    parts = [f"reverse={bool(reverse)}", ca.__version__, _compiler_id(), " ".join(_flags(opt))]
    return _digest(fun.serialize(), *parts, *(["cse"] if merge else []))


def _digest(text: str, *parts: str) -> str:
    """24 hex digits of SHA-256 over ``text`` and the ``parts``, each after a NUL: a library's name."""
    h = hashlib.sha256(text.encode())
    for part in parts:
        h.update(b"\0")
        h.update(part.encode())
    return h.hexdigest()[:24]


def library_path(fun: ca.Function, opt: str = "-O2", reverse: bool = False, merge: bool = False) -> Path:
    """Where the library of a Function compiled at ``opt`` is cached (named after :func:`library_key`)."""
    return cache_dir() / f"{fun.name()}_{library_key(fun, opt, reverse, merge)}.so"


def c_source(fun: ca.Function, reverse: bool = False) -> str:
    """The C source of a Function's library. ``reverse`` puts its first reverse derivative
    (``adj1_<name>``) in the same library, where CasADi's ``external`` finds it: the Function
    can then be differentiated (e.g. by ``nlpsol``)."""
    with tempfile.TemporaryDirectory() as tmp:
        name = f"{fun.name()}.c"
        cwd = os.getcwd()
        os.chdir(tmp)  # Function.generate writes into the current folder
        try:
            if reverse:
                cg = ca.CodeGenerator(name)
                cg.add(fun)
                cg.add(fun.reverse(1))
                cg.generate()
            else:
                fun.generate(name)
        finally:
            os.chdir(cwd)
        return (Path(tmp) / name).read_text()


def _flags(opt: str) -> tuple[str, ...]:
    """The compiler flags at optimisation level ``opt`` (``FLAGS`` for the default -O2)."""
    return FLAGS if opt == "-O2" else (opt, *FLAGS[1:])


def merged(fun: ca.Function) -> ca.Function:
    """An SX Function with its common subexpressions merged (CasADi's ``cse``): the same values in fewer
    instructions (the inverse dynamics: 2,885 -> 1,678, ~20 % faster compiled). Merging takes ~8 ms a
    Function, so it is done only to build a library (``compile_function(merge=True)``)."""
    if not fun.is_a("SXFunction"):
        return fun
    args = fun.sx_in()
    return ca.Function(fun.name(), args, fun.call(args), fun.name_in(), fun.name_out(), {"cse": True})


def compile_function(fun: ca.Function, opt: str = "-O2", reverse: bool = False, merge: bool = False) -> ca.Function:
    """``fun`` as a compiled external Function (from the disk cache when there), else ``fun``.

    Parameters
    ----------
    fun : an SX Function with numeric use (no free variables).
    opt : the optimisation level (e.g. "-O0" for a graph so large that -O2 would take minutes).
    reverse : compile its reverse derivative with it (see :func:`library_key`).
    merge : compile ``merged(fun)`` (keyed by ``fun`` and the flag: a cached library costs no merge).

    Returns
    -------
    A Function with the same inputs and outputs, evaluated by compiled C; ``fun`` itself
    when compilation is off or fails (said once, as a warning).
    """
    return compile_functions([fun], [opt], [reverse], [merge])[0]


def compile_functions(funs: list, opts: list | None = None, reverse: list | None = None,
                      merge: list | None = None) -> list:  # fmt: skip
    """Several Functions compiled as by :func:`compile_function`, the missing libraries built concurrently.

    Parameters
    ----------
    funs : SX Functions with numeric use.
    opts : the optimisation level of each (default "-O2" for all).
    reverse : whether each carries its reverse derivative (default False for all).
    merge : whether each is compiled with its common subexpressions merged (default False for all).

    Returns
    -------
    One Function per input, compiled, or the input itself where compiling is off or failed.
    """
    opts = list(opts) if opts is not None else ["-O2"] * len(funs)
    revs = list(reverse) if reverse is not None else [False] * len(funs)
    merges = list(merge) if merge is not None else [False] * len(funs)
    if not enabled():
        return list(funs)
    out = list(funs)
    todo = []
    for i, (fun, opt, rev, mrg) in enumerate(zip(funs, opts, revs, merges, strict=True)):
        try:
            lib = library_path(fun, opt, rev, mrg)
            source = None if lib.is_file() else c_source(merged(fun) if mrg else fun, rev)
            todo.append((i, fun, lib, source, opt))
        except (OSError, RuntimeError) as e:
            _warn_once(f"compiling the model failed ({str(e).strip().splitlines()[-1][:200]}); using CasADi's VM")
    missing = [(lib, source, opt) for _, _, lib, source, opt in todo if source is not None]
    errors = _build_all(missing)
    for i, fun, lib, _, _ in todo:
        if lib in errors:
            _warn_once(f"compiling {fun.name()} failed ({errors[lib][:200]}); using CasADi's VM")
            continue
        try:
            out[i] = ca.external(fun.name(), str(lib))
        except RuntimeError as e:
            _warn_once(f"loading {lib.name} failed ({str(e).strip().splitlines()[-1][:200]}); using CasADi's VM")
    return out


_BUILT = [0]  # libraries this process compiled (not loaded from the cache)


def built_count() -> int:
    """How many libraries this process has compiled so far (the benchmarks tell a cold cache by it)."""
    return _BUILT[0]


def _build_all(jobs: list) -> dict:
    """Compile (lib, source, opt) jobs, as many compilers at once as there are cores; {lib: error} of failures."""
    errors: dict = {}
    pending = list(jobs)
    running: list = []
    width = max(1, os.cpu_count() or 1)
    while pending or running:
        while pending and len(running) < width:
            lib, source, opt = pending.pop(0)
            try:
                running.append((lib, *_start_build(source, lib, _flags(opt))))
            except OSError as e:
                errors[lib] = str(e)
        lib, proc, tmp, out = running.pop(0)
        try:
            _, err = proc.communicate(timeout=1800)
            if proc.returncode != 0:
                errors[lib] = f"{compiler()} failed: {err.strip()[-400:]}"
            else:
                os.replace(out, lib)
                _BUILT[0] += 1
                log.info("compiled %s into %s", lib.stem, lib.parent)
        except (OSError, subprocess.SubprocessError) as e:
            errors[lib] = str(e)
        finally:
            tmp.cleanup()
    return errors


def _start_build(source: str, lib: Path, flags: tuple[str, ...]) -> tuple:
    """Start compiling ``source`` for ``lib`` in a temporary folder beside it: (process, folder, output)."""
    lib.parent.mkdir(parents=True, exist_ok=True)
    tmp = tempfile.TemporaryDirectory(dir=lib.parent)
    src = Path(tmp.name) / "f.c"
    src.write_text(source)
    out = Path(tmp.name) / lib.name
    proc = subprocess.Popen(
        [compiler(), *flags, "-o", str(out), str(src), "-lm"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    return proc, tmp, out


def compile_source(name: str, source: str) -> Path | None:
    """A hand-written C source compiled into a shared library in the cache (as the Functions' are:
    keyed by the source, the compiler and the flags; built once per machine), for ``ctypes``.

    Returns
    -------
    The library's path; None when compiling is off or failed (said once, as a warning).
    """
    if not enabled():
        return None
    lib = cache_dir() / f"{name}_{_digest(source, _compiler_id(), ' '.join(FLAGS))}.so"
    if not lib.is_file():
        errors = _build_all([(lib, source, "-O2")])
        if lib in errors:
            _warn_once(f"compiling {name} failed ({errors[lib][:200]})")
            return None
    return lib


def cached(fun: ca.Function, opt: str = "-O2", reverse: bool = False) -> ca.Function | None:
    """The compiled Function if its library is already in the cache, else None (nothing is compiled)."""
    if not enabled():
        return None
    lib = library_path(fun, opt, reverse)
    return ca.external(fun.name(), str(lib)) if lib.is_file() else None


_DETACHED: list[subprocess.Popen] = []  # this process's background builds, kept: dropping a running Popen warns
STALE_BUILD_S = 3600.0  # a background build's marker older than this is taken as abandoned
BUILD_MARKER = ".building-"  # + the library's name: the folder a background build works in


def _marker(lib: Path) -> Path:
    return cache_dir() / f"{BUILD_MARKER}{lib.name}"


def building() -> list[Path]:
    """The background builds (``compile_later``, of any process) under way in the cache: their marker folders
    (abandoned ones, older than ``STALE_BUILD_S``, left out)."""
    now = time.time()
    try:
        return sorted(p for p in cache_dir().glob(f"{BUILD_MARKER}*")
                      if p.is_dir() and now - p.stat().st_mtime <= STALE_BUILD_S)  # fmt: skip
    except OSError:
        return []


def wait_for_builds(limit_s: float = 600.0, poll_s: float = 0.2) -> float:
    """Wait until no background build is under way (this process's ended, no other's marker left), at
    most ``limit_s``; the seconds waited."""
    t0 = time.perf_counter()
    for proc in _DETACHED:
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=max(0.0, limit_s - (time.perf_counter() - t0)))
    while building() and time.perf_counter() - t0 < limit_s:
        time.sleep(poll_s)
    return time.perf_counter() - t0


def compile_later(fun: ca.Function, opt: str = "-O2", reverse: bool = False) -> bool:
    """Start compiling ``fun``'s library in a detached, niced process, for later runs to load.

    For a graph that takes a minute to optimise: this run uses a quicker build, the next
    finds the better one in the cache. One build per library at a time (a marker folder in
    the cache, itself the build's working folder); the library appears atomically when
    done. Returns False when compiling is off, there is no disk cache (``CAPAMAN_OPT_CACHE=off``:
    no later run could load it), the library exists or is being built.
    """
    if not enabled() or caching.cache_root() is None:
        return False
    lib = library_path(fun, opt, reverse)
    if lib.is_file():
        return False
    marker = _marker(lib)
    try:
        cache_dir().mkdir(parents=True, exist_ok=True)
        if marker.is_dir() and time.time() - marker.stat().st_mtime > STALE_BUILD_S:
            shutil.rmtree(marker, ignore_errors=True)
        marker.mkdir()  # atomic: a concurrent process that also wants this build backs off
    except OSError:
        return False
    (marker / "f.c").write_text(c_source(fun, reverse))
    out = marker / lib.name
    cmd = " ".join(shlex.quote(str(a)) for a in [compiler(), *_flags(opt), "-o", out, marker / "f.c", "-lm"])
    script = f"{cmd} && mv -f {shlex.quote(str(out))} {shlex.quote(str(lib))}; rm -rf {shlex.quote(str(marker))}"
    _DETACHED.append(subprocess.Popen(
        ["nice", "-n", "10", "sh", "-c", script] if shutil.which("nice") else ["sh", "-c", script],
        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
    ))  # fmt: skip
    log.info("compiling %s at %s in the background for later runs", lib.stem, opt)
    return True


def buffer_call(fun: ca.Function, inputs: list, n: int) -> list:
    """Evaluate a (mapped) Function on sample-major arrays through buffers, without DM conversion.

    Parameters
    ----------
    fun : a Function whose inputs and outputs are (k, n) matrices (or vectors), e.g. ``f.map(n)``.
    inputs : one array per input, (n, k) sample-major (or (k,) for a vector input).
    n : the number of samples (columns of each output).

    Returns
    -------
    One (n, m_j) array per output.
    """
    args = [np.ascontiguousarray(x, dtype=float) for x in inputs]
    outs = [np.empty((n, fun.size1_out(j))) for j in range(fun.n_out())]
    buf, trigger = fun.buffer()
    for i, a in enumerate(args):
        buf.set_arg(i, memoryview(a))
    for j, o in enumerate(outs):
        buf.set_res(j, memoryview(o))
    trigger()
    return outs


EVAL_CHUNK = 4096  # samples per call of a mapped Function on long batches (see chunked_call)
_POOL: list = []  # the thread pool of chunked_call, made on first use, dropped in a forked child


def _drop_pool() -> None:
    _POOL.clear()  # a forked child has none of the parent's threads: it makes its own pool


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_drop_pool)


def _pool(workers: int) -> Any:
    from concurrent.futures import ThreadPoolExecutor

    if not _POOL:
        _POOL.append(ThreadPoolExecutor(max_workers=workers, thread_name_prefix="capaman_opt_eval"))
    return _POOL[0]


def chunked_call(fun: ca.Function, chunk: int, inputs: list, n: int, *, accumulate: bool = False,
                 threads: int = 1) -> list:  # fmt: skip
    """Evaluate ``fun``, mapped over ``chunk`` samples, on ``n`` samples, one chunk per call.

    Building a mapped Function costs several times more per sample than evaluating it (CasADi
    sets up every copy), so long batches reuse one map of a fixed size instead of one map per
    length; the last chunk is padded by repeating its last sample, and the padding's outputs
    are dropped. The results are the same as those of one map over all ``n`` samples.

    Parameters
    ----------
    fun : ``f.map(chunk)`` (samples independent) or ``f.mapaccum(chunk)`` (``accumulate``).
    chunk : the map's size.
    inputs : as for :func:`buffer_call`; with ``accumulate``, the first is the initial state (k,).
    n : the number of samples.
    accumulate : ``fun`` is a ``mapaccum`` whose first output is the state after each sample:
        each chunk then starts from the last state of the one before (run in order).
    threads : chunks evaluated at once on a thread pool (CasADi releases the GIL while it
        evaluates); 1 runs them here, in order.

    Returns
    -------
    One (n, m_j) array per output.
    """
    args = [np.ascontiguousarray(x, dtype=float) for x in inputs]
    first = 1 if accumulate else 0
    outs = [np.empty((n, fun.size1_out(j))) for j in range(fun.n_out())]

    def one(start: int, state: np.ndarray | None = None) -> None:
        stop = min(start + chunk, n)
        m = stop - start
        ins = [a[start:stop] if m == chunk else np.concatenate([a[start:stop], np.repeat(a[stop - 1 : stop],
               chunk - m, axis=0)]) for a in args[first:]]  # fmt: skip
        res = [o[start:stop] if m == chunk else np.empty((chunk, o.shape[1])) for o in outs]
        buf, trigger = fun.buffer()
        for i, a in enumerate(([state] if accumulate else []) + ins):
            buf.set_arg(i, memoryview(a))
        for j, r in enumerate(res):
            buf.set_res(j, memoryview(r))
        trigger()
        if m < chunk:
            for o, r in zip(outs, res, strict=True):
                o[start:stop] = r[:m]

    starts = range(0, n, chunk)
    if accumulate:
        state = args[0]
        for start in starts:
            one(start, state)
            state = np.ascontiguousarray(outs[0][min(start + chunk, n) - 1])
    elif threads > 1 and len(starts) > 1:
        list(_pool(threads).map(one, starts))
    else:
        for start in starts:
            one(start)
    return outs
