"""The exact least time on the path grid: a primal-dual interior point on the chain structure.

The greedy forward pass of ``reach`` gives the pointwise largest b only where raising b_i
never lowers what interval i allows for b_i+1. Rows that add b_i and b_i+1 with the same sign
break that: the speed at an interval's midpoint bounds (b_i + b_i+1) / 2, and rows near a
crank at rest (alpha' ~ 0, where the b-term outweighs the a-term) do the same. There the
greedy profile zig-zags and is slower than the optimum (by 1e-6 to 3e-4 on the paths tried).

So the optimum of

    min sum_i c_i / (sqrt(b_i) + sqrt(b_i+1))      (c_i = 2 h_i, or 3 h_i on the t^3 ramps)
    s.t. p b_i + q b_i+1 <= s  (every row of interval i),   0 <= b <= ub,   b = 0 at stops,

(the NLP of ``path_nlp`` for min_time, exactly) is found by Mehrotra's predictor-corrector
method from the greedy profile, shrunk into the interior. Every row touches two neighbouring
nodes and every term of the objective too, so each Newton system reduces to a tridiagonal
one: O(N) per iteration, 10-20 iterations to a duality gap below 1e-12 of the time. The rows,
rounds and iterations run compiled from C (``native``'s ``chain_least_time``: the same steps,
~5x faster than NumPy's ~100 array operations an iteration); without a C compiler in NumPy,
with a compiled Thomas sweep chunk by chunk like ``reach``'s.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from capaman_opt.model import compiled
from capaman_opt.timing import native
from capaman_opt.timing.reach import BIG, Stages, sweep

GAP = 1e-12  # duality gap, relative to the time: the optimum's time is exact to this
MAX_ITER = 80
CHUNK = 512  # rows a call of the compiled tridiagonal sweeps
MU0 = 0.1  # start complementarity, relative to the time per row
CENTRAL = 1e-6  # no complementarity product below this fraction of their mean (after a step)
NEAR = 0.03  # rows within this fraction of b of their bound at the start enter the interior point ...
# ... on grids of up to NEAR_N intervals; on finer grids the fraction falls as 1 / N: the optimum departs from the
# greedy profile by about the zig-zag of the greedy profile, which shrinks with the interval (measured: the bench
# paths need 0.03 at N = 200 to close in one round, 0.005 at N = 1000). A row the result breaks is added anyway.
NEAR_N = 200
SHRINK = 0.999  # the start: the greedy profile scaled into the interior of the rows
# A corrector step the centrality guard cut below this fraction of the step to the boundary is replaced by a pure
# centring step (sigma = 1): repeated cuts stalled the iteration on 2 of 1,000 random problems (80 steps of 1e-6).
STALL = 0.1
# After this many iterations without the gap halving, the corrector drops Mehrotra's second-order term for good:
# on a nonlinear objective it can keep the iterates cycling (a row set where the gap stayed at 3e-4 for 80 steps
# converges in 55 without it; on 130 other problems the iteration counts are the same).
PLAIN_AFTER = 8


def kernels() -> tuple[ca.Function, ca.Function]:
    """The two sweeps of a symmetric tridiagonal solve (diagonal d, off-diagonal e), ``CHUNK`` rows a call."""
    return _kernels(compiled.enabled())


@functools.lru_cache(maxsize=2)
def _kernels(jit: bool) -> tuple[ca.Function, ca.Function]:
    # keyed by whether compiling is on (CAPAMAN_OPT_JIT): the compiled sweeps are not the VM's bit for bit
    st = ca.SX.sym("st", 2)  # (c', r') of the previous row
    row = ca.SX.sym("row", 4)  # d_i, e_i-1, e_i, r_i
    den = row[0] - row[1] * st[0]
    fwd = ca.Function("thomas_forward", [st, row], [ca.vertcat(row[2] / den, (row[3] - row[1] * st[1]) / den)])
    x = ca.SX.sym("x")
    cr = ca.SX.sym("cr", 2)
    back = ca.Function("thomas_backward", [x, cr], [cr[1] - cr[0] * x])
    return compiled.compile_function(fwd.mapaccum(CHUNK)), compiled.compile_function(back.mapaccum(CHUNK))


def solve_tridiagonal(d: np.ndarray, e: np.ndarray, r: np.ndarray) -> np.ndarray:
    """x with d_i x_i + e_i-1 x_i-1 + e_i x_i+1 = r_i (d: (n,), e: (n-1,), r: (n,)); SPD, no pivoting."""
    fwd, back = kernels()
    n = len(d)
    rows = np.zeros((n, 4))
    rows[:, 0], rows[1:, 1], rows[:-1, 2], rows[:, 3] = d, e, e, r
    cr = sweep(fwd, np.zeros(2), rows, CHUNK)
    return sweep(back, np.zeros(1), cr[::-1], CHUNK)[::-1, 0]


@dataclass(frozen=True)
class Rows:
    """Every inequality row of the grid, p x_i + q x_i+1 <= s, laid out per interval: (N, W) arrays
    (interval i's rows, then the bounds 0 <= x_i <= ub_i as rows of interval i, and those of the
    last node as rows of the last interval); ``m`` marks the real entries (the rest are 0 <= 1)."""

    p: np.ndarray
    q: np.ndarray
    s: np.ndarray
    m: np.ndarray

    def gx(self, x: np.ndarray) -> np.ndarray:
        """G x, (N, W)."""
        return self.p * x[:-1, None] + self.q * x[1:, None]

    def gt(self, v: np.ndarray) -> np.ndarray:
        """G^T v, (N+1,)."""
        out = np.zeros(len(v) + 1)
        out[:-1] += np.einsum("ij,ij->i", self.p, v)
        out[1:] += np.einsum("ij,ij->i", self.q, v)
        return out

    def gtdg(self, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """G^T diag(d) G: its diagonal and off-diagonal."""
        dp = d * self.p
        diag = np.zeros(len(d) + 1)
        diag[:-1] += np.einsum("ij,ij->i", dp, self.p)
        diag[1:] += np.einsum("ij,ij->i", d * self.q, self.q)
        return diag, np.einsum("ij,ij->i", dp, self.q)


def all_rows(st: Stages, fixed: np.ndarray) -> Rows:
    """The intervals' half-planes (fixed nodes, b = 0 at stops, are no variables) and the node bounds."""
    n = st.p.shape[0]
    p = np.where(fixed[:-1, None], 0.0, st.p)
    q = np.where(fixed[1:, None], 0.0, st.q)
    m = (st.s < BIG / 2) & ((p != 0) | (q != 0))
    free, up = ~fixed, ~fixed & (st.ub < BIG / 2)
    ub = np.where(up, st.ub, 0.0)
    z = np.zeros((n, 4))
    bp, bq, bs, bm = z.copy(), z.copy(), z.copy(), np.zeros((n, 4), bool)
    bp[:, 0], bm[:, 0] = -1.0, free[:-1]  # -x_i <= 0
    bp[:, 1], bs[:, 1], bm[:, 1] = 1.0, ub[:-1], up[:-1]  # x_i <= ub_i
    bq[-1, 2], bm[-1, 2] = -1.0, free[-1]  # the last node's
    bq[-1, 3], bs[-1, 3], bm[-1, 3] = 1.0, ub[-1], up[-1]
    P, Q = np.hstack([np.where(m, p, 0.0), bp]), np.hstack([np.where(m, q, 0.0), bq])
    M = np.hstack([m, bm])
    S = np.where(M, np.hstack([np.where(m, st.s, 0.0), bs]), 1.0)
    return Rows(np.where(M, P, 0.0), np.where(M, Q, 0.0), S, M)


def _objective(x: np.ndarray, c: np.ndarray, fixed: np.ndarray) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """sum c_i / (sqrt x_i + sqrt x_i+1) with its gradient and tridiagonal Hessian (fixed nodes at 0)."""
    r = np.sqrt(np.where(fixed, 0.0, np.maximum(x, 1e-300)))  # rounding may leave a free node at -0
    with np.errstate(divide="ignore"):
        gnode = np.where(fixed, 0.0, 0.5 / r)  # d sqrt(x) / dx
        hnode = np.where(fixed, 0.0, -0.25 / (r * x))  # d2 sqrt(x) / dx2
    S = r[:-1] + r[1:]
    f1, f2 = -c / S**2, 2 * c / S**3  # first and second derivative of c / S in S
    g0, g1 = gnode[:-1], gnode[1:]
    grad = np.zeros_like(x)
    grad[:-1] += f1 * g0
    grad[1:] += f1 * g1
    diag = np.zeros_like(x)
    diag[:-1] += f2 * g0**2 + f1 * hnode[:-1]
    diag[1:] += f2 * g1**2 + f1 * hnode[1:]
    return float(np.sum(c / S)), grad, diag, f2 * g0 * g1


def _to_boundary(v: np.ndarray, dv: np.ndarray) -> float:
    """The largest step keeping v + step dv >= 0 (v > 0; no fancy indexing: it is the hot spot)."""
    worst = float(np.max(-dv / v))
    return 1.0 / worst if worst > 0 else np.inf


def _centred_step(
    z: np.ndarray, lam: np.ndarray, dz: np.ndarray, dl: np.ndarray, mk: np.ndarray, alpha: float
) -> float:
    """The step, halved until no product z lam falls below ``CENTRAL`` of their mean: a pair running to
    (0, 0) together (where the optimum is degenerate) would end the iteration in 0 / 0."""
    m = float(np.sum(mk))
    for _ in range(20):
        zl = (z + alpha * dz) * (lam + alpha * dl)
        if float(np.min(np.where(mk > 0, zl, np.inf))) >= CENTRAL * float(np.sum(zl)) / m:
            break
        alpha *= 0.5
    return alpha


@dataclass
class ChainResult:
    """The optimum: b at the nodes, the time, iterations, whether the gap closed, the gap (relative)."""

    b: np.ndarray
    time: float
    iterations: int
    converged: bool
    gap: float


@dataclass
class _Newton:
    """One iteration's reduced Newton system: tridiagonal (diag, off), the fixed right-hand side
    part ``base``, and what recovers the multipliers' and slacks' steps."""

    R: Rows
    fixed: np.ndarray
    diag: np.ndarray
    off: np.ndarray
    base: np.ndarray
    d: np.ndarray
    rp: np.ndarray
    z: np.ndarray

    def step(self, rc: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(dx, dlam, dz) for the complementarity residual rc (z lam - target)."""
        R, z = self.R, self.z
        dx = solve_tridiagonal(self.diag, self.off, np.where(self.fixed, 0.0, self.base + R.gt(rc / z)))
        gdx = R.gx(dx)
        return dx, self.d * (gdx + self.rp) - rc / z, -self.rp - gdx


def take(R: Rows, keep: np.ndarray) -> Rows:
    """The rows where ``keep``, moved to the front of each interval (the arrays cut to the widest)."""
    order = np.argsort(~keep, axis=1, kind="stable")[:, : max(int(keep.sum(axis=1).max()), 1)]
    m = np.take_along_axis(keep, order, axis=1)
    p, q, s = (np.where(m, np.take_along_axis(a, order, axis=1), fill) for a, fill in ((R.p, 0.0), (R.q, 0.0),
                                                                                          (R.s, 1.0)))  # fmt: skip
    return Rows(p, q, s, m)


def least_time(st: Stages, c: np.ndarray, fixed: np.ndarray, start: np.ndarray) -> ChainResult:
    """The least-time b on the grid (see the module docstring).

    Only the rows within ``NEAR`` (less on grids finer than ``NEAR_N``) of binding at the start
    enter the interior point (most rows are far from their bounds, and the iterations cost what
    the rows do); every row
    is checked at its result, and rows it breaks are added (three rounds at most).

    Parameters
    ----------
    st : the rows of every interval and the node bounds (``reach.stages``).
    c : (N,) interval time constants: time of interval i = c_i / (sqrt b_i + sqrt b_i+1).
    fixed : (N+1,) nodes held at b = 0 (stops).
    start : (N+1,) a feasible profile (the greedy pass's), scaled into the interior to start.
    """
    lib = native.library()
    if lib is not None:  # the same steps compiled
        return _least_time_native(lib, st, c, fixed, start)
    every = all_rows(st, fixed)
    x0 = np.where(fixed, 0.0, start)
    size = (x0[:-1] + x0[1:])[:, None] + 1e-300  # how far b may move, about
    slack = every.s - every.gx(x0)
    keep = every.m & ((slack <= _near(len(c)) * size) | (every.s == 0))  # b >= 0 always: it keeps sqrt(b) defined
    its = 0
    for _ in range(3):
        res = _ipm(take(every, keep), c, fixed, x0)
        its += res.iterations
        broken = every.m & ~keep & (every.gx(res.b) - every.s > 1e-12 * (size + np.abs(every.s)))
        if not res.converged or not broken.any():
            break
        keep |= broken
    res.iterations = its
    res.converged = res.converged and not broken.any()
    return res


def _near(n: int) -> float:
    """How near binding (relative to b) a row must be at the start to enter the interior point."""
    return NEAR * min(1.0, NEAR_N / n)


def _floor(start: np.ndarray, fixed: np.ndarray) -> float:
    # Off zero where the greedy profile touches it (a zig-zag next to a rest point can): sqrt(b) there would
    # stall every step. Rows this breaks start at a small slack and are driven to feasibility.
    return 1e-3 * float(np.median(start[~fixed])) if np.any(~fixed) else 0.0


def _least_time_native(lib, st: Stages, c: np.ndarray, fixed: np.ndarray, start: np.ndarray) -> ChainResult:
    """``least_time`` compiled (``native.chain_least_time``: its rows, rounds and interior point)."""
    n, w = st.p.shape
    x, out = np.empty(n + 1), np.zeros(4)
    if native.call(lib.chain_least_time, n, w, st.p, st.q, st.s, st.ub, fixed, c, start, _near(n), BIG,
                   _floor(start, fixed), SHRINK, MU0, GAP, CENTRAL, STALL, PLAIN_AFTER, MAX_ITER, x,
                   out) != 0:  # fmt: skip
        raise MemoryError("chain interior point: out of memory")
    return ChainResult(x, float(out[0]), int(out[3]), bool(out[2]), float(out[1]))


def _ipm(R: Rows, c: np.ndarray, fixed: np.ndarray, start: np.ndarray) -> ChainResult:
    """Mehrotra's predictor-corrector on the rows R from the start (shrunk into their interior)."""
    floor = _floor(start, fixed)
    mk = R.m.astype(float)
    pad = 1.0 - mk  # the padding entries hold lam = 0 (and never move)
    x = np.where(fixed, 0.0, np.maximum(SHRINK * start, floor))
    scale = max(float(np.max(np.abs(x))), 1.0)
    z = np.where(R.m, np.maximum(R.s - R.gx(x), 1e-6 * scale), 1.0)  # rows the start breaks: driven to them
    m = int(R.m.sum())
    lam = mk * (MU0 * _objective(x, c, fixed)[0] / m) / z
    it, gap, f = 0, np.inf, np.nan
    best, since = np.inf, 0  # the least gap that halved the one before, and the iterations since
    for it in range(1, MAX_ITER + 1):
        f, grad, hd, ho = _objective(x, c, fixed)
        rd = np.where(fixed, 0.0, grad + R.gt(lam))
        rp = mk * (R.gx(x) + z - R.s)
        gap = float(np.einsum("ij,ij->", z, lam))
        if not np.isfinite(gap):
            break
        best, since = (gap, 0) if gap < 0.5 * best else (best, since + 1)
        # The gap bounds the time's excess over the optimum (with feasible rows); stationarity is left to
        # it: where active rows are nearly parallel their multipliers are ill-determined, not the profile.
        if gap <= GAP * f and float(np.max(np.abs(rp))) <= 1e-10 * scale:
            return ChainResult(np.where(fixed, 0.0, x), f, it, True, gap / f)
        d = lam / z
        gd, go = R.gtdg(d)
        nw = _Newton(R, fixed, np.where(fixed, 1.0, hd + gd), np.where(fixed[:-1] | fixed[1:], 0.0, ho + go),
                     -rd - R.gt(d * rp), d, rp, z)  # fmt: skip
        mu = gap / m
        _, dla, dza = nw.step(z * lam)  # predictor (affine scaling)
        a_aff = min(1.0, _to_boundary(z, dza), _to_boundary(lam + pad, dla))
        sigma = (float(np.einsum("ij,ij->", z + a_aff * dza, lam + a_aff * dla)) / m / mu) ** 3
        second = dza * dla if since < PLAIN_AFTER else 0.0  # Mehrotra's term, while the gap keeps halving
        dx, dl, dz = nw.step(mk * (z * lam + second - sigma * mu))  # corrector, centred
        a_max = min(1.0, 0.995 * min(_to_boundary(z, dz), _to_boundary(lam + pad, dl)))
        alpha = _centred_step(z, lam, dz, dl, mk, a_max)
        if alpha < STALL * a_max:  # the products left the centre: step back to it instead (sigma = 1)
            dx, dl, dz = nw.step(mk * (z * lam - mu))
            a_max = min(1.0, 0.995 * min(_to_boundary(z, dz), _to_boundary(lam + pad, dl)))
            alpha = _centred_step(z, lam, dz, dl, mk, a_max)
        x = np.where(fixed, 0.0, x + alpha * dx)
        z, lam = z + alpha * dz, lam + alpha * dl
    return ChainResult(np.where(fixed, 0.0, np.maximum(x, 0.0)), f, it, False, gap / max(f, 1e-300))
