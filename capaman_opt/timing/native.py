"""The least-time solves compiled from C (``least_time.c``): the reachability pass and the chain
interior point, step for step as their NumPy forms in ``reach`` and ``chain``.

Built once per machine into the cache of ``model.compiled`` (keyed by the source, the compiler
and its flags) and loaded with ``ctypes``; without a C compiler (or with ``CAPAMAN_OPT_JIT=0``)
the functions here return None and ``reach`` and ``chain`` run their NumPy forms (the same
answers to rounding, several times slower).
"""

from __future__ import annotations

import ctypes
import functools
from pathlib import Path

import numpy as np

from capaman_opt.model import compiled

SOURCE = Path(__file__).with_name("least_time.c")
_F64 = np.ctypeslib.ndpointer(np.float64, flags="C_CONTIGUOUS")
_I32 = np.ctypeslib.ndpointer(np.int32, flags="C_CONTIGUOUS")
_INT, _DBL = ctypes.c_int, ctypes.c_double


def library() -> ctypes.CDLL | None:
    """The compiled library (built on first use), or None when compiling is off or failed."""
    return _library(compiled.enabled())


@functools.lru_cache(maxsize=2)
def _library(jit: bool) -> ctypes.CDLL | None:
    # keyed by whether compiling is on (CAPAMAN_OPT_JIT), as the compiled sweeps are
    lib = compiled.compile_source("least_time", SOURCE.read_text()) if jit else None
    if lib is None:
        return None
    dll = ctypes.CDLL(str(lib))
    dll.chain_ipm.argtypes = [_INT, _I32, *[_F64] * 6, _DBL, _DBL, _DBL, _DBL, _DBL, _INT, _F64]
    dll.chain_ipm.restype = _INT
    dll.reach_pass.argtypes = [_INT, _INT, *[_F64] * 5, _DBL, _DBL, _DBL, _F64, _F64, _F64, _F64]
    dll.reach_pass.restype = _INT
    dll.stage_rows.argtypes = [_INT, _INT, _I32, *[_F64] * 5, _DBL, _DBL, _DBL, _F64, _F64, _F64]
    dll.stage_rows.restype = _INT
    return dll


def f64(a: np.ndarray) -> np.ndarray:
    """``a`` as a C-contiguous float64 array (no copy when it is one already)."""
    return np.ascontiguousarray(a, dtype=np.float64)
