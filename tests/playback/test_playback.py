"""Closed-loop playback: tracking with and without feed-forward, servo period, mass error, saturation.

References are computed here, independently of the playback code: a linear model of the
plant at an operating point (M0 and K0 by finite differences of the model's torques),
discretised exactly under a zero-order hold (scipy ``expm``) and closed by the discrete
PID written out from MODEL.md section 11; its error history, its spectral radius and its
L1 gain (a bound on the error for a bounded torque error) are what the playback is held to.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.linalg import expm

from capaman_opt import Cubic, InfeasibleError, Model, Sine
from capaman_opt.playback import CrankTable, PlaybackSettings, play

DEG = math.pi / 180
GAINS = {"kp": (150.0,) * 3, "ki": (3000.0,) * 3, "kd": (2.5,) * 3}  # N m/rad, N m/(rad s), N m s/rad


@pytest.fixture(scope="module")
def model() -> Model:
    return Model()


def _table(model: Model, law, duration: float) -> CrankTable:
    t = np.linspace(0.0, duration, int(round(duration * 1000)) + 1)
    tr = law.sample(t)
    return CrankTable(t, tr.alpha, model.torques(tr.alpha, tr.alpha_dot, tr.alpha_ddot), source="test table")


@pytest.fixture(scope="module")
def paper(model: Model) -> CrankTable:
    """The paper's example as a 1 kHz table with the model's torques."""
    return _table(model, Cubic(np.radians([[60] * 3, [120] * 3, [60] * 3]), [0.0, 0.5, 1.0]), 1.0)


SINE = Sine(np.full(3, 65 * DEG), np.full(3, 2 * DEG), np.full(3, 1.5), np.array([0, 2, 4]) * math.pi / 3, 1.0)


# ---------------------------------------------------------------------- the independent linear loop
def _linear_plant(model: Model, alpha0: np.ndarray, period: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Ad, Bd, h0): exact ZOH discretisation of M0 d'' + K0 d = u - h0 about alpha0 (finite differences)."""
    z = np.zeros(3)
    h0 = model.torques(alpha0, z, z)[0]
    m0 = np.column_stack([model.torques(alpha0, z, np.eye(3)[i])[0] - h0 for i in range(3)])
    step = 1e-6
    k0 = np.column_stack([
        (model.torques(alpha0 + step * np.eye(3)[i], z, z)[0] - model.torques(alpha0 - step * np.eye(3)[i], z, z)[0])
        / (2 * step)
        for i in range(3)
    ])  # fmt: skip
    minv = np.linalg.inv(m0)
    ac = np.block([[np.zeros((3, 3)), np.eye(3)], [-minv @ k0, np.zeros((3, 3))]])
    bc = np.vstack([np.zeros((3, 3)), minv])
    big = expm(np.block([[ac, bc], [np.zeros((3, 9))]]) * period)
    return big[:6, :6], big[:6, 6:], h0


def _pid_step(e: np.ndarray, integ: np.ndarray, e_prev: np.ndarray, period: float, g: dict) -> tuple:
    integ = integ + period * e
    u = np.asarray(g["kp"]) * e + np.asarray(g["ki"]) * integ + np.asarray(g["kd"]) * (e - e_prev) / period
    return u, integ


def _spectral_radius(model: Model, alpha0: np.ndarray, period: float, g: dict) -> float:
    """Of the linear loop (d, d', I, e_prev), built column by column from its own step."""
    ad, bd, _ = _linear_plant(model, alpha0, period)
    cols = []
    for i in range(12):
        s = np.eye(12)[i]
        x, integ, e_prev = s[:6], s[6:9], s[9:12]
        e = -x[:3]
        u, integ = _pid_step(e, integ, e_prev, period, g)
        cols.append(np.concatenate([ad @ x + bd @ u, integ, e]))
    return float(np.max(np.abs(np.linalg.eigvals(np.column_stack(cols)))))


def _bandwidth_gains(model: Model, alpha0: np.ndarray, bw: float) -> dict:
    z = np.zeros(3)
    j = np.array([model.torques(alpha0, z, np.eye(3)[i])[0][i] - model.torques(alpha0, z, z)[0][i] for i in range(3)])
    w = 2 * math.pi * bw
    return {"kp": 3 * j * w**2, "ki": j * w**3, "kd": 3 * j * w}


# ---------------------------------------------------------------------- tests
def test_exact_plant_with_feedforward_tracks_closely_and_better_with_a_faster_servo(model, paper) -> None:
    """The zero-order hold lags the feed-forward by half a period: the error falls about linearly with T_s."""
    peaks = {}
    for period in (0.004, 0.002, 0.001):
        res = play(paper, model, PlaybackSettings(servo_period_s=period))
        assert res.ok and res.metrics["saturated_s"] == 0.0
        peaks[period] = res.metrics["peak_error_deg"]
    assert peaks[0.001] < 2e-3  # deg, against 0.25 deg without feed-forward (next test's scale)
    assert peaks[0.004] > peaks[0.002] > peaks[0.001]
    assert 2.0 < peaks[0.004] / peaks[0.001] < 8.0


def test_without_feedforward_the_error_is_that_of_the_linearised_loop(model) -> None:
    """No feed-forward: the PID alone carries gravity and inertia; the linear loop predicts the whole history."""
    table = _table(model, SINE, 1.0)
    period = 0.001
    st = PlaybackSettings(**GAINS, feedforward=False, servo_period_s=period)
    res = play(table, model, st)
    with_ff = play(table, model, replace(st, feedforward=True))
    alpha0 = np.full(3, 65 * DEG)
    ad, bd, h0 = _linear_plant(model, alpha0, period)
    ref = SINE.sample(res.t)
    x = np.r_[ref.alpha[0] - alpha0, ref.alpha_dot[0]]
    integ, e_prev = np.zeros(3), None
    err = np.zeros((res.t.size, 3))
    for j in range(res.t.size):
        e = ref.alpha[j] - (alpha0 + x[:3])
        u, integ = _pid_step(e, integ, e if e_prev is None else e_prev, period, GAINS)
        e_prev, err[j] = e, e
        x = ad @ x + bd @ (u - h0)
    peak_lin = np.max(np.abs(err)) / DEG
    assert peak_lin > 0.1  # deg: gravity's 0.7 N m caught by the integral, plus the motion's torque
    assert abs(res.metrics["peak_error_deg"] - peak_lin) < 0.02 * peak_lin
    assert np.max(np.abs(res.error - err)) / DEG < 0.02 * peak_lin
    assert with_ff.metrics["peak_error_deg"] < 0.05 * res.metrics["peak_error_deg"]


def test_stability_at_the_servo_period_agrees_with_the_linear_loop(model, paper) -> None:
    """10 Hz is stable at 4 ms and plays; 20 Hz is not (by the linear loop here) and is refused."""
    alpha0 = paper.alpha[0]
    assert _spectral_radius(model, alpha0, 0.004, _bandwidth_gains(model, alpha0, 10.0)) < 1.0
    assert _spectral_radius(model, alpha0, 0.004, _bandwidth_gains(model, alpha0, 20.0)) > 1.0
    res = play(paper, model, PlaybackSettings(servo_period_s=0.004, bandwidth_hz=10.0))
    assert res.ok
    np.testing.assert_allclose(res.gains.kp, _bandwidth_gains(model, alpha0, 10.0)["kp"], rtol=1e-9)
    with pytest.raises(InfeasibleError, match="unstable"):
        play(paper, model, PlaybackSettings(servo_period_s=0.004, bandwidth_hz=20.0))


def _l1_gain(model: Model, alpha0: np.ndarray, period: float, g: dict, ticks: int = 2000) -> float:
    """Largest row sum of the L1 norm of the torque-pulse -> angle response of the linear loop (rad/(N m))."""
    ad, bd, _ = _linear_plant(model, alpha0, period)
    total = np.zeros((3, 3))
    for col in range(3):
        x, integ, e_prev = np.zeros(6), np.zeros(3), np.zeros(3)
        for j in range(ticks):
            e = -x[:3]
            u, integ = _pid_step(e, integ, e_prev, period, g)
            e_prev = e
            x = ad @ x + bd @ (u + (np.eye(3)[col] if j == 0 else 0.0))
            total[:, col] += np.abs(x[:3])
    return float(np.max(total.sum(axis=1)))


def test_a_20_percent_heavier_platform_gives_a_bounded_error(model, paper) -> None:
    """The feed-forward misses 20 % of the platform's torque; the loop's L1 gain bounds what that costs."""
    st = PlaybackSettings(**GAINS)
    exact = play(paper, model, st)
    heavy = play(paper, model, replace(st, mass_error=0.2))
    r = model.robot
    inertia = tuple(tuple(1.2 * v for v in row) for row in r.platform_inertia_kgm2)
    plant = Model(replace(r, platform_mass_kg=1.2 * r.platform_mass_kg, platform_inertia_kgm2=inertia))
    tr = Cubic(np.radians([[60] * 3, [120] * 3, [60] * 3]), [0.0, 0.5, 1.0]).sample(paper.t)
    dtau = np.max(np.abs(plant.torques(tr.alpha, tr.alpha_dot, tr.alpha_ddot) - paper.tau))
    gain = max(_l1_gain(plant, np.full(3, a * DEG), 0.001, GAINS) for a in (60.0, 90.0, 120.0))
    bound = gain * dtau / DEG
    peak = heavy.metrics["peak_error_deg"]
    assert heavy.ok
    assert peak < bound  # deg (0.025 against 0.07)
    assert peak > 0.1 * bound and peak > 10 * exact.metrics["peak_error_deg"]


def test_saturation_is_detected_and_reported(model, paper) -> None:
    """A limit below the table's peak torque: the command is clipped wherever the feed-forward alone exceeds it."""
    limit = 0.78  # N m, the table peaks at 0.8116 N m at t = 0, 0.5, 1 s
    res = play(paper, model, PlaybackSettings(torque_limit_Nm=limit))
    over = np.abs(res.tau_ff) > 1.01 * limit
    assert over.any()
    assert np.all(res.record.saturated[over])
    assert np.max(np.abs(res.record.u)) <= limit + 1e-12
    m = res.metrics
    t_over = np.sum(np.any(np.abs(paper.tau) > limit, axis=1)) * 1e-3
    assert m["saturated_s"] >= t_over
    assert m["saturated_s"] == pytest.approx(sum(b - a for a, b in m["saturated_spans_s"]), abs=1e-9)
    for t in (0.0, 0.5, 0.99):
        assert any(a <= t <= b for a, b in m["saturated_spans_s"]), t
    unsat = play(paper, model, PlaybackSettings(torque_limit_Nm=2.0))
    assert unsat.metrics["saturated_s"] == 0.0 and m["peak_error_deg"] > 10 * unsat.metrics["peak_error_deg"]


def test_encoder_quantisation_sets_the_error_floor(model, paper) -> None:
    """With 4096 counts the drive cannot see errors below one count: the error is of that size."""
    q = 360.0 / 4096
    res = play(paper, model, PlaybackSettings(encoder_counts=4096))
    assert 0.25 * q < res.metrics["peak_error_deg"] < 2.0 * q


def test_friction_substeps_resolve_the_hold_interval(model) -> None:
    """Coulomb friction unknown to the feed-forward raises the error; more substeps change nothing visible."""
    table = _table(model, SINE, 0.5)
    st = PlaybackSettings(servo_period_s=0.002)
    fr = replace(st, friction=replace(st.friction, coulomb_Nm=(0.05,) * 3, viscous_Nms=(0.002,) * 3))
    base = play(table, model, st)
    auto = play(table, model, fr)
    fine = play(table, model, replace(fr, substeps=4 * auto.stats["substeps"]))
    assert auto.metrics["peak_error_deg"] > 3 * base.metrics["peak_error_deg"]
    assert np.max(np.abs(auto.record.alpha - fine.record.alpha)) / DEG < 1e-3 * auto.metrics["peak_error_deg"]


def test_delay_and_drive_inertia(model, paper) -> None:
    """A one-period delay costs accuracy; a rotor the feed-forward knows costs almost none."""
    base = play(paper, model, PlaybackSettings())
    delayed = play(paper, model, PlaybackSettings(delay=True))
    assert delayed.ok and delayed.metrics["peak_error_deg"] > 1.5 * base.metrics["peak_error_deg"]
    st = PlaybackSettings()
    rotor = replace(st, drive=replace(st.drive, gear_ratio=(10.0,) * 3, rotor_inertia_kgm2=(5e-5,) * 3))
    known = play(paper, model, rotor)
    unknown = play(paper, model, replace(rotor, drive=replace(rotor.drive, inertia_feedforward=False)))
    np.testing.assert_allclose(np.diag(known.linear.M0) - np.diag(base.linear.M0), 100 * 5e-5, rtol=1e-9)
    assert known.metrics["peak_error_deg"] < 3 * base.metrics["peak_error_deg"]
    assert unknown.metrics["peak_error_deg"] > 3 * known.metrics["peak_error_deg"]


def test_a_table_whose_angles_contradict_its_accelerations_is_flagged(model) -> None:
    """A 0.005 deg ripple at 200 Hz in the angles alone: 8000 deg/s^2 the acceleration column does not have."""
    t = np.linspace(0.0, 0.5, 501)
    tr = SINE.sample(t)
    accel = {f"alphaddot{k + 1}_degps2": np.degrees(tr.alpha_ddot[:, k]) for k in range(3)}
    clean = CrankTable(t, tr.alpha, model.torques(tr.alpha, tr.alpha_dot, tr.alpha_ddot), columns=accel)
    ripple = 0.005 * DEG * np.sin(2 * math.pi * 200 * t)[:, None]
    rippled = replace(clean, alpha=tr.alpha + ripple)
    assert play(clean, model, PlaybackSettings()).warnings == []
    res = play(rippled, model, PlaybackSettings())
    assert len(res.warnings) == 1 and "disagree" in res.warnings[0]
    assert res.table_check["rms_relative"] > 1.0
