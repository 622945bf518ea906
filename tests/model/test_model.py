"""The model against MODEL.md's check values and against independent formulations.

References: MODEL.md sections 5 and 8 (published numbers), a virtual-power
computation written here (no 6x6 force solve: Jacobians of the closed-form DK
by AD), and the energy balance evaluated with finite differences of the pose.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from capaman_opt import Cubic, Load, Model, Payload, Robot, Trajectory
from capaman_opt.model.kinematics import direct_kinematics, vee

DEG = math.pi / 180


# ---------------------------------------------------------------- MODEL.md section 5
@pytest.fixture(scope="module")
def model() -> Model:
    return Model()


def test_dk_check_values(model: Model) -> None:
    d = model.direct(np.radians([[90, 90, 90], [60, 60, 60], [60, 90, 120]]))
    pose, s = d["pose"], d["s"]
    np.testing.assert_allclose(pose[0], [0, 0, 0.196, 0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(s[0], 0, atol=1e-12)
    assert pose[1, 2] == pytest.approx(0.18528, abs=5e-6)
    assert math.degrees(pose[1, 3]) == pytest.approx(21.43, abs=5e-3)
    np.testing.assert_allclose(pose[1, [0, 1, 4, 5]], 0, atol=1e-12)
    ref = [-0.02303567, 0.03989894, 0.18885469, 0.00092338, 0.03263279, 0.05657189]
    np.testing.assert_allclose(pose[2], ref, atol=5e-9)


def test_dk_points_satisfy_leg_equations(model: Model) -> None:
    """H_k = O_k + s_k X_k + y_k Y_k + z_k Z_k (section 4) at random angles."""
    rng = np.random.default_rng(1)
    a = np.radians(rng.uniform(50, 130, (200, 3)))
    d = model.direct(a)
    ok = d["margin"].min(axis=1) > 0
    r = Robot()
    for k in range(3):
        ph = 2 * math.pi * k / 3
        er = np.array([math.cos(ph), math.sin(ph), 0])
        et = np.array([-math.sin(ph), math.cos(ph), 0])
        hk = d["H"][ok, :, k]
        expect = (
            r.base_radius_m * er
            + d["s"][ok, k : k + 1] * er
            + (0.08 * np.cos(a[ok, k]))[:, None] * et
            + (0.116 + 0.08 * np.sin(a[ok, k]))[:, None] * np.array([0, 0, 1])
        )
        np.testing.assert_allclose(hk, expect, atol=1e-12)
        # and the rigid platform: |H_k - H| = r_p
        np.testing.assert_allclose(np.linalg.norm(hk - d["pose"][ok, :3], axis=1), 0.1095, atol=1e-12)


# ---------------------------------------------------------------- MODEL.md section 8
@pytest.mark.parametrize(
    ("t", "alpha", "z_mm", "theta", "tau", "tau_p", "tau_m"),
    [
        (0.000, 60.00, 185.28, 21.43, 0.8116, 0.4537, 0.3579),
        (0.125, 69.38, 190.87, 14.91, 0.5176, 0.2865, 0.2311),
        (0.250, 90.00, 196.00, 0.00, 0.0000, 0.0000, 0.0000),
        (0.500, 120.00, 185.28, -21.43, -0.8116, -0.4537, -0.3579),
    ],
)
def test_paper_fig4_table(model: Model, t, alpha, z_mm, theta, tau, tau_p, tau_m) -> None:
    law = Cubic(np.radians([[60] * 3, [120] * 3, [60] * 3]), [0.0, 0.5, 1.0])
    ev = model.evaluate(law.sample(np.array([t])))
    assert math.degrees(ev.traj.alpha[0, 0]) == pytest.approx(alpha, abs=5e-3)
    assert ev.pose[0, 2] * 1e3 == pytest.approx(z_mm, abs=5e-3)
    assert math.degrees(ev.pose[0, 3]) == pytest.approx(theta, abs=5e-3)
    for k in range(3):
        assert ev.tau[0, k] == pytest.approx(tau, abs=5e-5)
        assert ev.tau_P[0, k] == pytest.approx(tau_p, abs=5e-5)
        assert ev.tau_M[0, k] == pytest.approx(tau_m, abs=5e-5)


# ---------------------------------------------------------------- virtual power
def _virtual_power_function(robot: Robot, payload: Payload | None, load: Load | None) -> ca.Function:
    """tau by virtual power over all bodies (MODEL.md section 7), written independently."""
    a = ca.SX.sym("a", 3)
    ad = ca.SX.sym("ad", 3)
    add = ca.SX.sym("add", 3)
    dk = direct_kinematics(robot, a)
    rot = dk["R"]

    def accel(p: ca.SX) -> tuple[ca.SX, ca.SX]:
        jac = ca.jacobian(p, a)
        return jac, jac @ add + ca.jacobian(jac @ ad, a) @ ad

    # Angular-velocity Jacobian: column j is vee(dR/dalpha_j R^T).
    j_w = ca.horzcat(*[vee(ca.jacobian(ca.vec(rot), a[j]).reshape((3, 3)) @ rot.T) for j in range(3)])
    w = j_w @ ad
    wd = j_w @ add + ca.jacobian(j_w @ ad, a) @ ad

    # Composite body, parallel-axis theorem, written out here rather than imported.
    m0, i0 = robot.platform_mass_kg, np.array(robot.platform_inertia_kgm2)
    if payload is not None and payload.mass_kg > 0:
        mp, cp, ip = payload.mass_kg, np.array(payload.com_m), np.array(payload.inertia_kgm2)
    else:
        mp, cp, ip = 0.0, np.zeros(3), np.zeros((3, 3))
    mass = m0 + mp
    c = mp * cp / mass
    i_c = i0 + m0 * (c @ c * np.eye(3) - np.outer(c, c)) + ip
    d = cp - c
    i_c = i_c + mp * (d @ d * np.eye(3) - np.outer(d, d))
    g = np.array([0, 0, -robot.gravity_mps2])
    f_ext = np.zeros(3) if load is None else np.array(load.force_N)
    n_ext = np.zeros(3) if load is None else np.array(load.torque_Nm)

    hpos = dk["pose"][0:3]
    cpos = hpos + rot @ c
    j_c, a_c = accel(cpos)
    j_h, _ = accel(hpos)
    iw = rot @ i_c @ rot.T
    tau = j_c.T @ (mass * a_c - mass * g) - j_h.T @ f_ext + j_w.T @ (iw @ wd + ca.cross(w, iw @ w) - n_ext)
    for k in range(3):
        if robot.rod_mass_kg[k]:
            j_k, a_k = accel(dk["H"][:, k])
            tau += j_k.T @ (robot.rod_mass_kg[k] * (a_k - g))
    # Parallelograms: crank and follower rotate about their pivots, the coupler translates.
    for k in range(3):
        b = robot.crank_length_m[k]
        j_par = (
            robot.crank_inertia_kgm2[k]
            + robot.follower_inertia_kgm2[k]
            + (robot.crank_mass_kg[k] + robot.follower_mass_kg[k]) * b**2 / 4
            + robot.coupler_mass_kg[k] * b**2
        )
        w_par = robot.gravity_mps2 * (
            robot.crank_mass_kg[k] * b / 2 + robot.follower_mass_kg[k] * b / 2 + robot.coupler_mass_kg[k] * b
        )
        e = np.zeros(3)
        e[k] = 1
        tau += e * (j_par * add[k] + w_par * ca.cos(a[k]))
    return ca.Function("vp", [a, ad, add], [tau])


def _random_states(n: int, seed: int, model: Model) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    a = np.radians(rng.uniform(48, 132, (4 * n, 3)))
    ok = model.direct(a)["margin"].min(axis=1) > 1e-3
    a = a[ok][:n]
    assert len(a) == n
    return a, rng.uniform(-4, 4, (n, 3)), rng.uniform(-60, 60, (n, 3))


CASES = {
    "prototype": (Robot(), None, None),
    "payload+load+rods": (
        Robot(rod_mass_kg=(0.05, 0.07, 0.06), crank_length_m=(0.08, 0.082, 0.079)),
        Payload(1.3, (0.01, -0.02, 0.05), ((0.004, 0.0005, 0.0), (0.0005, 0.005, 0.0002), (0.0, 0.0002, 0.003))),
        Load((1.5, -2.0, -4.0), (0.1, 0.05, -0.2)),
    ),
}


@pytest.mark.parametrize("case", list(CASES))
def test_virtual_power_agrees(case: str) -> None:
    robot, payload, load = CASES[case]
    model = Model(robot, payload, load)
    vp = _virtual_power_function(robot, payload, load).map(300)
    a, ad, add = _random_states(300, 7, model)
    tau = model.torques(a, ad, add)
    ref = np.array(vp(a.T, ad.T, add.T)).T
    err = np.abs(tau - ref).max()
    assert err < 1e-9, f"largest disagreement {err:.3e} N m"
    assert np.abs(ref).max() > 0.1  # the states are not trivial


# ---------------------------------------------------------------- energy balance
def _energy(model: Model, payload: Payload | None, alpha_fn, t: np.ndarray, h: float = 1e-4) -> np.ndarray:
    """Kinetic + potential energy from the DK pose, velocities by 5-point differences."""
    robot = model.robot
    stencil = (-2, -1, 1, 2)
    weights = np.array([1, -8, 8, -1]) / (12 * h)
    ds = [model.direct(alpha_fn(t + s * h)) for s in stencil]
    d0 = model.direct(alpha_fn(t))
    m0, i0 = robot.platform_mass_kg, np.array(robot.platform_inertia_kgm2)
    mp = payload.mass_kg if payload else 0.0
    cp = np.array(payload.com_m) if payload else np.zeros(3)
    ip = np.array(payload.inertia_kgm2) if payload else np.zeros((3, 3))

    def point(d, c):  # body point c (platform frame) in the base frame
        return d["pose"][:, :3] + np.einsum("nij,j->ni", d["R"], c)

    def vel(c):
        return sum(w * point(d, c) for w, d in zip(weights, ds, strict=True))

    rdot = sum(w * d["R"] for w, d in zip(weights, ds, strict=True))
    wskew = np.einsum("nij,nkj->nik", rdot, d0["R"])
    omega = np.stack([wskew[:, 2, 1], wskew[:, 0, 2], wskew[:, 1, 0]], axis=1)
    g = robot.gravity_mps2
    # Platform (mass centre H) and payload (mass centre cp) as separate bodies.
    e = 0.5 * m0 * (vel(np.zeros(3)) ** 2).sum(1) + m0 * g * d0["pose"][:, 2]
    e += 0.5 * mp * (vel(cp) ** 2).sum(1) + mp * g * point(d0, cp)[:, 2]
    for ib in (i0, ip):
        iw = np.einsum("nij,jk,nlk->nil", d0["R"], ib, d0["R"])
        e += 0.5 * np.einsum("ni,nij,nj->n", omega, iw, omega)
    a0 = alpha_fn(t)
    adot = sum(w * alpha_fn(t + s * h) for w, s in zip(weights, stencil, strict=True))
    for k in range(3):
        b = robot.crank_length_m[k]
        mb, md, mc = robot.crank_mass_kg[k], robot.follower_mass_kg[k], robot.coupler_mass_kg[k]
        j_rot = robot.crank_inertia_kgm2[k] + robot.follower_inertia_kgm2[k] + (mb + md) * b**2 / 4
        # crank and follower rotate about fixed pivots; the coupler translates on a circle of radius b
        e += 0.5 * j_rot * adot[:, k] ** 2 + 0.5 * mc * (b * adot[:, k]) ** 2
        e += g * ((mb + md) * b / 2 + mc * b) * np.sin(a0[:, k])
        mr = robot.rod_mass_kg[k]
        if mr:
            hk = [d["H"][:, :, k] for d in ds]
            vk = sum(w * x for w, x in zip(weights, hk, strict=True))
            e += 0.5 * mr * (vk**2).sum(1) + mr * g * d0["H"][:, 2, k]
    return e


@pytest.mark.parametrize("case", list(CASES))
def test_energy_balance(case: str) -> None:
    robot, payload, _ = CASES[case]
    model = Model(robot, payload, None)  # no external load: the balance is closed
    rng = np.random.default_rng(3)
    off = np.radians(rng.uniform(65, 115, 3))
    amp = np.radians(rng.uniform(5, 15, 3))
    f = rng.uniform(0.5, 2.0, 3)
    ph = rng.uniform(0, 2 * np.pi, 3)

    def alpha_fn(t):
        return off + amp * np.sin(2 * np.pi * f * np.asarray(t)[:, None] + ph)

    t = np.linspace(0.05, 1.95, 120)
    w = 2 * np.pi * f
    arg = w * t[:, None] + ph
    traj = Trajectory(t, alpha_fn(t), amp * w * np.cos(arg), -amp * w**2 * np.sin(arg))
    power = (model.evaluate(traj).tau * traj.alpha_dot).sum(1)
    h = 1e-3
    st, wt = (-2, -1, 1, 2), np.array([1, -8, 8, -1]) / (12 * h)
    de = sum(wi * _energy(model, payload, alpha_fn, t + s * h) for wi, s in zip(wt, st, strict=True))
    err = np.abs(de - power).max()
    assert err < 1e-6 * max(1.0, np.abs(power).max()), f"energy balance off by {err:.3e} W"
    assert np.abs(power).max() > 0.1


# ---------------------------------------------------------------- inverse kinematics
def test_ik_round_trip_translation(model: Model) -> None:
    rng = np.random.default_rng(5)
    a = np.radians(rng.uniform(50, 85, (60, 3)))
    pose = model.direct(a)["pose"]
    out = [model.inverse(pose[i, :3], ("x", "y", "z"), alpha0=a[i] + 0.03) for i in range(len(a))]
    alpha = np.vstack([o.alpha for o in out])
    assert all(o.converged.all() for o in out)
    np.testing.assert_allclose(alpha, a, atol=1e-9)


def test_ik_warm_started_along_trajectory(model: Model) -> None:
    law = Cubic(np.radians([[60, 62, 64], [80, 70, 66], [62, 61, 60]]), [0.0, 0.6, 1.2])
    tr = law.sample(np.linspace(0, 1.2, 400))
    pose = model.direct(tr.alpha)["pose"]
    res = model.inverse(pose[:, :3], alpha0=tr.alpha[0])
    assert res.converged.all()
    np.testing.assert_allclose(res.alpha, tr.alpha, atol=1e-9)
    assert np.all(np.isfinite(res.cond)) and res.cond.max() < 1e3


def test_ik_other_coordinates(model: Model) -> None:
    a = np.radians([[70.0, 80.0, 95.0]])
    pose = model.direct(a)["pose"]
    res = model.inverse(pose[:, [2, 4, 5]], ("z", "phi", "psi"), alpha0=np.radians([72, 82, 93]))
    np.testing.assert_allclose(res.alpha, a, atol=1e-9)


def test_ik_closed_form_round_trip(model: Model) -> None:
    rng = np.random.default_rng(9)
    a = np.radians(rng.uniform(50, 130, (200, 3)))
    ok = model.direct(a)["margin"].min(axis=1) > 0
    a = a[ok]
    pose = model.direct(a)["pose"]
    alpha = model.inverse_orientation_height(pose[:, [2, 4, 5]], branch=a)
    np.testing.assert_allclose(alpha, a, atol=1e-9)


def test_ik_reports_singular_conditioning(model: Model) -> None:
    """At alpha = 90 deg the platform cannot rise: the translation Jacobian loses rank in z."""
    pose = model.direct(np.radians([[90.0, 90.0, 90.0]]))["pose"]
    res = model.inverse(pose[:, :3], alpha0=np.radians([90.0, 90.0, 90.0]))
    assert res.cond[0] > 1e8


def test_ik_unreachable_height_is_named(model: Model) -> None:
    from capaman_opt import InputError

    with pytest.raises(InputError, match="leg 1 cannot reach height"):
        model.inverse_orientation_height(np.array([[0.30, 0.0, 0.0]]))


def test_condition_numbers_are_the_svd_ratio_and_reused_for_the_same_poses(monkeypatch) -> None:
    """The force system depends on the pose only: a time-scaled replay of the same crank angles
    (a time-scale search step) reuses the condition numbers; each is sigma_max / sigma_min of
    the 6x6 system, by an SVD in this test, and a replay at other angles computes them again."""
    import capaman_opt.model.model as model_mod

    model = Model()
    rng = np.random.default_rng(3)
    n = 400
    alpha = np.radians(75.0 + 20.0 * rng.random((n, 3)))
    rates = rng.standard_normal((n, 3))
    calls: list[int] = []
    orig = model_mod.condition_numbers
    monkeypatch.setattr(model_mod, "condition_numbers", lambda a: calls.append(len(a)) or orig(a))
    evs = []
    for scale in (1.0, 0.5, 0.25):  # the same angles at slower replays: other rates, same poses
        t = np.arange(n) * 0.01 / scale
        evs.append(model.evaluate(Trajectory(t, alpha, rates * scale, rates * scale**2)))
    assert calls == [n]
    a = model.run("id", alpha, rates, rates)[list(model_mod._ID_OUT).index("A")]
    s = np.linalg.svd(a.reshape(-1, 6, 6), compute_uv=False)  # row/column order does not change the ratio
    for ev in evs:
        np.testing.assert_allclose(ev.cond, s[:, 0] / s[:, -1], rtol=1e-12)
    evs[0].cond[:] = 0.0  # a caller's edit must not reach the next evaluation
    again = model.evaluate(Trajectory(np.arange(n) * 0.01, alpha, rates, rates))
    np.testing.assert_allclose(again.cond, s[:, 0] / s[:, -1], rtol=1e-12)
    model.evaluate(Trajectory(np.arange(n) * 0.01, alpha + 0.01, rates, rates))
    assert calls == [n, n]


def test_condition_numbers_match_the_svd_on_easy_near_singular_and_singular_systems() -> None:
    """sigma_max / sigma_min of 6x6 stacks against NumPy's SVD (the reference) to 1e-9 relative:
    random systems, the machine's own over its crank range, systems built with one or two small
    singular values (down to 1e-7 of the largest), a singular one and a non-finite one."""
    from capaman_opt.model.dynamics import condition_numbers
    from capaman_opt.model.model import _ID_OUT

    rng = np.random.default_rng(11)
    model = Model()
    alpha = np.radians(45.0 + 90.0 * rng.random((300, 3)))
    own = model.run("id", alpha, np.zeros((300, 3)), np.zeros((300, 3)))[list(_ID_OUT).index("A")]
    mats = [rng.standard_normal((200, 6, 6)), own.reshape(-1, 6, 6).transpose(0, 2, 1)]
    for tail in ([1e-3], [1e-5], [1e-7], [1e-2, 1e-4], [1e-4, 1e-6], [0.0]):
        u, _, vt = np.linalg.svd(rng.standard_normal((50, 6, 6)))
        s = np.tile(np.r_[np.linspace(3.0, 1.0, 6 - len(tail)), tail], (50, 1))
        mats.append(np.einsum("nij,nj,njk->nik", u, s, vt))
    a = np.concatenate(mats)
    flat = a.transpose(0, 2, 1).reshape(-1, 36)  # column-major, as CasADi's vec
    got = condition_numbers(flat)
    sv = np.linalg.svd(a, compute_uv=False)
    with np.errstate(divide="ignore"):
        ref = sv[:, 0] / sv[:, -1]
    big = ref > 1e15  # singular: the SVD's own last value is rounding noise
    np.testing.assert_allclose(got[~big], ref[~big], rtol=1e-9)
    assert np.all(got[big] > 1e15)
    bad = flat[:2].copy()
    bad[1, 4] = np.nan
    with pytest.raises(np.linalg.LinAlgError):
        np.linalg.svd(bad[1].reshape(6, 6))
    with pytest.raises(np.linalg.LinAlgError):  # as the SVD did: a non-finite system is not given a number
        condition_numbers(bad)


def test_long_batches_in_chunks_give_what_one_map_over_all_samples_gives() -> None:
    """Long batches go through one mapped Function of a fixed size, chunk by chunk (a map per
    length cost more to build than the evaluation): the inverse dynamics (chunks on threads) and
    the warm-started IK (each chunk from the last state of the one before) must equal, bit for
    bit, one map (one mapaccum) over all the samples, built here as the reference."""
    from capaman_opt.model import compiled
    from capaman_opt.model.model import _THREAD_MIN

    model = Model()
    rng = np.random.default_rng(5)
    n = _THREAD_MIN + 3 * compiled.EVAL_CHUNK + 17  # threads, several chunks and a padded last one
    alpha = np.radians(60.0 + 30.0 * rng.random((n, 3)))
    rates, accels = rng.standard_normal((n, 3)), 10.0 * rng.standard_normal((n, 3))
    got = model.run("id", alpha, rates, accels)
    ref = compiled.buffer_call(model.numeric("id").map(n, "serial"), [alpha, rates, accels], n)
    for g, r in zip(got, ref, strict=True):
        assert np.array_equal(g, r)
    built = model.cache_info()["mapped"]
    for k in (1, 2, 3):  # other lengths (a search step each): no new map to build
        model.run("id", alpha[: n - k], rates[: n - k], accels[: n - k])
    assert model.cache_info()["mapped"] == built
    m = 2 * compiled.EVAL_CHUNK + 5
    t = np.linspace(0.0, 1.0, m)[:, None]
    target = np.hstack([0.01 * np.sin(7 * t), 0.01 * np.cos(5 * t), 0.19 + 0.003 * t])
    ik = model.inverse(target, alpha0=np.radians([65.0, 65.0, 65.0]))
    seed = np.zeros((m, 3))
    seed[0] = np.radians(65.0)
    use = np.zeros((m, 1))
    use[0] = 1.0
    one = model._ik_function((0, 1, 2)).mapaccum(m)
    alpha_ref = compiled.buffer_call(one, [seed[0], seed, use, target], m)[0]
    assert np.array_equal(ik.alpha, alpha_ref) and bool(np.all(ik.converged))
