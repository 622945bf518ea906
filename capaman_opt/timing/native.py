"""The least-time solves compiled from C (``least_time.c``): the rows of the intervals
(``stage_rows``), the reachability pass (``reach_pass``) and the chain interior point with its
rounds of rows (``chain_least_time``), step for step as their NumPy forms in ``reach`` and ``chain``.

Built once per machine into the cache of ``model.compiled`` (keyed by the source, the compiler
and its flags) and loaded with ``ctypes``; without a C compiler (or with ``CAPAMAN_OPT_JIT=0``)
the functions here return None and ``reach`` and ``chain`` run their NumPy forms (the same
answers to rounding, several times slower).
"""

from __future__ import annotations

import ctypes
import functools
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from capaman_opt.model import compiled

SOURCE = Path(__file__).with_name("least_time.c")
# Arrays go in as bare addresses (``call``): numpy's ``ndpointer`` checks cost ~3 us an argument, a tenth
# of a small solve's time.
_F64 = _I32 = ctypes.c_void_p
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
    dll.chain_least_time.argtypes = [_INT, _INT, *[_F64] * 7, *[_DBL] * 8, _INT, _INT, _F64, _F64]
    dll.chain_least_time.restype = _INT
    dll.reach_pass.argtypes = [_INT, _INT, *[_F64] * 5, _DBL, _DBL, _DBL, _F64, _F64, _F64, _F64]
    dll.reach_pass.restype = _INT
    dll.stage_rows.argtypes = [_INT, _INT, _I32, *[_F64] * 5, _DBL, _DBL, _DBL, _F64, _F64, _F64]
    dll.stage_rows.restype = _INT
    return dll


def call(fn: Callable[..., int], *args: Any) -> int:
    """``fn(*args)`` with every array passed by address: integer arrays as C-contiguous int32, the others
    (booleans too) as C-contiguous float64. Converted copies live until the call returns; an output must
    already be C-contiguous float64, or C would write into such a copy."""
    keep, conv = [], []
    for a in args:
        if isinstance(a, np.ndarray):
            arr = np.ascontiguousarray(a, dtype=np.int32 if a.dtype.kind in "iu" else np.float64)
            keep.append(arr)
            conv.append(arr.__array_interface__["data"][0])
        else:
            conv.append(a)
    return fn(*conv)
