"""The exported table's upsampling: the vectorised quintic Hermite against SciPy's BPoly."""

from __future__ import annotations

import numpy as np
from scipy.interpolate import BPoly

from capaman_opt.quake.mapping import _upsampled


# ---------------------------------------------------------------- the exported table's upsampling
def test_vectorised_quintic_hermite_matches_scipy() -> None:
    rng = np.random.default_rng(2)
    t = 0.005 * np.arange(400)
    d, v, a = (rng.normal(size=(400, 2)) for _ in range(3))
    tn, *outs = _upsampled(t, d, v, a, 1000.0)
    for j in range(2):
        ref = BPoly.from_derivatives(t, np.column_stack([d[:, j], v[:, j], a[:, j]]))
        for k, out in enumerate(outs):
            want = ref(tn, nu=k) if k else ref(tn)
            np.testing.assert_allclose(out[:, j], want, rtol=0, atol=1e-13 * np.max(np.abs(want)))
