"""Screened path NLPs (IPOPT holds only the limit rows that may bind) against the whole NLP
of the same grid: the same optimum, every limit held on an independent dense resampling, and
far fewer rows in the solves."""

from __future__ import annotations

import math

import numpy as np
import pytest

from capaman_opt import timing as T
from capaman_opt.limits import Limits
from capaman_opt.model import Model
from capaman_opt.timing import path_method

DEG = math.pi / 180
SPLINE = np.radians([[62, 58, 66], [95, 75, 112], [118, 104, 84], [70, 64, 60]])
ALL = Limits(
    torque=1.2, speed=250 * DEG, accel=4000 * DEG, stall_torque=1.6, no_load_speed=420 * DEG, torque_rate=60.0,
    jerk=2e5 * DEG, alpha_min=45 * DEG, alpha_max=135 * DEG, stroke=0.04, cone=20 * DEG,
)  # fmt: skip
TOL = 1e-3  # the package's limit tolerance (0.1 %), as in test_timing


@pytest.fixture(scope="module")
def model() -> Model:
    return Model()


def both(model: Model, lim: Limits, kind: str, n: int, **kw) -> tuple[T.TimingResult, T.TimingResult]:
    pb = T.TimingProblem(T.SplinePath(SPLINE), lim, T.Objective(kind), model=model, **kw)
    screened = T.solve(pb, T.Transcription(grid_points=n))
    whole = T.solve(pb, T.Transcription(grid_points=n, screen=False))
    return screened, whole


def held_densely(model: Model, r: T.TimingResult, lim: Limits) -> None:
    """Torque, speed, acceleration and the motor line at 20 kHz from the model, not the package's check."""
    tr = r.sample_rate(20000.0)
    tau = model.torques(tr.alpha, tr.alpha_dot, tr.alpha_ddot)
    assert np.max(np.abs(tau)) <= lim.torque * (1 + TOL)
    assert np.max(np.abs(tr.alpha_dot)) <= lim.speed * (1 + TOL)
    if lim.accel is not None:
        assert np.max(np.abs(tr.alpha_ddot)) <= lim.accel * (1 + TOL)
    if lim.stall_torque is not None:
        assert np.max(np.abs(tau) / lim.stall_torque + np.abs(tr.alpha_dot) / lim.no_load_speed) <= 1 + TOL


def test_min_time_under_every_limit_is_the_whole_nlps(model: Model) -> None:
    screened, whole = both(model, ALL, "min_time", 150)
    assert screened.optimal and whole.optimal, (screened.message, whole.message)
    assert "screen_rounds" in screened.stats and "screen_rounds" not in whole.stats
    # IPOPT's tolerance (1e-8 on the scaled problem) is ~1e-6 on the time; the rows left out may
    # be over their (tightened) bound by 1e-6 at most.
    assert screened.duration == pytest.approx(whole.duration, rel=1e-5)
    held_densely(model, screened, ALL)
    # The limits that bind in the whole NLP bind here, crank by crank; one more may be at its
    # bound here that is within 0.1 % of it there (the two optima differ by IPOPT's tolerance).
    ours, theirs = ({b.split(" (")[0] for b in r.binding} for r in (screened, whole))
    assert theirs <= ours
    margin = {c.label: c.margin_rel for c in whole.checks}
    assert all(margin[b] < 1e-3 for b in ours - theirs), (ours - theirs, margin)
    # Its solves held under half of the rows of the whole NLP.
    assert screened.stats["rows_solved"] < 0.5 * whole.stats["rows_solved"]


@pytest.mark.parametrize("kind", ["min_torque_squared", "weighted"])
def test_energy_objectives_with_a_duration_are_the_whole_nlps(model: Model, kind: str) -> None:
    lim = Limits(torque=1.2, speed=250 * DEG, accel=4000 * DEG)
    screened, whole = both(model, lim, kind, 200, duration=1.0)
    assert screened.optimal and whole.optimal, (screened.message, whole.message)
    assert "screen_rounds" in screened.stats
    assert screened.objective_value == pytest.approx(whole.objective_value, rel=1e-6)
    np.testing.assert_allclose(screened.sample_rate(500.0).alpha, whole.sample_rate(500.0).alpha, atol=1e-5)
    held_densely(model, screened, lim)


def test_rounds_add_the_rows_a_relaxation_breaks(model: Model, monkeypatch: pytest.MonkeyPatch) -> None:
    """Starting from almost no rows (only the crank nearest its bounds at each point), the rounds
    find every row that binds: the optimum is still the whole NLP's."""
    monkeypatch.setattr(path_method, "SCREEN_START", 2.0)
    screened, whole = both(model, ALL, "min_time", 150)
    assert screened.optimal, screened.message
    assert screened.stats["screen_rounds"][0] > 1  # the least-time solve's rounds
    assert screened.duration == pytest.approx(whole.duration, rel=1e-5)
    held_densely(model, screened, ALL)


def test_too_many_rounds_fall_back_to_the_whole_nlp(model: Model, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(path_method, "SCREEN_START", 2.0)
    monkeypatch.setattr(path_method, "SCREEN_ROUNDS", 1)
    screened, whole = both(model, ALL, "min_time", 150)
    assert screened.optimal, screened.message
    assert screened.stats["screen_rounds"][0] == -1  # the whole NLP solved it
    assert screened.duration == pytest.approx(whole.duration, rel=1e-6)
