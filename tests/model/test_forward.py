"""Forward dynamics from the inverse-dynamics graph: round trip, instability, energy, drive inertia.

References: the motion law itself (round trip), the issue's independent multibody
measurement of the open-loop error growth (about 30x every 0.25 s), and the energy of
the bodies computed from their velocities (platform: m v_H^2 / 2 + omega' I omega / 2;
parallelograms: J_k alpha_dot_k^2 / 2; potential m g z + G_k sin alpha_k), not from M.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from capaman_opt import Cubic, Model
from capaman_opt.model.forward import forward_dynamics, stable_substeps

DEG = math.pi / 180


@pytest.fixture(scope="module")
def model() -> Model:
    return Model()


def _paper_torques(model: Model, h: float, t_end: float):
    law = Cubic(np.radians([[60] * 3, [120] * 3, [60] * 3]), [0.0, 0.5, 1.0])
    t = np.arange(0.0, t_end + 1e-12, h)
    tr, tm = law.sample(t), law.sample(t[:-1] + h / 2)
    tau = model.torques(tr.alpha, tr.alpha_dot, tr.alpha_ddot)
    tau_mid = model.torques(tm.alpha, tm.alpha_dot, tm.alpha_ddot)
    return t, tr, tau, tau_mid


def test_round_trip_reproduces_the_motion_to_fourth_order(model: Model) -> None:
    """The paper's torques fed open loop give back the paper's motion; the error falls 16x per halved step."""
    fd = forward_dynamics(model)
    errs = []
    for h in (1e-3, 5e-4):
        t, tr, tau, tau_mid = _paper_torques(model, h, 0.5)
        res = fd.open_loop(t, tau, tau_mid, np.r_[tr.alpha[0], tr.alpha_dot[0]])
        errs.append(np.max(np.abs(res.alpha - tr.alpha)) / DEG)
    assert errs[0] < 1e-5  # deg, over 0.5 s of an open-loop unstable mechanism
    assert 8 < errs[0] / errs[1] < 32  # fourth order: 16


def test_open_loop_error_growth_matches_the_multibody_measurement(model: Model) -> None:
    """1e-9 N m on every crank grows about 30x per 0.25 s and reaches a few hundredths of a degree in 1 s."""
    fd = forward_dynamics(model)
    t, tr, tau, tau_mid = _paper_torques(model, 1e-3, 1.0)
    x0 = np.r_[tr.alpha[0], tr.alpha_dot[0]]
    base = fd.open_loop(t, tau, tau_mid, x0).alpha
    pert = fd.open_loop(t, tau + 1e-9, tau_mid + 1e-9, x0).alpha
    dev = np.max(np.abs(pert - base), axis=1) / DEG
    at = {s: dev[int(round(s / 1e-3))] for s in (0.25, 0.5, 0.75, 1.0)}
    for a, b in ((0.25, 0.5), (0.5, 0.75), (0.75, 1.0)):
        assert 15 < at[b] / at[a] < 60, (a, b, at)
    assert 0.005 < at[1.0] < 0.1


def _energy(model: Model, alpha: np.ndarray, alpha_dot: np.ndarray) -> float:
    r = model.robot
    d = dict(zip(model.id.name_out(), model.id(alpha, alpha_dot, np.zeros(3)), strict=True))
    v = np.array(d["pose_dot"]).ravel()[:3]
    w = np.array(d["omega"]).ravel()
    rot = np.array(d["R"]).reshape(3, 3, order="F")
    z = float(np.array(d["pose"]).ravel()[2])
    inertia = rot @ np.array(r.platform_inertia_kgm2) @ rot.T
    kinetic = 0.5 * r.platform_mass_kg * v @ v + 0.5 * w @ inertia @ w + 0.5 * np.sum(r.J * alpha_dot**2)
    return kinetic + r.platform_mass_kg * r.gravity_mps2 * z + float(np.sum(r.G * np.sin(alpha)))


def test_energy_is_conserved_in_unforced_motion(model: Model) -> None:
    """No torque, no friction: the mechanism falls under gravity and its energy stays put."""
    fd = forward_dynamics(model)
    t = np.arange(0.0, 0.15 + 1e-12, 1e-3)
    x0 = np.r_[np.radians([70.0, 80.0, 75.0]), 0.5, -0.3, 0.2]
    res = fd.open_loop(t, np.zeros((t.size, 3)), np.zeros((t.size - 1, 3)), x0)
    margin = model.direct(res.alpha)["margin"]
    assert np.all(margin > 0)
    energy = np.array([_energy(model, a, v) for a, v in zip(res.alpha, res.alpha_dot, strict=True)])
    speed = np.max(np.abs(res.alpha_dot))
    assert speed > 5.0  # rad/s: it really moved
    assert np.max(np.abs(energy - energy[0])) < 1e-7 * np.max(np.abs(energy))


def test_accel_inverts_the_inverse_dynamics_with_drive_inertia_and_friction(model: Model) -> None:
    """(M + n^2 J_r) alpha_ddot + h + friction = u at random states, checked through tau_fun."""
    rng = np.random.default_rng(3)
    j_refl = np.array([0.002, 0.004, 0.0])
    fd = forward_dynamics(model, j_refl)
    cv, cc, eps = np.array([0.01, 0.02, 0.0]), np.array([0.05, 0.0, 0.03]), 0.02
    for _ in range(5):
        a = np.radians(rng.uniform(50, 110, 3))
        ad = rng.uniform(-3, 3, 3)
        u = rng.uniform(-1, 1, 3)
        acc = np.array(fd.accel(a, ad, u, cv, cc, eps)).ravel()
        tau = np.array(model.tau_fun(a, ad, acc)).ravel()
        resid = tau + j_refl * acc + cv * ad + cc * np.tanh(ad / eps) - u
        assert np.max(np.abs(resid)) < 1e-10


def test_cache_and_substeps(model: Model) -> None:
    assert forward_dynamics(model) is forward_dynamics(model)
    assert forward_dynamics(model, [0.001, 0, 0]) is not forward_dynamics(model)
    j = np.full(3, 0.0115)
    assert stable_substeps(0.001, j, np.zeros(3), np.zeros(3), 0.01) == 1
    assert stable_substeps(0.004, j, np.zeros(3), np.zeros(3), 0.01) == 4
    # Coulomb 0.1 N m regularised at 0.01 rad/s: slope 10 N m s/rad over 0.0115 kg m^2 needs h <= 1.15 ms.
    assert stable_substeps(0.004, j, np.full(3, 0.1), np.zeros(3), 0.01) == 4
    assert stable_substeps(0.004, j, np.full(3, 0.5), np.zeros(3), 0.01) == math.ceil(0.004 * 50 / 0.0115)


def test_hold_interval_is_substeps_of_rk4(model: Model) -> None:
    """One held period of k substeps equals k open-loop RK4 steps under the same constant torque."""
    fd = forward_dynamics(model)
    x0 = np.r_[np.radians([62.0, 66.0, 70.0]), 0.2, -0.1, 0.3]
    u = np.array([0.7, 0.6, 0.65])
    held = np.array(fd.hold(4)(x0, u, 0.004, np.zeros(3), np.zeros(3), 1.0)).ravel()
    t = np.linspace(0.0, 0.004, 5)
    ref = fd.open_loop(t, np.tile(u, (5, 1)), np.tile(u, (4, 1)), x0)
    np.testing.assert_allclose(held, np.r_[ref.alpha[-1], ref.alpha_dot[-1]], rtol=0, atol=1e-13)
