"""Timing schedules are motions (``motion.Motion``): their third derivative is the time
derivative of their acceleration (checked here by central differences), and the caches of
built solvers stay bounded."""

from __future__ import annotations

import math

import numpy as np
import pytest

from capaman_opt import timing as T
from capaman_opt.limits import Limits
from capaman_opt.model import Model
from capaman_opt.motion import Motion, Sine

DEG = math.pi / 180
W = np.radians([[62, 58, 66], [95, 75, 112], [118, 104, 84], [70, 64, 60]])


@pytest.fixture(scope="module")
def model() -> Model:
    return Model()


def assert_third_derivative(sched: Motion, t: np.ndarray, atol: float) -> None:
    h = 1e-6
    tr = sched.sample(t)
    assert tr.alpha_dddot is not None and tr.alpha_dddot.shape == (len(t), 3)
    fd = (sched.sample(t + h).alpha_ddot - sched.sample(t - h).alpha_ddot) / (2 * h)
    np.testing.assert_allclose(tr.alpha_dddot, fd, atol=atol)


def interior(sched, knots: np.ndarray, n: int = 401) -> np.ndarray:
    """Sample times away (by 1e-4 of the duration) from the knots where the jerk jumps."""
    t = np.linspace(0.0, sched.duration, n)[1:-1]
    if len(knots) == 0:
        return t
    return t[np.min(np.abs(t[:, None] - np.asarray(knots)[None, :]), axis=1) > 1e-4 * sched.duration]


def test_paper_schedules_are_motions_with_their_jerk() -> None:
    line = T.LinearPath(W)
    wave = T.MotionPath(Sine(np.radians([80, 85, 90]), np.radians([15, 10, 12]), [1.0, 0.5, 0.8], [0, 1, 2], 1.0))
    times = np.array([[0.0] * 3, [0.3, 0.25, 0.35], [0.6, 0.7, 0.65], [1.0] * 3])
    cases = [
        (T.LinearSchedule(line, line.waypoint_sigma, np.array([0.0, 0.3, 0.6, 1.0])), [0.3, 0.6]),
        (T.BlendSchedule(wave, np.array([0.0, 1.0]), np.array([0.0, 1.2])), []),  # smooth: no knots inside
        (T.PerCrankSchedule(W, times), np.unique(times)),
    ]
    for sched, knots in cases:
        assert isinstance(sched, Motion) and sched.t_start == 0.0
        scale = np.max(np.abs(sched.sample(np.linspace(0, sched.duration, 101)).alpha_ddot)) / sched.duration
        assert_third_derivative(sched, interior(sched, knots), atol=1e-5 * scale)


def test_solved_grid_schedule_has_its_jerk(model: Model) -> None:
    lim = Limits(torque=1.2, speed=250 * DEG, jerk=2e5 * DEG)  # jerk: linear-a intervals and ramps
    r = T.solve(T.TimingProblem(T.SplinePath(W), lim, T.Objective(), model=model), T.Transcription(grid_points=60))
    assert r.optimal, r.message
    sched = r.schedule
    assert isinstance(sched, Motion)
    t = interior(sched, sched.t_nodes, 2001)
    scale = np.max(np.abs(sched.sample(t).alpha_dddot))
    assert_third_derivative(sched, t, atol=1e-4 * scale)
    # The exported samples carry it too, held at zero after the end.
    tr = r.sample_rate(1000.0)
    assert tr.alpha_dddot is not None and np.all(tr.alpha_dddot[tr.t > sched.duration] == 0)


def test_cache_info_counts_builds_of_each_method(model: Model) -> None:
    w = np.radians([[60, 60, 60], [100, 90, 80]])
    lim = Limits(torque=1.5, speed=300 * DEG)
    before = T.cache_info()
    T.solve(T.CubicTimesProblem(w, lim, T.Objective(), model=model), T.Transcription(samples_per_segment=9))
    mid = T.cache_info()
    T.solve(T.CubicTimesProblem(w, Limits(torque=1.4, speed=280 * DEG), model=model),
            T.Transcription(samples_per_segment=9))  # fmt: skip
    after = T.cache_info()
    assert mid["cubic"].builds >= before["cubic"].builds
    assert after["cubic"].builds == mid["cubic"].builds and after["cubic"].hits > mid["cubic"].hits
    assert all(i.size <= i.maxsize for i in after.values())
