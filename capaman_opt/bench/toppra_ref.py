"""TOPP-RA (Pham & Pham 2018, PyPI ``toppra``) on the package's own grid and rows: the reference of
the least-time comparisons (the bench's and ``tests/timing/test_random_paths``).

So that the two least times may be held to 0.01 % of each other, TOPP-RA gets the same problem,
not merely the same path: the grid nodes of ``PathMethod`` (its sigma), the same rows and
the same node bounds, evaluated here without the package's path coefficients:

- per interval i (TOPP-RA's stage i, with u_i = sigma_ddot constant on it and
  x_i+1 = x_i + 2 h_i u_i, TOPP-RA's own discretisation), the torque and the acceleration at
  both ends of the interval (TOPP-RA's "Interpolation" scheme) and at its midpoint, and the
  speed at its midpoint (b there is x_i + h_i u_i);
- the speed at the nodes as bounds on x_i (b is linear in sigma, so this is the speed on both
  sides of every node); x = 0 at the stops of the grid; b free at the ends otherwise (where the
  path has alpha' = 0 the cranks are at rest whatever b is);
- every limit tightened by the fraction the solve used (``Transcription.tighten``, and what the
  dense check added).

The torque comes from ``Model.torques`` of the path's alpha, alpha', alpha'' (as TOPP-RA's own
``JointTorqueConstraint`` computes it from an inverse-dynamics function: a = tau(q, 0, q') - g,
b = tau(q, q', q'') - g, c = g = tau(q, 0, 0)), in one vectorised call per point set.

TOPP-RA's ``compute_parameterization`` fixes the end speeds; with b free at an end it would
not solve the same problem, so ``solve`` runs its two passes itself with TOPP-RA's own steps
(``compute_controllable_sets`` from the end's feasible interval, then ``_forward_step`` from the
largest controllable start, clipped to the controllable sets as TOPP-RA's forward pass does).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from capaman_opt.limits import Limits
from capaman_opt.model.model import Model
from capaman_opt.timing.paths import CrankPath

BIG = 1e8  # an absent bound on a row (TOPP-RA's LPs take no infinities)
# An absent bound on x = sigma_dot^2 (1/s^2): TOPP-RA's controllable sets fail to compute with 1e8 or
# more where no speed limit bounds x. 1e5 (sigma_dot <= 316/s: the path in no less than 3 ms) is far
# above any x of these problems; ``ToppraResult.x`` staying below 1 % of it says it bound nothing.
XCAP = 1e5


@dataclass
class ToppraResult:
    """TOPP-RA's least time on a grid: x = sigma_dot^2 at the nodes, the time (s), its solve (s), the
    forward steps it retried, its controllable sets."""

    x: np.ndarray | None
    time: float
    solve_s: float
    retries: int = 0  # forward steps TOPP-RA retried from a 0.1 % lower x (its remedy for rounding)
    K: np.ndarray | None = None  # the controllable sets (N+1, 2)


def _coefficients(model: Model, path: CrankPath, sigma: np.ndarray, side: np.ndarray) -> tuple[np.ndarray, ...]:
    """Torque = a u + b x + c and the path's alpha', alpha'' at the points (``side``: one-sided at breaks)."""
    q, d1, d2, _ = path.side_derivs(sigma, side)
    z = np.zeros_like(q)
    g = model.torques(q, z, z)
    return model.torques(q, z, d1) - g, model.torques(q, d1, d2) - g, g, d1, d2


def _constraint(model: Model, path: CrankPath, sigma: np.ndarray, stop: np.ndarray, limits: Limits,
                tight: dict[str, float]):  # fmt: skip
    """The rows as a TOPP-RA ``LinearConstraint`` (collocated: stage i's rows in (u_i, x_i))."""
    from toppra.constraint import LinearConstraint

    n = len(sigma) - 1
    h = np.diff(sigma)
    bounds = {
        fam: None if getattr(limits, fam) is None else getattr(limits, fam) * (1 - tight.get(fam, 0.0))
        for fam in ("torque", "speed", "accel")
    }  # fmt: skip
    left = _coefficients(model, path, sigma[:-1], np.ones(n))
    right = _coefficients(model, path, sigma[1:], -np.ones(n))
    mid = _coefficients(model, path, sigma[:-1] + h / 2, np.zeros(n))
    hh = h[:, None]
    rows_a, rows_b, rows_c, rows_hi = [], [], [], []

    def add(a: np.ndarray, b: np.ndarray, c: np.ndarray, bound: float) -> None:  # |a u + b x + c| <= bound
        rows_a.append(a)
        rows_b.append(b)
        rows_c.append(c)
        rows_hi.append(np.full_like(a, bound))

    for (ta, tb, tc, d1, d2), shift in ((left, 0.0), (right, 2.0), (mid, 1.0)):
        # at x + shift h u: b -> b x + shift h b u
        if bounds["torque"] is not None:
            add(ta + shift * hh * tb, tb, tc, bounds["torque"])
        if bounds["accel"] is not None:
            add(d1 + shift * hh * d2, d2, np.zeros_like(d1), bounds["accel"])
    if bounds["speed"] is not None:  # squared speed d1^2 (x + h u) <= v^2 at the midpoint, one-sided
        d1 = mid[3]
        rows_a.append(hh * d1**2)
        rows_b.append(d1**2)
        rows_c.append(np.zeros_like(d1))
        rows_hi.append(np.full_like(d1, bounds["speed"] ** 2))
    a, b, c, hi = (np.concatenate(r, axis=1) for r in (rows_a, rows_b, rows_c, rows_hi))
    m = a.shape[1]
    pad = np.zeros((1, m))
    a, b, c = (np.vstack([r, pad]) for r in (a, b, c))  # stage N: no rows
    hi = np.vstack([hi, np.full((1, m), BIG)])
    F = np.tile(np.vstack([np.eye(m), -np.eye(m)]), (n + 1, 1, 1))
    g = np.hstack([hi, hi])  # |v| <= bound (the squared speed is >= 0 anyway)
    xb = np.zeros((n + 1, 2))
    xb[:, 1] = XCAP
    if bounds["speed"] is not None:
        d1sq = np.maximum(np.max(path.side_derivs(sigma, np.ones(n + 1))[1] ** 2, axis=1),
                          np.max(path.side_derivs(sigma, -np.ones(n + 1))[1] ** 2, axis=1))  # fmt: skip
        with np.errstate(divide="ignore"):
            xb[:, 1] = np.minimum(XCAP, np.where(d1sq > 0, bounds["speed"] ** 2 / d1sq, XCAP))
    xb[stop, 1] = 0.0

    class Rows(LinearConstraint):
        def compute_constraint_params(self, path_, gridpoints, *args, **kwargs):
            return a, b, c, F, g, None, xb

    return Rows()


class _Path:
    """The package's path as TOPP-RA's geometric path (only its interval is read: the rows are given)."""

    def __init__(self, path: CrankPath) -> None:
        self.path = path

    @property
    def path_interval(self) -> np.ndarray:
        return np.array([0.0, 1.0])

    @property
    def dof(self) -> int:
        return 3

    def __call__(self, s, order: int = 0) -> np.ndarray:
        return self.path.derivs(np.atleast_1d(np.asarray(s, float)))[order]


class Problem:
    """One least-time problem for TOPP-RA: its rows built once (the setup), solved by ``solve``."""

    def __init__(self, model: Model, path: CrankPath, sigma: np.ndarray, stop: np.ndarray, limits: Limits,
                 tight: dict[str, float]) -> None:  # fmt: skip
        import toppra.algorithm as algo

        self.sigma, self.stop = np.asarray(sigma, float), np.asarray(stop, bool)
        con = _constraint(model, path, self.sigma, self.stop, limits, tight)
        self.inst = algo.TOPPRA([con], _Path(path), gridpoints=self.sigma, solver_wrapper="seidel")
        self.x_end = con.compute_constraint_params(None, None)[6][-1, 1]
        self.retries = 0

    def solve(self) -> ToppraResult:
        """TOPP-RA's controllable sets and greedy forward pass (its ``compute_parameterization`` with the
        end free, as the module docstring says, retries included); the time of its profile."""
        from toppra.constants import MAX_TRIES, TINY

        t0 = time.perf_counter()
        inst = self.inst
        n = len(self.sigma) - 1
        self.retries = 0
        K = inst.compute_controllable_sets(0.0, float(np.sqrt(self.x_end)))
        if np.isnan(K).any():
            return ToppraResult(None, np.inf, time.perf_counter() - t0)
        deltas = inst.solver_wrapper.get_deltas()
        xs = np.zeros(n + 1)
        xs[0] = K[0, 1]
        inst.solver_wrapper.setup_solver()
        i = tries = 0
        while i < n:
            res = inst._forward_step(i, xs[i], K[i + 1])
            if np.isnan(res[0]):  # TOPP-RA's remedy for a step that rounding made infeasible
                if tries >= MAX_TRIES:
                    inst.solver_wrapper.close_solver()
                    return ToppraResult(None, np.nan, time.perf_counter() - t0, self.retries)
                xs[i] = max(xs[i] - TINY, 0.999 * xs[i])
                tries += 1
                self.retries += 1
                continue
            tries = 0
            x_next = xs[i] + 2 * deltas[i] * res[0]
            x_next = max(x_next - TINY, 0.9999 * x_next)  # TOPP-RA's own guard against rounding
            xs[i + 1] = min(K[i + 1, 1], max(K[i + 1, 0], x_next))
            i += 1
        inst.solver_wrapper.close_solver()
        solve_s = time.perf_counter() - t0
        return ToppraResult(xs, grid_time(self.sigma, xs), solve_s, self.retries, K)


def grid_time(sigma: np.ndarray, x: np.ndarray) -> float:
    """The time of a profile with constant sigma_ddot on every interval: sum 2 h_i / (sqrt x_i + sqrt x_i+1)."""
    r = np.sqrt(np.maximum(x, 0.0))
    return float(np.sum(2 * np.diff(sigma) / (r[:-1] + r[1:])))


# ---------------------------------------------------------------------- random least-time problems
def random_problem(rng: np.random.Generator, model: Model) -> tuple[CrankPath, Limits]:
    """A random least-time problem that has a timing: 3 cranks, 2 to 6 waypoints in 55..125 deg
    (consecutive ones 10..50 deg apart per crank, so that a spline stays in reach), a straight
    (``LinearPath``) or a spline path (``SplinePath``); a torque limit 1.2 to 3 times the largest
    static torque along the path, and, each with probability 0.6, a speed limit (1.5..6 rad/s) and an
    acceleration limit (40..400 rad/s^2)."""
    from capaman_opt.timing.paths import LinearPath, SplinePath

    k = int(rng.integers(2, 7))
    w = [rng.uniform(70.0, 110.0, 3)]
    for _ in range(k - 1):
        step = rng.uniform(10.0, 50.0, 3) * rng.choice([-1.0, 1.0], 3)
        nxt = w[-1] + step
        nxt = np.where((nxt < 55.0) | (nxt > 125.0), w[-1] - step, nxt)  # turn back at the range's ends
        w.append(np.clip(nxt, 55.0, 125.0))
    way = np.radians(np.array(w))
    path = SplinePath(way) if rng.random() < 0.5 else LinearPath(way)
    q = path.derivs(np.linspace(0.0, 1.0, 201))[0]
    z = np.zeros_like(q)
    static = float(np.max(np.abs(model.torques(q, z, z))))
    lim = Limits(
        torque=static * rng.uniform(1.2, 3.0),
        speed=rng.uniform(1.5, 6.0) if rng.random() < 0.6 else None,
        accel=rng.uniform(40.0, 400.0) if rng.random() < 0.6 else None,
    )  # fmt: skip
    return path, lim
