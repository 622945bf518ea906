"""Least time on 1,000 random paths (seeded) against TOPP-RA on the same grid and rows.

Each problem (``toppra_ref.random_problem``): 3 cranks, 2 to 6 waypoints, straight or spline, a
torque limit and random speed and acceleration limits, all feasible, N = 40 grid intervals.
``timing.solve`` solves it; TOPP-RA (PyPI ``toppra``, its controllable sets and greedy profile,
``toppra_ref``) solves the same transcription: the grid's nodes, torque and acceleration at both
ends and the midpoint of every interval, speed at the midpoints and the nodes, every limit
tightened as the solve had it, the torque from ``Model.torques`` of the path's derivatives
(not the package's path coefficients). On every problem:

- the least time is never above TOPP-RA's (by 1e-9): TOPP-RA's profile is a feasible point of the
  same problem, so the optimum can only be shorter. (It is shorter by more than 0.01 % on 687 of
  these problems, by up to 12.5 %: TOPP-RA's greedy profile zig-zags where rows add b_i and b_i+1
  with one sign, and its LPs lose most of b next to a crank at rest);
- the solution keeps TOPP-RA's rows, evaluated here at its b (1e-8 of the limits);
- the dense check of the result finds no excess beyond 1e-9 of a limit;
- on every 200th problem, IPOPT on the package's NLP at the same tightening (an independent
  solver of the same problem) is not faster (beyond the 1e-8 by which ``reach.ZERO`` moves rows
  next to a crank at rest), and within 1e-5 (its tolerance).

Solve times are compared in the bench (``capaman-opt bench --only timing``), not here.
"""

from __future__ import annotations

import numpy as np
import pytest
import toppra

from capaman_opt import timing as T
from capaman_opt.bench import toppra_ref
from capaman_opt.model import Model

COUNT = 1000
N = 40
SEED = 23
toppra.setup_logging("ERROR")


@pytest.fixture(scope="module")
def model() -> Model:
    return Model()


def _rows_excess(ref: toppra_ref.Problem, b: np.ndarray) -> float:
    """The largest excess of TOPP-RA's rows at node values b (u = (b_i+1 - b_i) / 2h), relative to the bound."""
    a, bx, c, F, g, _, xb = ref.inst.constraints[0].compute_constraint_params(None, None)
    h = np.diff(ref.sigma)
    u = np.diff(b) / (2 * h)
    v = a[:-1] * u[:, None] + bx[:-1] * b[:-1, None] + c[:-1]
    lhs = np.einsum("ikm,im->ik", F[:-1], v)
    rows = np.max((lhs - g[:-1]) / np.abs(g[:-1]))
    nodes = np.max((b - xb[:, 1]) / np.maximum(xb[:, 1], 1e-300), where=xb[:, 1] > 0, initial=-np.inf)
    return float(max(rows, nodes))


def _nlp_least_time(model: Model, path: T.CrankPath, lim, solver: str, tight: dict[str, float]) -> float:
    """The least time of the path NLP at these tightened limits, by the pass or by IPOPT (the whole NLP)."""
    m = T.PathMethod(T.TimingProblem(path, lim, model=model),
                     T.Transcription(grid_points=N, min_time=solver, screen=False))  # fmt: skip
    m.prepare()
    m.tight.update(tight)
    _, start = m.initial(0.8)
    sol = m.solve("min_time", None, start, None, "test")
    assert sol.success and sol.solver == ("IPOPT" if solver == "ipopt" else "reachability pass")
    return float(sol.schedule.duration)


def test_least_time_on_random_paths_against_toppra(model: Model) -> None:
    rng = np.random.default_rng(SEED)
    worst = {"above_toppra": -np.inf, "below_toppra": 0.0, "rows": -np.inf, "dense": -np.inf, "ipopt": 0.0}
    beyond = 0  # problems where the least time is more than 0.01 % below TOPP-RA's
    for k in range(COUNT):
        path, lim = toppra_ref.random_problem(rng, model)
        r = T.solve(T.TimingProblem(path, lim, model=model), T.Transcription(grid_points=N))
        assert r.optimal, f"problem {k}: {r.message}"
        # the first least-time solve too: no interior point that stalled and went back to IPOPT
        assert r.stats["solver"] == r.stats["min_time_solver"] == "reachability pass", f"problem {k}"
        grid = r.schedule.grid
        tight = {fam: r.stats["tightened"].get(fam, T.Transcription().tighten) for fam in ("torque", "speed", "accel")}
        ref = toppra_ref.Problem(model, path, grid.sigma, grid.stop, lim, tight)
        theirs = ref.solve()
        assert theirs.x is not None, f"problem {k}: TOPP-RA found no profile"
        assert np.max(theirs.x) < 1e-2 * toppra_ref.XCAP  # its cap on x bound nothing
        ours = r.schedule.duration
        assert ours == pytest.approx(toppra_ref.grid_time(grid.sigma, r.schedule.b), rel=1e-12)
        assert ours <= theirs.time * (1 + 1e-9), f"problem {k}: {ours} s against TOPP-RA's {theirs.time} s"
        rows = _rows_excess(ref, r.schedule.b)
        assert rows <= 1e-8, f"problem {k}: a row of TOPP-RA's exceeded by {rows:.3g} of its bound"
        dense = max(-c.margin_rel for c in r.checks if c.name in ("torque", "speed", "accel"))
        assert dense <= 1e-9, f"problem {k}: dense excess {dense:.3g}"
        worst["above_toppra"] = max(worst["above_toppra"], ours / theirs.time - 1)
        worst["below_toppra"] = max(worst["below_toppra"], 1 - ours / theirs.time)
        beyond += ours < theirs.time * (1 - 1e-4)
        worst["rows"], worst["dense"] = max(worst["rows"], rows), max(worst["dense"], dense)
        if k % 200 == 0:  # IPOPT on the same NLP (the same tightening), as test_reach holds the pass to it
            ip = _nlp_least_time(model, path, lim, "ipopt", tight)
            assert _nlp_least_time(model, path, lim, "pass", tight) == pytest.approx(ours, rel=1e-12)
            # reach.ZERO drops row coefficients below 1e-8 (next to a crank at rest): the pass's rows are
            # the NLP's to 1e-8 of b, so IPOPT may come out that much faster where they bind.
            assert ours <= ip * (1 + 1e-8)
            assert ours == pytest.approx(ip, rel=1e-5)
            worst["ipopt"] = max(worst["ipopt"], 1 - ours / ip)
    print(f"worst of {COUNT}: " + ", ".join(f"{k} {v:.3g}" for k, v in worst.items())
          + f"; {beyond} more than 0.01 % below TOPP-RA's")  # fmt: skip
