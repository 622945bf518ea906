"""min_time against TOPP-RA (Pham & Pham 2018, PyPI ``toppra``), an independent time-optimal
path parameterisation fed the package's own inverse dynamics.

TOPP-RA runs its Interpolation scheme on 1001 gridpoints with the constant-acceleration
parametrizer (whose output is its optimal profile itself); both solvers must agree within
0.5 %, and the package's motion, resampled densely here, must keep every limit within 0.1 %.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import toppra
import toppra.algorithm as algo
import toppra.constraint as constraint

from capaman_opt import timing as T
from capaman_opt.limits import Limits
from capaman_opt.model import Model

DEG = math.pi / 180
toppra.setup_logging("WARNING")


@pytest.fixture(scope="module")
def model() -> Model:
    return Model()


def toppra_duration(model: Model, a: np.ndarray, b: np.ndarray, tau: float, v: float) -> float:
    def inv_dyn(q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        return model.torques(q[None], qd[None], qdd[None])[0]

    path = toppra.SplineInterpolator([0.0, 1.0], np.array([a, b]))  # two points: a straight line
    pc_v = constraint.JointVelocityConstraint(np.array([[-v, v]] * 3))
    pc_t = constraint.JointTorqueConstraint(
        inv_dyn,
        np.array([[-tau, tau]] * 3),
        np.zeros(3),
        discretization_scheme=constraint.DiscretizationType.Interpolation,
    )
    inst = algo.TOPPRA([pc_v, pc_t], path, gridpoints=np.linspace(0, 1, 1001), parametrizer="ParametrizeConstAccel")
    traj = inst.compute_trajectory(0, 0)
    assert traj is not None, "TOPP-RA found no parameterisation"
    return float(traj.duration)


@pytest.mark.parametrize(
    ("a_deg", "b_deg", "tau", "v_degps"),
    [
        ((60, 60, 60), (120, 120, 120), 1.5, 300.0),  # the paper's stroke, torque- and speed-limited
        ((55, 70, 65), (100, 80, 120), 1.2, 200.0),  # cranks moving by different amounts
    ],
)
def test_min_time_agrees_with_toppra(model: Model, a_deg, b_deg, tau: float, v_degps: float) -> None:
    a, b, v = np.radians(a_deg), np.radians(b_deg), v_degps * DEG
    lim = Limits(torque=tau, speed=v)
    r = T.solve(T.TimingProblem(T.LinearPath(np.array([a, b])), lim, model=model), T.Transcription(grid_points=1000))
    assert r.optimal, r.message
    ref = toppra_duration(model, a, b, tau, v)
    assert r.duration == pytest.approx(ref, rel=5e-3)
    # Dense resampling done here, 50 samples per grid interval.
    tr = r.sample(np.linspace(0.0, r.duration, 50001))
    torque = model.torques(tr.alpha, tr.alpha_dot, tr.alpha_ddot)
    assert np.max(np.abs(torque)) <= tau * (1 + 1e-3)
    assert np.max(np.abs(tr.alpha_dot)) <= v * (1 + 1e-3)
