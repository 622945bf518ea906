"""The compiled least-time solves (``timing.native``: ``least_time.c``) against their NumPy and CasADi
forms in ``reach`` and ``chain``, the forms a machine without a C compiler runs.

Both take the same steps, so the rows and the pass must agree bit for bit (no reduction order
differs), and the interior point to rounding: the least time to 1e-12, b to 1e-9 of its largest
value. (How close either is to the optimum is held against IPOPT, SciPy and TOPP-RA in
``test_reach`` and ``test_random_paths``.)
"""

from __future__ import annotations

import numpy as np
import pytest

from capaman_opt import timing as T
from capaman_opt.bench import toppra_ref
from capaman_opt.limits import Limits
from capaman_opt.model import Model
from capaman_opt.timing import chain, native, path_pass, reach
from capaman_opt.timing.schedules import CONST


@pytest.fixture(scope="module")
def model() -> Model:
    # the test machine has a C compiler (as tests/model/test_compiled's): a missing one is a failure here
    assert native.library() is not None, "least_time.c was not compiled"
    return Model()


def _problems(model: Model) -> list[tuple[str, T.PathMethod]]:
    """Path grids of the tests' cases (with and without stops at the ends) and seeded random problems."""
    vertical = np.radians([[60, 60, 60], [120, 120, 120], [60, 60, 60]])
    spline = np.radians([[62, 58, 66], [95, 75, 112], [118, 104, 84], [70, 64, 60]])
    cases = [
        ("vertical, ramps", T.LinearPath(vertical), Limits(torque=1.5, speed=5.2), 200, True),
        ("spline, all", T.SplinePath(spline), Limits(torque=1.2, speed=4.4, accel=70.0), 150, False),
        ("diagonal, speed + accel", T.LinearPath(np.radians([[60, 60, 60], [110, 80, 70]])),
         Limits(speed=3.5, accel=35.0), 300, False),
    ]  # fmt: skip
    rng = np.random.default_rng(11)
    for k in range(12):
        path, lim = toppra_ref.random_problem(rng, model)
        cases.append((f"random {k}", path, lim, 40 if k % 2 else 120, k % 3 == 0))
    out = []
    for name, path, lim, n, ramps in cases:
        m = T.PathMethod(T.TimingProblem(path, lim, zero_end_accel=ramps, model=model), T.Transcription(grid_points=n))
        m.prepare()
        m.initial(1.0)
        out.append((name, m))
    return out


@pytest.fixture(scope="module")
def problems(model: Model) -> list[tuple[str, T.PathMethod]]:
    return _problems(model)


def _numpy(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(native, "library", lambda: None)


def test_rows_and_pass_are_bit_identical(problems, monkeypatch: pytest.MonkeyPatch) -> None:
    compared = 0
    for name, m in problems:
        pg = m.pass_grid()
        lim = m.problem.limits
        # the torque bound of min_peak's root search too, and one so low that the pass finds no timing
        for peak in (None, 0.7 * lim.torque if lim.torque else None, 1e-3):
            fams = path_pass.families(pg, peak)
            st = reach.stages(fams, pg.pts.ip, pg.grid.n, pg.node_lb, pg.node_ub)
            got = reach.reach(st)
            with monkeypatch.context() as mp:
                _numpy(mp)
                st_ref = reach.stages(fams, pg.pts.ip, pg.grid.n, pg.node_lb, pg.node_ub)
                ref = reach.reach(st_ref)
            for field in ("p", "q", "s", "lb", "ub"):
                assert np.array_equal(getattr(st, field), getattr(st_ref, field)), f"{name}, peak {peak}: {field}"
            assert got.empty == ref.empty, f"{name}, peak {peak}"
            assert np.array_equal(got.lo, ref.lo) and np.array_equal(got.hi, ref.hi), f"{name}, peak {peak}"
            if peak == 1e-3:
                assert got.b is None, f"{name}: a timing within 1 mN m"
            if ref.b is None:
                assert got.b is None
                continue
            assert np.array_equal(got.b, ref.b), f"{name}, peak {peak}"
            assert got.residual == ref.residual
            compared += 1
    assert compared >= len(problems)


def test_interior_point_agrees_with_numpy(problems, monkeypatch: pytest.MonkeyPatch) -> None:
    for name, m in problems:
        pg = m.pass_grid()
        st = reach.stages(path_pass.families(pg), pg.pts.ip, pg.grid.n, pg.node_lb, pg.node_ub)
        greedy = reach.reach(st).b
        c = np.where(pg.grid.types == CONST, 2.0, 3.0) * pg.grid.h
        got = chain.least_time(st, c, pg.grid.stop, greedy)
        with monkeypatch.context() as mp:
            _numpy(mp)
            ref = chain.least_time(st, c, pg.grid.stop, greedy)
        assert got.converged and ref.converged, name
        assert got.time == pytest.approx(ref.time, rel=1e-12, abs=0), name
        assert np.max(np.abs(got.b - ref.b)) <= 1e-9 * np.max(ref.b), name
        assert np.array_equal(got.b[pg.grid.stop], np.zeros(int(pg.grid.stop.sum()))), name
        assert abs(got.iterations - ref.iterations) <= 1, name
        # and the optimum is no slower than the greedy profile it started from
        z = np.zeros(pg.grid.n)
        assert got.time <= T.GridSchedule(pg.path, pg.grid, greedy, z, z).duration * (1 + 1e-12), name


def _nth_random_grid(model: Model, seed: int, nth: int, n: int) -> T.PathMethod:
    """The ``nth`` (1-based) random problem of ``seed`` that prepares, on a grid of n intervals."""
    rng = np.random.default_rng(seed)
    found = 0
    while True:
        path, lim = toppra_ref.random_problem(rng, model)
        m = T.PathMethod(T.TimingProblem(path, lim, model=model), T.Transcription(grid_points=n))
        try:
            m.prepare()
            m.initial(1.0)
        except Exception:  # noqa: BLE001 - drawn out of reach: the next one
            continue
        found += 1
        if found == nth:
            return m


@pytest.mark.parametrize("compiled_form", [True, False])
def test_interior_point_does_not_cycle(model: Model, monkeypatch: pytest.MonkeyPatch, compiled_form: bool) -> None:
    # Random problem 34 of seed 23 at N = 40 with the first rows taken within 0.06 of b: with Mehrotra's
    # second-order term kept to the end, the iterates cycled with the gap at 3e-4 until the 80th step.
    m = _nth_random_grid(model, 23, 34, 40)
    pg = m.pass_grid()
    st = reach.stages(path_pass.families(pg), pg.pts.ip, pg.grid.n, pg.node_lb, pg.node_ub)
    greedy = reach.reach(st).b
    c = np.where(pg.grid.types == CONST, 2.0, 3.0) * pg.grid.h
    monkeypatch.setattr(chain, "_near", lambda n: 0.06)
    if not compiled_form:
        _numpy(monkeypatch)
    got = chain.least_time(st, c, pg.grid.stop, greedy)
    assert got.converged and got.gap <= chain.GAP, (got.iterations, got.gap)
    z = np.zeros(pg.grid.n)
    assert got.time <= T.GridSchedule(pg.path, pg.grid, greedy, z, z).duration
