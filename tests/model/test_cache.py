"""Caches stay bounded: a survey of many record lengths must not grow memory without end."""

from __future__ import annotations

import numpy as np

from capaman_opt import Model
from capaman_opt.model.model import MAP_CACHE_SIZE


def test_model_mapped_functions_are_bounded_and_reused() -> None:
    m = Model()
    a = np.full((1, 3), np.radians(70.0))
    for n in range(1, MAP_CACHE_SIZE + 10):
        m.torques(np.repeat(a, n, axis=0), np.zeros((n, 3)), np.zeros((n, 3)))
    assert m.mapped("tau_fun", 5) is m.mapped("tau_fun", 5)
    assert m.mapped("tau_fun", 5) is not m.mapped("tau_fun", 6)
    # the cache never holds more than its size, whatever the number of sample counts seen
    info = m.cache_info()
    assert info["mapped"] <= info["mapped_max"] == MAP_CACHE_SIZE
