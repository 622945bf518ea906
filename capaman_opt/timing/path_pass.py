"""The path method's solves without IPOPT, where they are exact.

- **min_time** on a constant-a grid under torque, speed and acceleration limits: the
  reachability pass (``reach``: controllable sets, greedy profile) finished by the chain
  interior point (``chain``), the NLP's optimum to a duality gap of 1e-12 in O(N).
- **min_peak_torque** under a duration bound, on the same grids: the least peak P* is the
  torque bound at which the least time equals the duration, T_min(P*) = D (T_min falls as P
  grows), and the least-time profile at P* is the only timing of duration D within P*
  (the least time is unique: its objective is strictly convex), hence the NLP's optimum. A
  root search on P over exact least-time solves finds it.

Each returns a ``Solution`` whose rows (``RowTable``) have the NLP's layout, so the binding
limits read as they would from IPOPT's; None sends the solve back to IPOPT.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from capaman_opt import nlp
from capaman_opt.limits import Limits
from capaman_opt.nlp import Progress
from capaman_opt.timing import chain, native, reach
from capaman_opt.timing.constraints import fill_bounds, row_bounds
from capaman_opt.timing.method import RowTable, Solution
from capaman_opt.timing.path_nlp import row_points
from capaman_opt.timing.problem import Transcription
from capaman_opt.timing.schedules import CONST, Grid, GridSchedule

PASS = "reachability pass"
KINDS = ("min_time", "min_peak_torque")
PEAK_RTOL = 1e-12  # the root search stops when the bracket of P is this narrow (relative)
log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class PassGrid:
    """What the pass reads of a path method (``PathMethod.pass_grid``): the grid and its bounds.

    Attributes
    ----------
    path : the crank path.
    grid : the path grid (nodes, steps, segment types, stops).
    pts : the constraint points on it.
    coef : the path coefficients at those points (``m``, ``c``, ``g``, ``d1``, ``d2``).
    flags : the limit families set (``limit_flags``).
    limits, tight : the limits and the fraction each family's bound is tightened by (as the NLP's rows).
    node_lb, node_ub : bounds on b at the nodes (1/s^2).
    bs : the NLP's scale of b.
    """

    path: Any
    grid: Grid
    pts: Any
    coef: dict
    flags: frozenset
    limits: Limits
    tight: dict
    node_lb: np.ndarray
    node_ub: np.ndarray
    bs: float


def applies(pg: PassGrid, kind: str, tr: Transcription) -> bool:
    """The solve of ``kind`` goes through the pass: it is exact for this grid and these limits, and
    the transcription does not ask for IPOPT (``Transcription.min_time``: "auto" takes IPOPT
    settings, when given, as asking for IPOPT)."""
    mode = tr.min_time
    if kind not in KINDS or mode == "ipopt" or (mode == "auto" and tr.ipopt_tuned):
        return False
    return reach.applicable(pg.grid, pg.flags)


def families(pg: PassGrid, peak: float | None = None) -> list[reach.Family]:
    """The torque, speed and acceleration rows of the NLP as linear functions of (b_i, b_i+1); with
    ``peak``, |torque| <= peak as well (within the torque limit)."""
    pts, coef = pg.pts, pg.coef
    ab = reach.ab_coefficients(pts.types, pts.theta, pg.grid.h[pts.ip])
    bounds = row_bounds(pg.limits, pg.tight, None)
    d1, z = coef["d1"], np.zeros_like(coef["d1"])
    spec = {"torque": (coef["m"], coef["c"], coef["g"]), "speed": (z, d1**2, z), "accel": (d1, coef["d2"], z)}
    out = []
    for fam, (al, be, ga) in spec.items():
        if fam != "torque" and fam not in pg.flags:
            continue
        lo, hi = bounds.get(fam, (-np.inf, np.inf))
        if fam == "speed":
            lo, hi = -np.inf, hi**2  # the rows hold the squared speed, as the NLP's
        if fam == "torque" and peak is not None:
            lo, hi = max(lo, -peak), min(hi, peak)
        idx = row_points(pg.grid, pts, fam)
        out.append(reach.family(fam, idx, tuple(c[idx] for c in ab), al[idx], be[idx], ga[idx], (lo, hi)))
    return out


@dataclass
class LeastTime:
    """One least-time solve: b at the nodes (None: infeasible, ``empty`` the node; or failed,
    ``failed`` True), the rows, interior-point iterations."""

    b: np.ndarray | None
    fams: list[reach.Family]
    iterations: int = 0
    empty: int | None = None
    failed: bool = False
    schedule: GridSchedule | None = None

    @property
    def duration(self) -> float:
        """The duration (s); inf when there is no timing, nan when the solve failed."""
        if self.failed:
            return math.nan
        return math.inf if self.schedule is None else float(self.schedule.duration)


def least_time(pg: PassGrid, peak: float | None = None) -> LeastTime:
    """The NLP's least-time b: reachability pass, then the chain interior point from its profile."""
    fams = families(pg, peak)
    st = reach.stages(fams, pg.pts.ip, pg.grid.n, pg.node_lb, pg.node_ub)
    res = reach.reach(st)
    if res.b is None:
        return LeastTime(None, fams, empty=res.empty)
    if np.max(res.b) > 1e10 * max(float(np.median(res.b)), 1e-300):
        # No limit bounds b where the cranks are at rest (alpha' = 0 and no torque limit): IPOPT takes it.
        log.info("reachability pass: b unbounded at the rest points (max %.3g); solving with IPOPT", np.max(res.b))
        return LeastTime(None, fams, failed=True)
    if res.residual > 1e-7:
        log.warning("reachability pass: rows off by %.3g after rounding; solving with IPOPT", res.residual)
        return LeastTime(None, fams, failed=True)
    # The greedy profile is optimal only where no row adds b_i and b_i+1 with one sign: finish exactly.
    c = np.where(pg.grid.types == CONST, 2.0, 3.0) * pg.grid.h
    opt = chain.least_time(st, c, pg.grid.stop, res.b)
    if not opt.converged:
        log.warning("least time: the interior point stopped at gap %.3g; solving with IPOPT", opt.gap)
        return LeastTime(None, fams, opt.iterations, failed=True)
    z = np.zeros(pg.grid.n)
    return LeastTime(opt.b, fams, opt.iterations, schedule=GridSchedule(pg.path, pg.grid, opt.b, z, z))


def _kernels_ready() -> float:
    """Load the compiled pass (``native``), else the CasADi sweeps, once per process; the time it took (s)."""
    t0 = time.perf_counter()
    if native.library() is None:
        reach.kernels(reach.width_for(39))  # torque and acceleration at 3 points, speed at 1, 3 cranks: <= 39 rows
        chain.kernels()
    return time.perf_counter() - t0


def _solution(pg: PassGrid, kind: str, lt: LeastTime, extra: list[tuple], f: float, t0: float, build_s: float,
              phase: str, progress: Progress | None) -> Solution:  # fmt: skip
    """A ``Solution`` with the rows of the families (and ``extra``: (name, values, lo, hi, points)) in the
    NLP's layout, their values at the solution, and its timing (or the words of the empty set)."""
    rows, bounds, vals = nlp.Rows(), {}, []
    b = None if lt.schedule is None else lt.schedule.b
    items = [(f_.name, None if b is None else f_.values(b, pg.pts.ip), f_.lo, f_.hi, f_.points) for f_ in lt.fams]
    for name, v, lo, hi, points in items + extra:
        rows.add(name, ca.DM(len(points), 3) if np.ndim(v) != 1 else ca.DM(len(points), 1), points=points)
        bounds[name] = (lo, hi)
        vals.append(np.zeros(rows.size(name)) if v is None else np.ravel(v, order="F"))
    lbg, ubg = fill_bounds(rows, rows.n, bounds)
    words = None
    if b is None:
        where = pg.path.where(float(pg.grid.sigma[lt.empty]))
        words = [f"no speed {where} lets the motion go on to the end within the limits "
                 "(the controllable set of the reachability pass is empty there)"]  # fmt: skip
    x = np.zeros(pg.grid.n + 1) if b is None else b / pg.bs
    status = "Pass_Infeasible" if b is None else "Pass_Succeeded"
    solve_s = time.perf_counter() - t0
    out = nlp.Outcome(status, b is not None, x, f, np.concatenate(vals), np.zeros(rows.n), np.zeros(x.size),
                      lt.iterations, solve_s)  # fmt: skip
    if progress is not None:
        progress({"phase": phase, "iter": 0, "objective": f, "inf_pr": 0.0})
    return Solution(out, lbg, ubg, RowTable(rows, build_s), lt.schedule, kind, build_s, PASS, words)


def min_time(pg: PassGrid, phase: str, progress: Progress | None) -> Solution | None:
    """min_time by the pass; None (IPOPT then) when rounding spoilt it."""
    build_s = _kernels_ready()
    t0 = time.perf_counter()
    lt = least_time(pg)
    if lt.failed:
        return None
    return _solution(pg, "min_time", lt, [], lt.duration, t0, build_s, phase, progress)


def min_peak(pg: PassGrid, dur: tuple[float, float], start_b: np.ndarray, phase: str,
             progress: Progress | None) -> Solution | None:  # fmt: skip
    """The least peak torque within the duration bound ``dur``, by a root search on the torque bound.

    None (IPOPT then) when a solve failed, or when the least time stays below the duration
    down to the lowest feasible bound (the optimum is then not unique: the NLP picks one).
    """
    build_s = _kernels_ready()
    t0 = time.perf_counter()
    D = float(dur[1])
    cache: dict[float, LeastTime] = {}

    def solve_at(p: float) -> LeastTime:
        if p not in cache:
            cache[p] = least_time(pg, p)
        return cache[p]

    # The greedy profile's time (no interior point; never below the least time) brackets the root
    # cheaply: its root p_g has T(p_g) <= D, so P* lies a little below it.
    greedy: dict[float, float] = {}

    def greedy_at(p: float) -> float:
        if p not in greedy:
            greedy[p] = greedy_time(pg, p)
        return greedy[p]

    tau0 = families(pg)[0].values(np.maximum(start_b, 0.0), pg.pts.ip)
    lo, hi = _bracket(greedy_at, max(float(np.max(np.abs(tau0))), 1e-9), D)
    p_g = None if hi is None else _root(greedy_at, lo, hi, D, 1e-7)
    if p_g is None:
        return None
    lo, hi = _bracket(lambda p: solve_at(p).duration, p_g, D, shrink=0.999)
    p = None if hi is None else _root(lambda q: solve_at(q).duration, lo, hi, D, PEAK_RTOL)
    if p is None or solve_at(p).failed:
        return None
    lt = solve_at(p)
    if lt.duration < D * (1 - 1e-9):  # the time falls below D already at the lowest feasible bound
        return None
    k = (lt.duration / D) ** 2  # stretch by the ~1e-12 the search leaves: the duration exactly
    z = np.zeros(pg.grid.n)
    lt.schedule = GridSchedule(pg.path, pg.grid, lt.b * k, z, z)
    lt.fams = families(pg)  # the rows as the NLP has them: the torque limit's, and the peak's below
    tau = lt.fams[0].values(lt.schedule.b, pg.pts.ip)
    pts = np.arange(pg.pts.n)
    extra = [("peak_pos", tau - p, -np.inf, 0.0, pts), ("peak_neg", -tau - p, -np.inf, 0.0, pts),
             ("duration", np.array([lt.schedule.duration]), *dur, np.zeros(1, int))]  # fmt: skip
    lt.iterations = sum(v.iterations for v in cache.values())
    return _solution(pg, "min_peak_torque", lt, extra, p, t0, build_s, phase, progress)


def greedy_time(pg: PassGrid, peak: float) -> float:
    """The time of the greedy profile of the pass under |torque| <= peak (inf: no timing; nan: failed)."""
    res = reach.reach(reach.stages(families(pg, peak), pg.pts.ip, pg.grid.n, pg.node_lb, pg.node_ub))
    if res.b is None:
        return math.inf
    z = np.zeros(pg.grid.n)
    t = GridSchedule(pg.path, pg.grid, res.b, z, z).duration
    return t if math.isfinite(t) and t > 0 and res.residual <= 1e-7 else math.nan


def _bracket(time_at, p: float, D: float, shrink: float = 0.5) -> tuple[float, float | None]:
    """(lo, hi) with time_at(lo) > D >= time_at(hi), from p (hi doubled, lo shrunk); hi None on failure."""
    hi = p
    while not time_at(hi) <= D:
        if math.isnan(time_at(hi)) or hi > 1e6 * p:
            return hi, None
        hi *= 2.0
    lo = hi * shrink
    while time_at(lo) <= D:
        hi, lo = lo, lo * shrink
        if lo < 1e-12 * p:
            return lo, None
    return (lo, None) if math.isnan(time_at(lo)) else (lo, hi)


def _root(time_at, lo: float, hi: float, D: float, rtol: float) -> float | None:
    """The bound p in [lo, hi] with least time D (T(lo) > D >= T(hi)): regula falsi (Illinois), bisection
    while T(lo) is infinite (the bound infeasible); the feasible end of the final bracket (None: failed)."""
    f_lo, f_hi = time_at(lo) - D, time_at(hi) - D
    side = 0
    for _ in range(200):
        if hi - lo <= rtol * hi:
            return hi
        if math.isfinite(f_lo):
            p = hi - f_hi * (hi - lo) / (f_hi - f_lo)
            p = min(max(p, lo + 1e-3 * (hi - lo)), hi - 1e-3 * (hi - lo))  # keep strictly inside
        else:
            p = 0.5 * (lo + hi)
        fp = time_at(p) - D
        if math.isnan(fp):
            return None
        if fp > 0:
            lo, f_lo = p, fp
            if side == -1:
                f_hi /= 2  # Illinois: the end that stays gets half its weight
            side = -1
        else:
            hi, f_hi = p, fp
            if side == 1 and math.isfinite(f_lo):
                f_lo /= 2
            side = 1
    return hi
