"""The model's numeric Functions compiled to C, cached on disk across processes.

CasADi's virtual machine runs the model's graphs (about 2,000-3,000 SX instructions a
sample) at ~5e4 samples/s; the same graph generated as C and compiled at ``-O2`` runs
about 10x faster, and compiling takes ~0.3 s. So every Function the model evaluates
numerically over many samples is compiled once per machine: the generated C source,
CasADi's version, the compiler's identity and the flags make the key of a shared library
in the cache folder, which any later process loads at once.

- Cache folder: ``$CAPAMAN_OPT_CACHE``, else ``$XDG_CACHE_HOME/capaman_opt``, else
  ``~/.cache/capaman_opt`` (created on first use; libraries are written atomically, so
  concurrent processes and Dask workers may share it).
- ``CAPAMAN_OPT_JIT=0`` turns compilation off (the VM is used).
- Without a C compiler (or if compiling fails) the VM is used and a warning says so once.

Symbolic work (AD, NLPs) always uses the SX Functions; only numeric batch evaluation
goes through these libraries.
"""

from __future__ import annotations

import functools
import hashlib
import logging
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca

log = logging.getLogger(__name__)
FLAGS = ("-O2", "-fPIC", "-shared")
_WARNED: list[str] = []


def cache_dir() -> Path:
    """The folder of compiled libraries (see the module docstring)."""
    env = os.environ.get("CAPAMAN_OPT_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "capaman_opt"


def enabled() -> bool:
    """False when ``CAPAMAN_OPT_JIT`` is 0/false/off, or no C compiler is found (said once)."""
    if os.environ.get("CAPAMAN_OPT_JIT", "1").strip().lower() in ("0", "false", "off", "no"):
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


def library_key(fun: ca.Function) -> tuple[str, str]:
    """(key, C source) of a Function: what its compiled library is named after."""
    with tempfile.TemporaryDirectory() as tmp:
        name = f"{fun.name()}.c"
        cwd = os.getcwd()
        os.chdir(tmp)  # Function.generate writes into the current folder
        try:
            fun.generate(name)
        finally:
            os.chdir(cwd)
        source = (Path(tmp) / name).read_text()
    h = hashlib.sha256()
    for part in (source, ca.__version__, _compiler_id(), " ".join(FLAGS)):
        h.update(part.encode())
        h.update(b"\0")
    return h.hexdigest()[:24], source


def compile_function(fun: ca.Function) -> ca.Function:
    """``fun`` as a compiled external Function (from the disk cache when there), else ``fun``.

    Parameters
    ----------
    fun : an SX Function with numeric use (no free variables).

    Returns
    -------
    A Function with the same inputs and outputs, evaluated by compiled C; ``fun`` itself
    when compilation is off or fails (said once, as a warning).
    """
    if not enabled():
        return fun
    try:
        key, source = library_key(fun)
        folder = cache_dir()
        lib = folder / f"{fun.name()}_{key}.so"
        if not lib.is_file():
            _build(source, lib)
        return ca.external(fun.name(), str(lib))
    except (OSError, RuntimeError, subprocess.SubprocessError) as e:
        _warn_once(f"compiling the model failed ({str(e).strip().splitlines()[-1][:200]}); using CasADi's VM")
        return fun


def _build(source: str, lib: Path) -> None:
    """Compile ``source`` into ``lib`` atomically (a temporary name, then a rename)."""
    lib.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=lib.parent) as tmp:
        src = Path(tmp) / "f.c"
        src.write_text(source)
        out = Path(tmp) / lib.name
        res = subprocess.run(
            [compiler(), *FLAGS, "-o", str(out), str(src), "-lm"], capture_output=True, text=True, timeout=600
        )
        if res.returncode != 0:
            raise RuntimeError(f"{compiler()} failed: {res.stderr.strip()[-400:]}")
        os.replace(out, lib)
    log.info("compiled %s into %s", lib.stem, lib.parent)
