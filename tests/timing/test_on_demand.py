"""What ``timing.solve`` makes only when it is read (issue 23): the initial timing, its dense
check and the phase plane; the words of the maximum velocity curve only for an infeasible problem."""

from __future__ import annotations

import math

import numpy as np
import pytest

from capaman_opt import timing as T
from capaman_opt.limits import Limits
from capaman_opt.model import Model

DEG = math.pi / 180
ISSUE = np.radians([[60, 80, 100], [110, 120, 70]])


@pytest.fixture(scope="module")
def model() -> Model:
    return Model()


@pytest.mark.parametrize(
    "lim",
    [Limits(torque=1.0, speed=6.0), Limits(torque=1.0, accel=300.0), Limits(speed=3.0),
     Limits(torque=1.2, stall_torque=1.6, no_load_speed=420 * DEG)],  # the motor line: its bisection
)  # fmt: skip
def test_the_initial_timing_is_made_when_read_and_touches_a_limit(model: Model, lim: Limits) -> None:
    r = T.solve(T.TimingProblem(T.LinearPath(ISSUE), lim, model=model), T.Transcription(grid_points=100))
    assert r.optimal, r.message
    ini = r.initial
    if r.stats["solver"] == "reachability pass":  # it needs no start: nothing made by the solve
        assert "_made" not in vars(ini)
    assert "_data" not in vars(r.phase)
    assert ini.label.endswith("stretched to its least feasible duration")
    # The paper's cubic stretched to its least feasible duration: some limit exactly at its bound on the
    # dense check (no excess; the closest within 1e-9), judged from the model's own evaluation here.
    ev = ini.evaluation
    ratios = []
    if lim.torque is not None:
        ratios.append(np.max(np.abs(ev.tau)) / lim.torque)
    if lim.speed is not None:
        ratios.append(np.max(np.abs(ev.traj.alpha_dot)) / lim.speed)
    if lim.accel is not None:
        ratios.append(np.max(np.abs(ev.traj.alpha_ddot)) / lim.accel)
    if lim.stall_torque is not None:  # the motor line: |tau| / stall + |alpha_dot| / no_load <= 1
        ratios.append(np.max(np.abs(ev.tau) / lim.stall_torque + np.abs(ev.traj.alpha_dot) / lim.no_load_speed))
    assert max(ratios) == pytest.approx(1.0, abs=1e-9)
    assert ini.objective_value == pytest.approx(ini.schedule.duration, rel=1e-12)  # min_time: its duration
    # The figure's data, read: the optimum under the maximum velocity curve.
    ph = r.phase
    assert np.all(ph.b <= ph.b_max * (1 + 1e-6) + 1e-9)


def test_an_infeasible_least_time_names_where_no_speed_meets_the_limits(model: Model) -> None:
    """A spline through 60 deg between two waypoints at 85 deg: the static torque at 60 deg is above the
    limit, at the ends below it. The pass finds no timing; the message says where and why."""
    way = np.radians([[85, 85, 85], [60, 60, 60], [85, 85, 85]])
    z = np.zeros((2, 3))
    g_end, g_mid = np.abs(model.torques(np.array([way[0], way[1]]), z, z)).max(axis=1)
    assert g_mid > g_end
    lim = Limits(torque=0.5 * (g_end + g_mid))
    r = T.solve(T.TimingProblem(T.SplinePath(way), lim, model=model), T.Transcription(grid_points=100))
    assert r.status is T.Status.INFEASIBLE
    assert "no speed or acceleration keeps every torque within the limits" in r.message
    assert "between waypoints" in r.message or "at waypoint 2" in r.message
