"""The solves without IPOPT (``reach``, ``chain``, ``path_pass``) against references that do not
come from them: IPOPT on the same NLP, SciPy's LP solver for the controllable sets, the model's
own torques at the constraint points, and SciPy's clamped spline.
"""

from __future__ import annotations

import dataclasses
import math

import casadi as ca
import numpy as np
import pytest
from scipy.interpolate import CubicSpline
from scipy.optimize import linprog

from capaman_opt import timing as T
from capaman_opt.limits import Limits
from capaman_opt.model import Model
from capaman_opt.timing import chain, path_nlp, path_pass, reach
from capaman_opt.timing.constraints import limit_flags
from capaman_opt.timing.schedules import CONST

DEG = math.pi / 180
VERTICAL = np.radians([[60, 60, 60], [120, 120, 120], [60, 60, 60]])
SPLINE = np.radians([[62, 58, 66], [95, 75, 112], [118, 104, 84], [70, 64, 60]])
CASES = {
    "vertical torque+speed": (T.LinearPath(VERTICAL), Limits(torque=1.5, speed=300 * DEG), 400, False),
    "vertical ramps": (T.LinearPath(VERTICAL), Limits(torque=1.5, speed=300 * DEG), 200, True),
    "spline torque+speed+accel": (
        T.SplinePath(SPLINE),
        Limits(torque=1.2, speed=250 * DEG, accel=4000 * DEG),
        150,
        False,
    ),  # fmt: skip
    "diagonal speed+accel": (
        T.LinearPath(np.radians([[60, 60, 60], [110, 80, 70]])),
        Limits(speed=200 * DEG, accel=2000 * DEG),
        300,
        False,
    ),  # fmt: skip
    "spline torque, ramps": (T.SplinePath(SPLINE), Limits(torque=1.2), 300, True),
}


@pytest.fixture(scope="module")
def model() -> Model:
    return Model()


def method(model: Model, case: str, solver: str, kind: str = "min_time", **kw) -> T.PathMethod:
    path, lim, n, ramps = CASES[case]
    pb = T.TimingProblem(path, lim, T.Objective(kind), zero_end_accel=ramps, model=model, **kw)
    # IPOPT's reference is the whole NLP (the screened one is held to it in test_screening)
    m = T.PathMethod(pb, T.Transcription(grid_points=n, min_time=solver, screen=solver != "ipopt"))
    m.prepare()
    return m


def min_time(m: T.PathMethod) -> T.Solution:
    _, start = m.initial(0.8)
    return m.solve("min_time", None, start, None, "test")


@pytest.mark.parametrize("case", list(CASES))
def test_least_time_is_ipopts_optimum_of_the_same_nlp(model: Model, case: str) -> None:
    ours, ref = min_time(method(model, case, "pass")), min_time(method(model, case, "ipopt"))
    assert ours.solver == "reachability pass" and ref.solver == "IPOPT"
    assert ours.success and ref.success
    # IPOPT stops within its tolerance (1e-8 on the scaled problem: ~1e-6 on the time), inside the rows;
    # the pass's interior point closes the duality gap to 1e-12: never slower, at most 1e-5 faster.
    assert ours.schedule.duration <= ref.schedule.duration * (1 + 1e-9)
    assert ours.schedule.duration == pytest.approx(ref.schedule.duration, rel=1e-5)


@pytest.mark.parametrize("case", list(CASES))
def test_least_time_keeps_every_row_at_the_constraint_points(model: Model, case: str) -> None:
    """Torque, speed and acceleration from the model at the points (both sides of every node,
    every midpoint) of the solved timing, each within its (tightened) limit."""
    m = method(model, case, "pass")
    sol = min_time(m)
    sched = sol.schedule
    t = np.array([m.point_time(sched, p) for p in range(m.pts.n)])
    tr = sched.sample_sided(t, m.pts.side)
    tau = model.torques(tr.alpha, tr.alpha_dot, tr.alpha_ddot)
    lim, tight, rtol = m.limits, m.tight, 1e-9
    if lim.torque is not None:
        assert np.max(np.abs(tau)) <= lim.torque * (1 - tight["torque"]) * (1 + rtol)
    if lim.speed is not None:
        assert np.max(np.abs(tr.alpha_dot)) <= lim.speed * (1 - tight["speed"]) * (1 + rtol)
    if lim.accel is not None:
        assert np.max(np.abs(tr.alpha_ddot)) <= lim.accel * (1 - tight["accel"]) * (1 + rtol)
    # And some row binds: the timing is at a limit, not merely within them.
    binding = np.max(np.abs(tau)) / lim.torque if lim.torque is not None else np.max(np.abs(tr.alpha_dot)) / lim.speed
    assert binding > (1 - 1e-3)


def test_the_greedy_profile_alone_is_not_optimal_here(model: Model) -> None:
    """Why ``chain`` exists: rows that add b_i and b_i+1 with one sign (the midpoint speed, rows near a
    crank at rest) make the pointwise largest profile zig-zag; the interior point's is faster."""
    m = method(model, "spline torque+speed+accel", "pass")
    st = reach.stages(path_pass.families(m), m.pts.ip, m.grid.n, *m.node_bounds())
    greedy = reach.reach(st)
    z = np.zeros(m.grid.n)
    t_greedy = T.GridSchedule(m.path, m.grid, greedy.b, z, z).duration
    c = np.where(m.grid.types == CONST, 2.0, 3.0) * m.grid.h
    opt = chain.least_time(st, c, m.grid.stop, greedy.b)
    assert opt.converged and opt.gap < 1e-11
    assert opt.time < t_greedy * (1 - 1e-5)
    assert opt.time == pytest.approx(T.GridSchedule(m.path, m.grid, opt.b, z, z).duration, rel=1e-12)


def test_controllable_sets_match_linear_programs() -> None:
    """K_i from the backward pass against SciPy's LP: the least and largest x_i from which rows of
    random polygons (p x_j + q x_j+1 <= s, j >= i) and the node bounds can all be met."""
    rng = np.random.default_rng(3)
    n, w = 6, 7
    p, q = rng.normal(size=(n, w)), rng.normal(size=(n, w))
    nrm = np.maximum(np.abs(p), np.abs(q))
    s = rng.uniform(0.5, 2.0, size=(n, w)) + 0.3 * (p + q) * 1.0  # x = 1 everywhere is feasible
    st = reach.Stages(p / nrm, q / nrm, s / nrm, np.zeros(n + 1), np.full(n + 1, 5.0))
    res = reach.reach(st)
    for i in range(n):
        rows, rhs = [], []
        for j in range(i, n):
            for k in range(w):
                a = np.zeros(n + 1)
                a[j], a[j + 1] = st.p[j, k], st.q[j, k]
                rows.append(a)
                rhs.append(st.s[j, k])
        for sign, bound in ((-1, res.lo[i]), (1, res.hi[i])):
            c = np.zeros(n + 1)
            c[i] = sign
            lp = linprog(-c, A_ub=np.array(rows), b_ub=np.array(rhs), bounds=[(0.0, 5.0)] * (n + 1), method="highs")
            assert lp.status == 0
            assert lp.x[i] == pytest.approx(bound, abs=1e-9)
    # The forward pass stays in the sets and meets every row.
    assert np.all(res.b >= res.lo - 1e-12) and np.all(res.b <= res.hi + 1e-12)
    assert np.max(st.p * res.b[:-1, None] + st.q * res.b[1:, None] - st.s) <= 1e-12


def test_an_empty_controllable_set_is_found_and_named() -> None:
    """x_i+1 <= x_i - 1 on every interval cannot end at x_N >= 0 from x_0 <= 2: empty at the start."""
    n = 5
    st = reach.Stages(np.full((n, 1), -1.0), np.ones((n, 1)), np.full((n, 1), -1.0), np.zeros(n + 1),
                      np.full(n + 1, 2.0))  # fmt: skip
    res = reach.reach(st)
    assert res.b is None and res.empty is not None and res.empty <= 3


@pytest.mark.parametrize("case", ["vertical torque+speed", "spline torque+speed+accel"])
def test_least_peak_torque_is_ipopts_optimum(model: Model, case: str) -> None:
    path, lim, n, ramps = CASES[case]
    lim = dataclasses.replace(lim, torque=None)  # the peak is the objective; speed and acceleration stay
    out = {}
    for solver in ("pass", "ipopt"):
        pb = T.TimingProblem(path, lim, T.Objective("min_peak_torque"), duration=1.0, zero_end_accel=ramps,
                             model=model)  # fmt: skip
        out[solver] = T.solve(pb, T.Transcription(grid_points=n, min_time=solver))
        assert out[solver].optimal, out[solver].message
    ours, ref = out["pass"], out["ipopt"]
    assert ours.stats["solver"] == "reachability pass" and ref.stats["solver"] == "IPOPT"
    assert ours.duration == pytest.approx(1.0, abs=1e-12)
    # The grid peak: exact for the pass; IPOPT's within its tolerance of it (IPOPT may also break a
    # row by ~1e-8 of its bound, so it can come out a little lower).
    assert ours.stats["solver_objective"] <= ref.stats["solver_objective"] * (1 + 1e-7)
    assert ours.stats["solver_objective"] == pytest.approx(ref.stats["solver_objective"], rel=1e-5)
    assert ours.objective_value == pytest.approx(ref.objective_value, rel=1e-4)  # the dense peak
    assert any("at the peak" in b for b in ours.binding) and "duration (duration_s = 1 s)" in ours.binding


def test_which_solver_min_time_takes(model: Model) -> None:
    pb = T.TimingProblem(T.LinearPath(VERTICAL), Limits(torque=1.5, speed=300 * DEG), model=model)
    assert T.solve(pb).stats["solver"] == "reachability pass"
    assert T.solve(pb, T.Transcription(min_time="ipopt")).stats["solver"] == "IPOPT"
    assert T.solve(pb, T.Transcription(tol=1e-9)).stats["solver"] == "IPOPT"  # IPOPT settings given: IPOPT
    assert T.solve(pb, T.Transcription(tol=1e-9, min_time="pass")).stats["solver"] == "reachability pass"
    jerk = T.TimingProblem(T.LinearPath(VERTICAL), Limits(torque=1.5, jerk=1e5 * DEG), model=model)
    assert T.solve(jerk, T.Transcription(grid_points=64)).stats["solver"] == "IPOPT"  # linear a: not polygons


@pytest.mark.parametrize(
    ("kind", "lim", "ramps"),
    [
        (
            "min_time",
            Limits(
                torque=1.2,
                speed=250 * DEG,
                accel=4000 * DEG,
                stall_torque=1.6,
                no_load_speed=420 * DEG,
                jerk=2e5 * DEG,
                torque_rate=60.0,
            ),
            True,
        ),  # fmt: skip
        ("min_torque_squared", Limits(torque=1.5, speed=300 * DEG), False),
        ("min_peak_torque", Limits(speed=300 * DEG), False),
        ("weighted", Limits(torque=1.5, stall_torque=2.0, no_load_speed=500 * DEG), False),
    ],
)
def test_the_nlps_own_derivatives_are_casadis(model: Model, kind: str, lim: Limits, ramps: bool) -> None:
    """The Jacobian and the Hessian of the Lagrangian given to nlpsol (only nonlinear rows in the
    Hessian) against CasADi's of the same rows, at a random point, whole and screened."""
    pb = T.TimingProblem(T.SplinePath(SPLINE), lim, T.Objective(kind), max_duration=2.0, zero_end_accel=ramps,
                         model=model)  # fmt: skip
    grid = T.make_grid(pb.path, 24, pb.ramps, linear=pb.linear_accel)
    bld = path_nlp._Builder(grid, kind, limit_flags(lim))
    bld.limit_rows()
    bld.structure_rows()
    dt = path_nlp._interval_times(grid, bld.b, bld.aL, bld.aR, bld.h)
    bld.add("duration", ca.sum1(dt))
    f = bld.objective(ca.sum1(dt), dt)
    x, p = ca.vertcat(*bld.xs), ca.vertcat(*bld.plist)
    # Screened (half of each limit family's rows left out at random) as well as whole.
    rng = np.random.default_rng(1)
    keep = {fam: rng.random((e.size1(), 3)) < 0.5 for fam, (e, _) in bld.families.items() if fam in path_nlp.SCREENED}
    whole, screened = bld.rows()[0], bld.rows(keep)[0]
    for rows in (whole, screened):
        _same_derivatives(x, p, f, rows, kind, rng)
    # A later screening round (more rows kept): its Hessian is the smaller NLP's plus the added rows'.
    more = {fam: k | (rng.random(k.shape) < 0.3) for fam, k in keep.items()}
    (rows1, sel1), (rows2, sel2) = bld.rows(keep), bld.rows(more)
    hess1 = path_nlp.derivatives(x, p, f, rows1, kind == "min_peak_torque")["hess_lag"]
    smaller = path_nlp.PathNLP(path_nlp.Layout(int(x.numel()), rows1), selected=sel1, hess=hess1)
    base = path_nlp._hessian_base(smaller, rows2, sel2)
    assert base is not None and sum(a.size for a in base.added.values()) > 0
    _same_derivatives(x, p, f, rows2, kind, rng, base)
    # The other way round (the base holds rows the new NLP lacks) it is built from scratch.
    hess2 = path_nlp.derivatives(x, p, f, rows2, kind == "min_peak_torque")["hess_lag"]
    larger = path_nlp.PathNLP(path_nlp.Layout(int(x.numel()), rows2), selected=sel2, hess=hess2)
    assert path_nlp._hessian_base(larger, rows1, sel1) is None
    # Each screened row is the whole NLP's row of the family, crank and point it says it is.
    xv, pv = rng.uniform(0.5, 2.0, x.numel()), rng.uniform(0.5, 2.0, p.numel())
    gw, gs = (np.array(ca.Function("g", [x, p], [r.g()])(xv, pv)).ravel() for r in (whole, screened))
    at = {(i.family, i.crank, i.point): gw[k] for k in range(whole.n) for i in [whole.explain(k)]}
    for k in range(screened.n):
        i = screened.explain(k)
        assert gs[k] == at[(i.family, i.crank, i.point)]


def _same_derivatives(x, p, f, rows, kind: str, rng, base=None) -> None:
    mine = path_nlp.derivatives(x, p, f, rows, kind == "min_peak_torque", base)
    g = rows.g()
    lam_f, lam_g = ca.SX.sym("lf"), ca.SX.sym("lg", g.numel())
    ref_jac = ca.Function("j", [x, p], [ca.jacobian(g, x)])
    ref_hess = ca.Function("h", [x, p, lam_f, lam_g], [ca.triu(ca.hessian(lam_f * f + ca.dot(lam_g, g), x)[0])])
    xv, pv = rng.uniform(0.5, 2.0, x.numel()), rng.uniform(0.5, 2.0, p.numel())
    lv = rng.normal(size=g.numel())
    np.testing.assert_allclose(np.array(mine["jac_g"](xv, pv)[1]), np.array(ref_jac(xv, pv)), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.array(mine["hess_lag"](xv, pv, 0.7, lv)), np.array(ref_hess(xv, pv, 0.7, lv)),
                               rtol=1e-10, atol=1e-10)  # fmt: skip


def test_repeated_torque_solves_reuse_the_built_solver(model: Model) -> None:
    def solve(tau: float):
        pb = T.TimingProblem(T.LinearPath(VERTICAL), Limits(torque=tau, speed=300 * DEG),
                             T.Objective("min_torque_squared"), duration=1.0, model=model)  # fmt: skip
        return T.solve(pb, T.Transcription(grid_points=48))

    solve(1.5)
    n = T.cache_info()["path"].builds
    assert solve(1.4).optimal
    assert T.cache_info()["path"].builds == n


def test_clamped_spline_is_scipys() -> None:
    path = T.SplinePath(SPLINE)
    ref = CubicSpline(path.waypoint_sigma, SPLINE, axis=0, bc_type="clamped")
    x = np.concatenate([np.linspace(0.0, 1.0, 2001), path.waypoint_sigma])
    for nu, d in enumerate(path.derivs(x)):
        np.testing.assert_allclose(d, ref(x, nu), rtol=1e-12, atol=1e-12 * np.max(np.abs(ref(x, nu))))
