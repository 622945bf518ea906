"""The fit's warm start: the not-a-knot spline derivatives in NumPy against SciPy's CubicSpline."""

from __future__ import annotations

import numpy as np
import pytest


# ---------------------------------------------------------------- the fit's warm start
@pytest.mark.parametrize("n", [4, 5, 9, 1201])
def test_not_a_knot_derivatives_match_scipy(n: int) -> None:
    from scipy.interpolate import CubicSpline

    from capaman_opt.quake.fit.nodes import not_a_knot

    rng = np.random.default_rng(n)
    for t in (0.002 * np.arange(n), np.cumsum(rng.uniform(0.3, 3.0, n))):  # uniform knots, and uneven ones
        y = np.cumsum(rng.normal(size=(n, 3)), axis=0)
        ref = CubicSpline(t, y, axis=0)
        for got, want in zip(not_a_knot(t, y), (ref(t, 1), ref(t, 2), 6.0 * ref.c[0]), strict=True):
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * np.max(np.abs(want)))
    with pytest.raises(ValueError, match="at least 4 knots"):
        not_a_knot(np.arange(3.0), np.zeros((3, 1)))
