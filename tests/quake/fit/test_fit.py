"""The best-feasible earthquake fit (quake_fit) against references it did not produce.

References: analytic sine motions of H (displacement, velocity and acceleration in
closed form, under a quintic start/stop envelope); the torque an exact reproduction
needs, from the model's IK of the analytic displacement and the inverse dynamics
(no optimiser); the exact triple-integrator polynomials written out here; and a
single-window solve of the same target for the windowed one.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from capaman_opt.errors import InputError
from capaman_opt.io.problem_file import Section, Source
from capaman_opt.io.quake_problem import fit_settings
from capaman_opt.limits import Limits, check, violations
from capaman_opt.model import Model
from capaman_opt.motion import Trajectory
from capaman_opt.quake import fit as quake_fit
from capaman_opt.quake.fit import FitSettings, fit
from capaman_opt.quake.target import PlatformTarget

DEG = math.pi / 180
HOME = np.full(3, 62 * DEG)  # below the alpha = 90 deg singularity (MODEL.md section 6)
AMP, FREQ = 0.005, 2.0  # m, Hz: the sine the tests reproduce


@pytest.fixture(scope="module")
def model() -> Model:
    return Model()


def limits(torque: float) -> Limits:
    return Limits(torque=torque, speed=300 * DEG, alpha_min=45 * DEG, alpha_max=135 * DEG, stroke=0.04, cone=20 * DEG)


def envelope(t: np.ndarray, duration: float, ramp: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Quintic rise over [0, ramp] and fall over [duration - ramp, duration]; value and two derivatives."""

    def q(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s = np.clip(s, 0.0, 1.0)
        return 10 * s**3 - 15 * s**4 + 6 * s**5, 30 * s**2 - 60 * s**3 + 30 * s**4, 60 * s - 180 * s**2 + 120 * s**3

    e1, d1, dd1 = q(t / ramp)
    e2, d2, dd2 = q((duration - t) / ramp)
    return e1 * e2, (d1 * e2 - e1 * d2) / ramp, (dd1 * e2 - 2 * d1 * d2 + e1 * dd2) / ramp**2


def sine_disp(t: np.ndarray, duration: float, ramp: float = 0.5) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """d = AMP e(t) sin(w t) from rest to rest, with its velocity and acceleration in closed form."""
    w = 2 * math.pi * FREQ
    e, de, dde = envelope(t, duration, ramp)
    s, c = np.sin(w * t), np.cos(w * t)
    return AMP * e * s, AMP * (de * s + e * w * c), AMP * (dde * s + 2 * de * w * c - e * w * w * s)


def sine_target(model: Model, axis: str, duration: float, dt: float = 0.01) -> PlatformTarget:
    t = dt * np.arange(int(round(duration / dt)) + 1)
    d, v, a = sine_disp(t, duration)
    home_pose = model.direct(HOME)["pose"][0]
    return PlatformTarget(t, (axis,), d[:, None], v[:, None], a[:, None], HOME, home_pose, t.copy())


def exact_reproduction_torque(model: Model, axis: str, duration: float) -> float:
    """Peak |tau| (N m) of the exact reproduction: IK of the analytic displacement at 1 kHz, inverse dynamics."""
    t = np.linspace(0.0, duration, int(duration * 1000) + 1)
    pos = np.tile(model.direct(HOME)["pose"][0, :3], (t.size, 1))
    pos[:, "xyz".index(axis)] += sine_disp(t, duration)[0]
    ik = model.inverse(pos, ("x", "y", "z"), alpha0=HOME)
    assert ik.converged.all()
    sp = CubicSpline(t, ik.alpha, axis=0)
    ev = model.evaluate(Trajectory(t, sp(t), sp(t, 1), sp(t, 2)))
    return float(np.max(np.abs(ev.tau)))


def step(x: np.ndarray, v: np.ndarray, a: np.ndarray, j: np.ndarray, tau: float) -> tuple[np.ndarray, ...]:
    """Constant-jerk motion over tau, written out (the reference for the nodes' continuity)."""
    return (
        x + v * tau + a * tau**2 / 2 + j * tau**3 / 6,
        v + a * tau + j * tau**2 / 2,
        a + j * tau,
    )


# ---------------------------------------------------------------- (1) a feasible target is reproduced
@pytest.mark.parametrize("axis", ["z", "x"])
def test_feasible_sine_is_reproduced(model: Model, axis: str) -> None:
    """Within loose limits the fit is the exact reproduction, up to the control grid's error.

    The control is a constant crank jerk on steps of h, so the crank acceleration is
    piecewise linear: between nodes the platform acceleration departs from the smooth
    target by the linear-interpolation error ~ h^2 |d2a/dt2| / 8 = h^2 w^2 PGA / 8, whose
    double integral moves the displacement by O(h^2 PGA) (1/12 for the trapezoid rule on
    the platform's own coordinates). We allow h^2 PGA / 4 and check the h^2 order itself:
    halving h (with the target sampled twice as finely) divides the error by about 4. IPOPT
    runs to tol = 1e-10 here so that its own error (the slow drift is weakly weighted) stays
    below the grid's.
    """
    lim = limits(2.0)
    errs = []
    for dt in (0.01, 0.005):
        target = sine_target(model, axis, 3.0, dt)
        res = fit(target, model, lim, settings=FitSettings(control_dt_s=dt, tol=1e-10))
        assert res.status == "optimal" and res.optimal, res.message
        assert not violations(res.checks)
        fid = res.fidelity[axis]
        assert fid["correlation"] > 0.9999
        assert fid["pga_ratio"] == pytest.approx(1.0, abs=1e-3)
        assert fid["rms_error_rel"] < 1e-3
        pga = np.max(np.abs(target.accel))
        d_exact = sine_disp(target.t, 3.0)[0]
        err = np.max(np.abs(res.achieved_disp[:, 0] - d_exact))
        assert err < dt**2 * pga / 4
        errs.append(err)
        # The other translations stay home; the motion starts and ends at home, at rest.
        ev = res.evaluation
        others = [i for i in range(3) if i != "xyz".index(axis)]
        assert np.max(np.abs(ev.pose[:, others] - model.direct(HOME)["pose"][0, others])) < 1e-5
        for i in (0, -1):
            np.testing.assert_allclose(res.trajectory.alpha[i], HOME, atol=1e-9)
            np.testing.assert_allclose(res.trajectory.alpha_dot[i], 0, atol=1e-9)
            np.testing.assert_allclose(res.trajectory.alpha_ddot[i], 0, atol=1e-7)
    assert 3.0 < errs[0] / errs[1] < 5.5


def test_samples_between_nodes_and_a_target_that_ends_inside_an_interval(model: Model) -> None:
    """Target at 200 Hz, control at 100 Hz (two samples per interval), 599 steps (the grid runs past the end).

    Without the C kernels (CasADi's virtual machine): the same transcription, the other code path.
    """
    duration = 2.995
    target = sine_target(model, "z", duration, 0.005)
    assert (len(target.t) - 1) % 2 == 1
    res = fit(target, model, limits(2.0), settings=FitSettings(control_dt_s=0.01, jit=False))
    assert res.optimal, res.message
    assert res.stats["samples_per_interval"] == 2 and not res.stats["jit"]
    # Every target sample is tracked, those between nodes (odd ones) as well as the nodes: a sample
    # tracked one step off would be wrong by ~ w dt PGA = 6 % of PGA; the grid's own error is < 1 %.
    err = res.achieved_accel[:, 0] - target.accel[:, 0]
    pga = np.max(np.abs(target.accel))
    assert np.max(np.abs(err[1::2])) < 0.01 * pga
    assert np.max(np.abs(err[0::2])) < 0.01 * pga
    assert res.fidelity["z"]["rms_error_rel"] < 0.005
    assert np.max(np.abs(res.achieved_disp[:, 0] - target.disp[:, 0])) < 0.01**2 * pga / 4
    # At rest at home at the target's last sample, which is inside the last control interval.
    np.testing.assert_allclose(res.trajectory.alpha[-1], HOME, atol=1e-9)
    np.testing.assert_allclose(res.trajectory.alpha_dot[-1], 0, atol=1e-9)
    # The dense check: >= 10 samples per control interval and at least the target's rate.
    assert np.max(np.diff(res.evaluation.t)) <= min(0.01 / 10, target.dt) + 1e-12


# ---------------------------------------------------------------- (2) a target over the torque limit
def test_torque_limited_reproduction_is_feasible_and_binds(model: Model) -> None:
    """x sine: the exact reproduction needs more torque than allowed; the fit scales it down to the limit."""
    needed = exact_reproduction_torque(model, "x", 3.0)
    limit = 0.70
    assert needed > 1.1 * limit  # the reference says the full record is infeasible
    target = sine_target(model, "x", 3.0)
    res = fit(target, model, limits(limit))
    assert res.status == "optimal", res.message
    assert all(c.ok for c in res.checks)
    fid = res.fidelity["x"]
    assert 0.5 < fid["pga_ratio"] < 1.0
    assert fid["correlation"] > 0.99
    # The limit binds: the dense peak is within 1 % below it (0.5 % back-off at the nodes).
    peak = float(np.max(np.abs(res.evaluation.tau)))
    assert 0.99 * limit <= peak <= limit * (1 + 1e-3)
    assert "torque" in res.message and "binding" in res.message
    # An independent resampling (2 kHz, not the fit's dense grid) respects every limit too.
    tr, ev = res.resample(2000.0)
    assert tr.t[0] == 0.0 and tr.t[-1] == pytest.approx(3.0)
    assert not violations(check(ev, limits(limit)))
    # What the result reports is what the model says about its trajectory.
    ev_t = model.evaluate(res.trajectory)
    np.testing.assert_allclose(res.achieved_accel[:, 0], ev_t.pose_ddot[:, 0], atol=1e-12)


def test_torque_limited_vertical_reproduction_reduces_the_upward_peaks(model: Model) -> None:
    """z sine: gravity makes the torque one-sided, so the upward accelerations are the ones cut."""
    target = sine_target(model, "z", 3.0)
    limit = 0.75
    assert exact_reproduction_torque(model, "z", 3.0) > 1.1 * limit
    res = fit(target, model, limits(limit))
    assert res.status == "optimal", res.message
    assert all(c.ok for c in res.checks)
    assert np.max(res.achieved_accel) < 0.95 * np.max(target.accel)
    assert float(np.max(np.abs(res.evaluation.tau))) >= 0.99 * limit
    assert np.max(np.abs(res.achieved_disp[:, 0] - target.disp[:, 0])) <= 0.01 * (1 + 1e-6)  # drift bound


@pytest.mark.parametrize(
    ("name", "kw"),
    [
        ("torque_speed", {"torque": None, "stall_torque": 0.85, "no_load_speed": 200 * DEG}),
        ("accel", {"accel": 600 * DEG}),
        ("speed", {"speed": 35 * DEG}),
        ("stroke", {"stroke": 0.008}),
        ("jerk", {"jerk": 2e3 * DEG}),
        ("torque_rate", {"torque_rate": 1.5}),  # its own kernel: d tau / dt at both ends of each interval
    ],
)
def test_each_limit_binds_and_holds_between_nodes(model: Model, name: str, kw: dict) -> None:
    """x sine under one tight limit at a time (the others loose): reduced, within it on the dense grid."""
    lim = Limits(**{**vars(limits(2.0)), **kw})
    res = fit(sine_target(model, "x", 3.0), model, lim)
    assert res.status == "optimal", res.message
    assert all(c.ok for c in res.checks)
    bound = [c for c in res.checks if c.name == name]
    assert bound and min(c.margin_rel for c in bound) < 0.01  # it binds
    assert res.fidelity["x"]["pga_ratio"] < 1.0


# ---------------------------------------------------------------- (3) windows against one window
def test_windowed_solution_matches_single_window_and_is_continuous(model: Model) -> None:
    duration = 7.0
    target = sine_target(model, "x", duration)
    lim = limits(0.70)
    calls: list[dict] = []
    win = fit(target, model, lim, settings=FitSettings(window_s=3.0, overlap_s=1.0), progress=calls.append)
    one = fit(target, model, lim, settings=FitSettings(window_s=duration + 1.0))
    assert win.optimal and one.optimal, (win.message, one.message)
    assert win.stats["n_windows"] == 3 and one.stats["n_windows"] == 1
    assert [c["window"] for c in calls] == [0, 1, 2]
    assert all({"n_windows", "iterations", "objective"} <= set(c) for c in calls)

    # Continuity: every node is the previous node moved by its interval's constant jerk.
    n = win.nodes
    h = float(n["t"][1] - n["t"][0])
    x1, v1, a1 = step(n["alpha"][:-1], n["alpha_dot"][:-1], n["alpha_ddot"][:-1], n["jerk"], h)
    joins = [int(round(w["t_start_s"] / h)) for w in win.stats["windows"][1:]]
    assert joins == [200, 400]
    for i in (slice(None), np.array(joins) - 1):  # everywhere, and at the window joins
        np.testing.assert_allclose(x1[i], n["alpha"][1:][i], rtol=0, atol=1e-9)
        np.testing.assert_allclose(v1[i], n["alpha_dot"][1:][i], rtol=0, atol=1e-9)
        np.testing.assert_allclose(a1[i], n["alpha_ddot"][1:][i], rtol=0, atol=1e-7)

    # Close to the single-window optimum: the truncated horizon costs little with a 1 s overlap.
    diff = win.achieved_accel[:, 0] - one.achieved_accel[:, 0]
    assert np.sqrt(np.mean(diff**2)) < 1e-3 * np.sqrt(np.mean(target.accel**2))
    assert np.max(np.abs(win.trajectory.alpha - one.trajectory.alpha)) < 0.2 * DEG
    for key in ("pga_ratio", "correlation"):
        assert win.fidelity["x"][key] == pytest.approx(one.fidelity["x"][key], abs=1e-3)

    # (5) one NLP for the three windows, and none for a later fit of the same window shape.
    assert win.stats["nlp_builds"] <= 1
    builds = quake_fit.build_counts()["nlp"]
    again = fit(sine_target(model, "x", 5.0), model, lim, settings=FitSettings(window_s=3.0, overlap_s=1.0))
    assert again.stats["n_windows"] == 2 and again.stats["nlp_builds"] == 0
    assert quake_fit.build_counts()["nlp"] == builds


# ---------------------------------------------------------------- (4) impossible requests
def test_torque_below_the_static_torque_at_home(model: Model) -> None:
    static = float(np.max(np.abs(model.torques(HOME, np.zeros(3), np.zeros(3)))))
    limit = 0.8 * static
    res = fit(sine_target(model, "z", 3.0), model, limits(limit))
    assert res.status == "limits_violated" and not res.optimal
    assert "torque" in res.message and f"{limit:.4g} N m" in res.message
    assert any(c.name == "torque" and not c.ok for c in res.checks)
    assert res.trajectory.n == 301


def test_solver_failure_is_reported_not_hidden(model: Model) -> None:
    res = fit(sine_target(model, "x", 3.0), model, limits(0.70), settings=FitSettings(max_iter=2))
    assert res.status == "not_converged" and not res.optimal
    w = res.stats["windows"][0]
    assert not w["success"] and w["return_status"] == "Maximum_Iterations_Exceeded"
    assert "window 1 of 1" in res.message and "Maximum_Iterations_Exceeded" in res.message


def test_malformed_targets_are_input_errors(model: Model) -> None:
    target = sine_target(model, "z", 3.0)
    far = PlatformTarget(
        target.t, ("z",), target.disp + 0.02, target.vel, target.accel, HOME, target.home_pose, target.t_record
    )
    with pytest.raises(InputError, match="drift_bound_m"):
        fit(far, model, limits(2.0))
    other_home = PlatformTarget(
        target.t, ("z",), target.disp, target.vel, target.accel, HOME + 0.1, target.home_pose, target.t_record
    )
    with pytest.raises(InputError, match="home_pose"):
        fit(other_home, model, limits(2.0))


# ---------------------------------------------------------------- settings
def section(data: dict) -> Section:
    return Section(Source(None, "[quake.fit]\n"), "quake.fit", data)


def test_settings_from_section_and_back() -> None:
    st = fit_settings(
        section({"window_s": 6.0, "overlap_s": 2.0, "drift_bound_m": False, "periods_s": [0.1, 3.0], "jit": False})
    )
    assert st.window_s == 6.0 and st.overlap_s == 2.0 and st.drift_bound_m is None and not st.jit
    assert st.periods_s == (0.1, 3.0)
    d = st.to_dict()
    assert FitSettings(**{**d, "periods_s": tuple(d["periods_s"])}) == st
    assert fit_settings(section({})) == FitSettings()


@pytest.mark.parametrize(
    ("data", "key"),
    [
        ({"window": 3.0}, "window_s"),  # unknown key, nearest suggested
        ({"window_s": 2.0, "overlap_s": 2.0}, "overlap_s"),
        ({"drift_bound_m": True}, "drift_bound_m"),
        ({"periods_s": [2.0, 1.0]}, "periods_s"),
        ({"max_iter": 1.5}, "max_iter"),
        ({"accel_weight": 0}, "accel_weight"),
    ],
)
def test_settings_errors_name_the_key(data: dict, key: str) -> None:
    with pytest.raises(InputError, match=key):
        fit_settings(section(data))


# ---------------------------------------------------------------- the node motion is a Motion
def test_node_motion_is_a_motion_with_its_jerk() -> None:
    from capaman_opt.motion import Motion
    from capaman_opt.quake.fit import NodeMotion

    t = np.linspace(0.0, 1.0, 11)
    jerk = np.tile([[1.0, -2.0, 0.5]], (10, 1))
    nodes = {"t": t, "alpha": np.zeros((11, 3)), "alpha_dot": np.zeros((11, 3)), "alpha_ddot": np.zeros((11, 3)),
             "jerk": jerk}  # fmt: skip
    m = NodeMotion.from_nodes(nodes, 1.0)
    assert isinstance(m, Motion) and m.t_start == 0.0 and m.duration == 1.0
    tr = m.sample(np.array([0.05, 0.55]))
    assert np.allclose(tr.alpha_dddot, jerk[:2])
    assert np.allclose(tr.alpha[0], jerk[0] * 0.05**3 / 6)
