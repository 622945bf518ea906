"""One problem through both timing methods, where they coincide (as rockit runs one optimal
control problem through every transcription).

The paper's cubic law with given segment times is both the cubic-times method's only
feasible point when ``segment_bounds`` pin the times, and, as the geometry of a ``Cubic``
motion retimed by the path method, that method's initial timing ("the given motion",
sigma linear in t). Two different constructions of the same motion: the torques and the
objective must agree to rounding. On one segment, the least time of the cubic law is
found by the path method's exact uniform stretch (``least_feasible_duration``) and by the
cubic-times NLP (IPOPT on sampled limits, then the dense check): without the grid's
tightening they must agree to the solver's tolerance.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from capaman_opt import timing as T
from capaman_opt.limits import Limits
from capaman_opt.model import Model
from capaman_opt.motion import Cubic

DEG = math.pi / 180
W = np.radians([[60, 65, 70], [110, 90, 120], [70, 60, 80]])
TIMES = np.array([0.0, 0.4, 1.0])  # unequal segments, not in proportion to their lengths


@pytest.fixture(scope="module")
def model() -> Model:
    return Model()


@pytest.mark.parametrize("kind", ["min_torque_squared", "min_peak_torque"])
def test_both_methods_give_the_same_cubic_law_with_given_times(model: Model, kind: str) -> None:
    lim = Limits(torque=2.0, speed=400 * DEG)
    pinned = np.column_stack([np.diff(TIMES), np.diff(TIMES)])
    cubic = T.solve(T.CubicTimesProblem(W, lim, T.Objective(kind), duration=1.0, segment_bounds=pinned, model=model))
    path = T.solve(T.TimingProblem(T.MotionPath(Cubic(W, TIMES)), lim, T.Objective(kind), duration=1.0, model=model))
    assert cubic.optimal and path.optimal, (cubic.message, path.message)
    np.testing.assert_allclose(cubic.stats["segment_times_s"], np.diff(TIMES), rtol=1e-12)
    assert path.initial.label == "the given motion"
    t = np.linspace(0.0, 1.0, 2001)
    a, b = cubic.sample(t), path.initial.schedule.sample(t)
    for name in ("alpha", "alpha_dot", "alpha_ddot", "alpha_dddot"):
        np.testing.assert_allclose(getattr(b, name), getattr(a, name), atol=1e-10, err_msg=name)
    tau_c = model.torques(a.alpha, a.alpha_dot, a.alpha_ddot)
    tau_p = model.torques(b.alpha, b.alpha_dot, b.alpha_ddot)
    np.testing.assert_allclose(tau_p, tau_c, atol=1e-10)
    # Both objectives come from the same dense check grid (uniform in time plus both sides of
    # each waypoint), so they agree to rounding.
    assert path.initial.objective_value == pytest.approx(cubic.objective_value, rel=1e-12)
    # The cubic law is one of the path method's timings: its optimum cannot be worse.
    assert path.objective_value <= cubic.objective_value * (1 + 1e-9)


@pytest.mark.parametrize("per_crank", [False, True])
@pytest.mark.parametrize(
    "lim",
    [Limits(torque=1.5, speed=300 * DEG), Limits(torque=1.2), Limits(speed=250 * DEG, accel=3000 * DEG)],
    ids=["torque+speed", "torque", "speed+accel"],
)
def test_least_time_of_the_cubic_law_agrees_between_methods(model: Model, lim: Limits, per_crank: bool) -> None:
    w = np.radians([[60, 62, 64], [115, 100, 90]])  # one segment: the cubic law is the path method's own
    tr = T.Transcription(tighten=0.0)  # no margin on the grid: both are then exact up to IPOPT's tolerance
    cubic = T.solve(T.CubicTimesProblem(w, lim, T.Objective(), per_crank=per_crank, model=model), tr)
    path = T.solve(T.TimingProblem(T.LinearPath(w), lim, T.Objective(), model=model), tr)
    assert cubic.optimal and path.optimal, (cubic.message, path.message)
    assert path.initial.label == "the paper's cubic timing stretched to its least feasible duration"
    stretch = path.initial.schedule.duration  # exact: bisection on the uniform stretch of the law
    # IPOPT (tol 1e-8) on the sampled limits, re-tightened by 1.5x any dense excess (~1e-8).
    assert cubic.duration == pytest.approx(stretch, rel=1e-7)
    assert path.duration < stretch  # the path method's own optimum leaves the cubic law
