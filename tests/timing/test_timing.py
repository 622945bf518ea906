"""Optimal timing against references that do not come from the code under test.

References: the closed-form trapezoidal profile (speed and acceleration limits only),
the cubic law's closed-form bounds (peak speed 1.5 L / T, peak acceleration 6 L / T^2),
the paper's cubic timing and random rest-to-rest timings built here from scratch,
the static torque at the waypoints, and finite differences of exported tables. Every
torque is evaluated through ``Model`` (whose own tests compare it with virtual power).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from capaman_opt import timing as T
from capaman_opt.errors import InputError
from capaman_opt.limits import Limits
from capaman_opt.model import Model
from capaman_opt.model.params import Robot
from capaman_opt.motion import Cubic, Trajectory

DEG = math.pi / 180
VERTICAL = np.radians([[60, 60, 60], [120, 120, 120], [60, 60, 60]])
TOL = 1e-3  # the package's limit tolerance (0.1 %)


@pytest.fixture(scope="module")
def model() -> Model:
    return Model()


def torque_squared(model: Model, traj: Trajectory) -> float:
    """Integral of sum tau^2 dt by the trapezoid rule, torques from the model."""
    tau = model.torques(traj.alpha, traj.alpha_dot, traj.alpha_ddot)
    return float(np.trapezoid(np.sum(tau**2, axis=1), traj.t))


def peak_torque(model: Model, traj: Trajectory) -> float:
    return float(np.max(np.abs(model.torques(traj.alpha, traj.alpha_dot, traj.alpha_ddot))))


def fine(duration: float, n: int = 20001) -> np.ndarray:
    return np.linspace(0.0, duration, n)


def rest_to_rest(waypoints: np.ndarray, times: np.ndarray, coeffs: np.ndarray, t: np.ndarray) -> Trajectory:
    """A timing of the straight segments through waypoints, written out here: on segment j the
    cranks move by s(u) with speed ds/du = c u (1 - u) (1 + sum_k a_k cos(k pi u)), normalised
    so that s(1) = 1 (rest to rest at every waypoint).
    """
    u_q = np.linspace(0.0, 1.0, 4001)
    alpha, ad, add = (np.zeros((len(t), 3)) for _ in range(3))
    for j in range(len(waypoints) - 1):
        t0, t1 = times[j], times[j + 1]
        m = (t >= t0) & (t <= t1) if j == len(waypoints) - 2 else (t >= t0) & (t < t1)
        a = coeffs[j]
        k = np.arange(1, len(a) + 1)

        def v(u, a=a, k=k):
            return u * (1 - u) * (1 + np.cos(np.pi * np.outer(u, k)) @ a)

        def dv(u, a=a, k=k):
            c = np.cos(np.pi * np.outer(u, k)) @ a
            s = -(np.pi * k * np.sin(np.pi * np.outer(u, k))) @ a
            return (1 - 2 * u) * (1 + c) + u * (1 - u) * s

        norm = np.trapezoid(v(u_q), u_q)
        T_ = t1 - t0
        u = (t[m] - t0) / T_
        s_u = np.interp(u, u_q, np.concatenate([[0], np.cumsum((v(u_q[1:]) + v(u_q[:-1])) / 2 * np.diff(u_q))]))
        dw = waypoints[j + 1] - waypoints[j]
        alpha[m] = waypoints[j] + dw * (s_u / norm)[:, None]
        ad[m] = dw * (v(u) / norm / T_)[:, None]
        add[m] = dw * (dv(u) / norm / T_**2)[:, None]
    return Trajectory(t, alpha, ad, add)


# ---------------------------------------------------------------- known answers
@pytest.mark.parametrize(
    ("v_degps", "a_degps2"),
    [(200.0, 2000.0), (300.0, 1000.0)],  # trapezoid (L >= v^2/a) and triangle (L < v^2/a)
)
def test_min_time_speed_accel_is_the_closed_form_profile(model: Model, v_degps: float, a_degps2: float) -> None:
    w = np.radians([[60, 60, 60], [110, 80, 70]])
    L = 50.0  # deg, the limiting crank (crank 1) moves the most; the others scale with it
    ref = L / v_degps + v_degps / a_degps2 if L >= v_degps**2 / a_degps2 else 2 * math.sqrt(L / a_degps2)
    pb = T.TimingProblem(T.LinearPath(w), Limits(speed=v_degps * DEG, accel=a_degps2 * DEG), T.Objective(), model=model)
    r = T.solve(pb, T.Transcription(grid_points=400))
    assert r.optimal, r.message
    # Above the closed form by the grid's tightening of the limits (2e-4) and the constant-a
    # intervals' approximation of a constant crank acceleration (O(1/N): 2e-4 at N = 400).
    assert ref <= r.duration <= ref * (1 + 5e-4)
    tr = r.sample(fine(r.duration))
    assert np.max(np.abs(tr.alpha_dot)) <= v_degps * DEG * (1 + TOL)
    assert np.max(np.abs(tr.alpha_ddot)) <= a_degps2 * DEG * (1 + TOL)


def test_cubic_times_min_time_has_the_closed_form_segment_times(model: Model) -> None:
    # Speed limit: 1.5 L_j / T_j <= v on each segment; acceleration: 6 L_j / T_j^2 <= a.
    w = np.radians([[60, 60, 60], [100, 80, 120], [70, 65, 60]])
    L = np.max(np.abs(np.diff(np.degrees(w), axis=0)), axis=1)
    v, a = 250.0, 3000.0
    ref = np.maximum(1.5 * L / v, np.sqrt(6 * L / a))
    for per_crank in (False, True):
        pb = T.CubicTimesProblem(
            w, Limits(speed=v * DEG, accel=a * DEG), T.Objective(), per_crank=per_crank, model=model
        )
        r = T.solve(pb)
        assert r.optimal, r.message
        assert r.duration == pytest.approx(ref.sum(), rel=5e-4)
        if not per_crank:
            np.testing.assert_allclose(r.stats["segment_times_s"], ref, rtol=5e-4)


# ---------------------------------------------------------------- against the paper's timing
def test_min_torque_squared_beats_the_cubic_timing_and_random_timings(model: Model) -> None:
    lim = Limits(torque=1.5, speed=400 * DEG)
    pb = T.TimingProblem(T.LinearPath(VERTICAL), lim, T.Objective("min_torque_squared"), duration=1.0, model=model)
    r = T.solve(pb, T.Transcription(grid_points=200))
    assert r.optimal, r.message
    assert r.duration == pytest.approx(1.0, abs=1e-9)
    t = fine(1.0, 5001)
    opt = torque_squared(model, r.sample(t))
    cubic = Cubic(VERTICAL, np.array([0.0, 0.5, 1.0]))
    assert opt < torque_squared(model, cubic.sample(t))
    rng = np.random.default_rng(7)
    values = []
    for _ in range(12):
        split = rng.uniform(0.35, 0.65)
        coeffs = rng.uniform(-0.45, 0.45, (2, 3))
        tr = rest_to_rest(VERTICAL, np.array([0.0, split, 1.0]), coeffs, t)
        tau = model.torques(tr.alpha, tr.alpha_dot, tr.alpha_ddot)
        if np.max(np.abs(tau)) <= lim.torque and np.max(np.abs(tr.alpha_dot)) <= lim.speed:  # feasible ones
            values.append(torque_squared(model, tr))
    assert len(values) >= 5
    assert opt <= min(values)


def test_min_peak_torque_is_below_the_cubic_and_above_the_static_torque(model: Model) -> None:
    pb = T.TimingProblem(T.LinearPath(VERTICAL), Limits(), T.Objective("min_peak_torque"), duration=1.0, model=model)
    r = T.solve(pb, T.Transcription(grid_points=200))
    assert r.optimal, r.message
    peak = peak_torque(model, r.sample(fine(1.0)))
    cubic = peak_torque(model, Cubic(VERTICAL, np.array([0.0, 0.5, 1.0])).sample(fine(1.0)))
    z = np.zeros_like(VERTICAL)
    static = float(np.max(np.abs(model.torques(VERTICAL, z, z))))
    assert static <= peak < cubic
    assert cubic == pytest.approx(0.8116, abs=1e-4)  # MODEL.md section 8
    assert r.objective_value == pytest.approx(peak, rel=1e-3)


def test_cubic_times_improve_on_equal_segments(model: Model) -> None:
    w = np.radians([[60, 65, 70], [110, 90, 120], [70, 60, 80]])
    equal = Cubic(w, np.array([0.0, 0.5, 1.0]))
    e_equal = torque_squared(model, equal.sample(fine(1.0)))
    p_equal = peak_torque(model, equal.sample(fine(1.0)))
    shared = T.solve(T.CubicTimesProblem(w, objective=T.Objective("min_torque_squared"), duration=1.0, model=model))
    per = T.solve(
        T.CubicTimesProblem(w, objective=T.Objective("min_torque_squared"), duration=1.0, per_crank=True, model=model)
    )
    peak = T.solve(T.CubicTimesProblem(w, objective=T.Objective("min_peak_torque"), duration=1.0, model=model))
    for r in (shared, per, peak):
        assert r.optimal, r.message
        assert r.duration == pytest.approx(1.0, rel=1e-9)
    e_shared = torque_squared(model, shared.sample(fine(1.0)))
    e_per = torque_squared(model, per.sample(fine(1.0)))
    assert e_shared < e_equal
    assert e_per <= e_shared * (1 + 1e-6)  # shared times are one of the per-crank choices
    assert peak_torque(model, peak.sample(fine(1.0))) < p_equal
    # The shared optimum is a Cubic law with the reported segment times.
    times = np.concatenate([[0.0], np.cumsum(shared.stats["segment_times_s"])])
    ref = Cubic(w, times).sample(fine(1.0, 2001))
    np.testing.assert_allclose(shared.sample(fine(1.0, 2001)).alpha, ref.alpha, atol=1e-12)


# ---------------------------------------------------------------- limits, verified densely
def test_every_limit_holds_between_grid_points_on_a_spline(model: Model) -> None:
    w = np.radians([[62, 58, 66], [95, 75, 112], [118, 104, 84], [70, 64, 60]])
    lim = Limits(
        torque=1.2, speed=250 * DEG, accel=4000 * DEG, stall_torque=1.6, no_load_speed=420 * DEG, torque_rate=60.0,
        jerk=2e5 * DEG, alpha_min=45 * DEG, alpha_max=135 * DEG, stroke=0.04, cone=20 * DEG,
    )  # fmt: skip
    r = T.solve(T.TimingProblem(T.SplinePath(w), lim, T.Objective(), model=model), T.Transcription(grid_points=120))
    assert r.optimal, r.message
    # Independent of the package's dense check: 1 kHz samples, torque rate and jerk by differences.
    tr = r.sample_rate(20000.0)
    tau = model.torques(tr.alpha, tr.alpha_dot, tr.alpha_ddot)
    dt = np.diff(tr.t)
    assert np.max(np.abs(tau)) <= lim.torque * (1 + TOL)
    assert np.max(np.abs(tr.alpha_dot)) <= lim.speed * (1 + TOL)
    assert np.max(np.abs(tr.alpha_ddot)) <= lim.accel * (1 + TOL)
    use = np.abs(tau) / lim.stall_torque + np.abs(tr.alpha_dot) / lim.no_load_speed
    assert np.max(use) <= 1 + TOL
    assert np.max(np.abs(np.diff(tau, axis=0)) / dt[:, None]) <= lim.torque_rate * (1 + 5e-3)
    assert np.max(np.abs(np.diff(tr.alpha_ddot, axis=0)) / dt[:, None]) <= lim.jerk * (1 + 5e-3)
    # Smooth ends: the motion starts and stops at the static torque.
    z = np.zeros((2, 3))
    static = model.torques(tr.alpha[[0, -1]], z, z)
    np.testing.assert_allclose(tau[[0, -1]], static, atol=1e-9)
    # The path passes through every waypoint (the spline interpolates them).
    d = np.min(np.linalg.norm(tr.alpha[:, None, :] - w[None], axis=2), axis=0)
    assert np.max(d) < 1e-3


def test_zero_end_accel_starts_at_the_static_torque(model: Model) -> None:
    lim = Limits(torque=1.5, speed=300 * DEG)
    free = T.solve(T.TimingProblem(T.LinearPath(VERTICAL), lim, T.Objective(), model=model))
    smooth = T.solve(T.TimingProblem(T.LinearPath(VERTICAL), lim, T.Objective(), zero_end_accel=True, model=model))
    assert free.optimal and smooth.optimal
    z = np.zeros((1, 3))
    static = model.torques(VERTICAL[:1], z, z)[0]
    for r, jumps in ((free, True), (smooth, False)):
        tr = r.sample(np.array([0.0, 1e-5]))
        tau = model.torques(tr.alpha, tr.alpha_dot, tr.alpha_ddot)
        assert (np.max(np.abs(tau[1] - static)) > 0.1) == jumps
    np.testing.assert_allclose(model.torques(*(x[:1] for x in (VERTICAL, z, z))), [static])
    tr = smooth.sample(np.array([0.0]))
    np.testing.assert_allclose(model.torques(tr.alpha, tr.alpha_dot, tr.alpha_ddot)[0], static, atol=1e-9)
    assert smooth.duration > free.duration  # the ramps cost a little time


def test_sample_reproduces_its_own_derivatives(model: Model) -> None:
    """Time stamps and rates agree: central differences of alpha give alpha_dot."""
    r = T.solve(T.TimingProblem(T.LinearPath(VERTICAL), Limits(torque=1.5), T.Objective(), model=model))
    t = np.linspace(0.01, r.duration - 0.01, 4001)
    h = 1e-6
    a_p, a_m, a0 = r.sample(t + h), r.sample(t - h), r.sample(t)
    np.testing.assert_allclose((a_p.alpha - a_m.alpha) / (2 * h), a0.alpha_dot, atol=2e-5)


# ---------------------------------------------------------------- failures in the user's terms
def test_duration_below_the_least_feasible_is_infeasible_with_the_number(model: Model) -> None:
    lim = Limits(torque=1.5, speed=300 * DEG)
    pb = T.TimingProblem(T.LinearPath(VERTICAL), lim, T.Objective("min_torque_squared"), duration=0.3, model=model)
    r = T.solve(pb)
    assert r.status is T.Status.INFEASIBLE and not r.optimal
    t_min = T.solve(T.TimingProblem(T.LinearPath(VERTICAL), lim, T.Objective(), model=model)).duration
    # The direct min_time run is also checked densely and re-tightened if a limit is exceeded
    # between grid points (here by ~1e-6); the feasibility test needs only the grid solution.
    assert r.min_duration == pytest.approx(t_min, rel=1e-5)
    assert f"least feasible duration {r.min_duration:.6g} s" in r.message
    assert r.binding == [f"duration below the least feasible {r.min_duration:.4g} s"]
    assert r.min_duration > 120 / 300  # the cranks travel 120 deg at 300 deg/s at most
    assert r.schedule is None


def test_limit_below_the_static_torque_names_the_waypoint(model: Model) -> None:
    pb = T.TimingProblem(
        T.LinearPath(np.radians([[60, 60, 60], [90, 90, 90], [120, 60, 100]])), Limits(torque=0.5),
        T.Objective("min_peak_torque"), duration=1.0, model=model,
    )  # fmt: skip
    r = T.solve(pb)
    assert r.status is T.Status.INFEASIBLE
    z = np.zeros((1, 3))
    g = model.torques(np.radians([[120, 60, 100]]), z, z)[0]
    k = int(np.argmax(np.abs(g)))
    assert any(
        f"limit torque_Nm = 0.5 N m is below the static torque {abs(g[k]):.4g} N m of crank" in b and "waypoint 3" in b
        for b in r.binding
    ), r.binding
    assert not any("waypoint 2" in b for b in r.binding)  # at 90 deg the platform is balanced


def test_unreachable_waypoint_is_input_error_naming_it() -> None:
    m = Model(Robot(crank_length_m=(0.2, 0.2, 0.2)))
    pb = T.TimingProblem(T.LinearPath(np.radians([[60, 60, 60], [90, 90, -90]])), Limits(torque=3), model=m)
    with pytest.raises(InputError, match=r"waypoint 2: crank angles \[90.0, 90.0, -90.0\] deg are not reachable"):
        T.solve(pb)


def test_waypoint_outside_the_crank_range_is_infeasible(model: Model) -> None:
    lim = Limits(torque=1.5, alpha_max=110 * DEG)
    r = T.solve(T.TimingProblem(T.LinearPath(VERTICAL), lim, T.Objective(), model=model))
    assert r.status is T.Status.INFEASIBLE
    assert "angle of crank 1 is 120 deg at waypoint 2, beyond alpha_max_deg = 110 deg" in r.message


def test_not_converged_is_a_status_never_none(model: Model) -> None:
    pb = T.TimingProblem(T.LinearPath(VERTICAL), Limits(torque=1.5), T.Objective(), model=model)
    r = T.solve(pb, T.Transcription(max_iter=2))
    assert r.status is T.Status.NOT_CONVERGED and not r.optimal
    assert "Maximum_Iterations_Exceeded" in r.message
    assert r.stats["success"] is False


def test_malformed_problems_are_input_errors(model: Model) -> None:
    with pytest.raises(InputError, match="needs a limit"):
        T.TimingProblem(T.LinearPath(VERTICAL), Limits(), T.Objective("min_time"), model=model)
    with pytest.raises(InputError, match="needs \\[timing\\] duration_s or max_duration_s"):
        T.TimingProblem(T.LinearPath(VERTICAL), Limits(), T.Objective("min_peak_torque"), model=model)
    with pytest.raises(InputError, match="are equal"):
        T.LinearPath(np.radians([[60, 60, 60], [60, 60, 60]]))
    with pytest.raises(InputError, match="not one of"):
        T.Objective("fastest")


def test_progress_reports_iterations(model: Model) -> None:
    seen: list[dict] = []
    T.solve(T.TimingProblem(T.LinearPath(VERTICAL), Limits(torque=1.5), model=model), progress=seen.append)
    assert seen and {"phase", "iter", "objective", "inf_pr"} <= set(seen[-1])
    assert [d["iter"] for d in seen] == list(range(len(seen)))
    assert seen[-1]["inf_pr"] < 1e-6


def test_repeated_solves_reuse_the_built_solver(model: Model) -> None:
    pb = T.TimingProblem(T.LinearPath(VERTICAL), Limits(torque=1.5, speed=300 * DEG), model=model)
    T.solve(pb, T.Transcription(grid_points=64))
    n = T.cache_info()["path"].builds
    r = T.solve(
        T.TimingProblem(T.LinearPath(VERTICAL), Limits(torque=1.3, speed=200 * DEG), model=model),
        T.Transcription(grid_points=64),
    )
    assert r.optimal
    assert T.cache_info()["path"].builds == n  # other limit values: same structure, no new NLP


def test_weighted_objective_trades_time_against_torque(model: Model) -> None:
    lim = Limits(torque=1.5, speed=300 * DEG)
    path = T.LinearPath(VERTICAL)
    t_min = T.solve(T.TimingProblem(path, lim, T.Objective("min_time"), model=model)).duration
    pure = T.solve(T.TimingProblem(path, lim, T.Objective("weighted", 1.0, 0.0), model=model))
    assert pure.optimal and pure.duration == pytest.approx(t_min, rel=1e-4)
    w = T.Objective("weighted", weight_time=1.0, weight_torque=2.0)
    best = T.solve(T.TimingProblem(path, lim, w, model=model))
    assert best.optimal, best.message

    def cost(traj: Trajectory) -> float:  # the weighted objective, computed here
        return traj.duration + 2.0 * torque_squared(model, traj)

    mine = cost(best.sample(fine(best.duration, 5001)))
    fastest = cost(pure.sample(fine(pure.duration, 5001)))
    slow = T.solve(T.TimingProblem(path, lim, T.Objective("min_torque_squared"), duration=1.0, model=model))
    assert mine < fastest and mine < cost(slow.sample(fine(1.0, 5001)))
    assert t_min < best.duration < 1.0


def test_table_geometry_starting_late_is_the_same_path() -> None:
    """A crank table whose times start at 2 s is retimed along the same geometry as one starting at 0."""
    from capaman_opt.motion import Table
    from capaman_opt.timing import MotionPath

    t = np.linspace(0.0, 1.0, 11)
    a = np.radians(np.column_stack([60 + 20 * t**2, 62 + 10 * t, 64 + 5 * np.sin(t)]))
    p0, p2 = MotionPath(Table(t, a)), MotionPath(Table(t + 2.0, a))
    sigma = np.linspace(0.0, 1.0, 7)
    for d0, d2 in zip(p0.derivs(sigma), p2.derivs(sigma), strict=True):
        np.testing.assert_allclose(d2, d0, atol=1e-12)
    np.testing.assert_allclose(p2.derivs(np.array([0.0]))[0][0], a[0], atol=1e-12)
