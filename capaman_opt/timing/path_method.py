"""The path method: retime a fixed path alpha(sigma) in the (a, b) form (``path_nlp``; min_time and
min_peak_torque without IPOPT where ``path_pass`` is exact).

Where a limit is exceeded between grid points on the dense check, the driver tightens it
on the grid and solves again from the previous solution (``restart``).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from capaman_opt.nlp import Progress, RowInfo
from capaman_opt.timing import path_pass
from capaman_opt.timing.coefficients import max_feasible_b, path_coefficients
from capaman_opt.timing.constraints import (
    FAMILY_KIND,
    FAMILY_WORDS,
    LIMIT_KEYS,
    PEAK_FAMILIES,
    fill_bounds,
    limit_flags,
    row_bounds,
)  # fmt: skip
from capaman_opt.timing.method import RowTable, Solution
from capaman_opt.timing.path_nlp import (
    PARAM_KEYS,
    SCREENED,
    PathNLP,
    RowValues,
    constraint_points,
    energy_points,
    path_nlp,
    row_points,
    row_values,
)  # fmt: skip
from capaman_opt.timing.paths import CrankPath, LinearPath, MotionPath
from capaman_opt.timing.problem import TimingProblem, Transcription
from capaman_opt.timing.schedules import LINEAR, BlendSchedule, GridSchedule, LinearSchedule, PathSchedule, make_grid
from capaman_opt.timing.verify import check_geometry, mvc_words, static_words

PATH_TIGHTEN = ("torque", "speed", "accel", "torque_speed", "jerk", "torque_rate")  # limits that timing moves

# Screening. IPOPT's iteration costs in proportion to the rows, and on a fine grid with every
# limit set most of them never come near their bound (3.6 % bind at the optimum of
# problems/spline_all_limits.toml). Above SCREEN_ROWS limit rows, an NLP holds only the rows
# that may bind: at first those at SCREEN_START of their bound or more at the start (and, at
# every point, the crank nearest its torque, speed and acceleration bounds, so that the
# relaxation is bounded); after each solve, every row left out that reaches SCREEN_NEAR of its
# bound joins (with its neighbours), and the NLP is solved again from there while some row left
# out is at or over its bound. A solution that meets every row of the structure solves the
# whole NLP (it is the optimum of a relaxation and feasible for the rest).
SCREEN_ROWS = 3000
SCREEN_START = 0.5
SCREEN_NEAR = 0.9
SCREEN_ROUNDS = 8
SCREEN_GROW = 3
# IPOPT from a previous solution and its multipliers (the next screening round, a tightened solve).
# The start is a converged point: pushing it 1e-6 inside its bounds (IPOPT's default for a warm
# start) undoes most of it, and a tightened solve then took 16 iterations; 1e-9 takes it 3-4.
WARM_START = {"warm_start_init_point": "yes", "warm_start_bound_push": 1e-9, "warm_start_mult_bound_push": 1e-9,
              "warm_start_slack_bound_push": 1e-9}  # fmt: skip


def base_schedule(path: CrankPath) -> PathSchedule:
    """The paper's law on the path, duration 1 s: the motion itself, or the cubic blend from stop to stop."""
    if isinstance(path, LinearPath):  # the paper's cubic law, segment times in proportion to their lengths
        return LinearSchedule(path, path.waypoint_sigma, path.waypoint_sigma)
    if isinstance(path, MotionPath):
        return LinearSchedule(path, np.array([0.0, 1.0]), np.array([0.0, 1.0]))
    return BlendSchedule(path, np.array([0.0, 1.0]), np.array([0.0, 1.0]))  # a spline: 3 s^2 - 2 s^3 in sigma


class PathMethod:
    """One path problem on one grid: path data computed once, NLPs from the bounded cache.

    A start of its NLP is ``(b, x)``: b at the grid nodes (1/s^2), and optionally a whole
    previous solution x.

    Parameters
    ----------
    problem : the path problem.
    tr : the transcription.
    """

    binding_families = (*LIMIT_KEYS, *PEAK_FAMILIES)
    too_short_words = "under these limits (min_time on the same grid)"

    def __init__(self, problem: TimingProblem, tr: Transcription) -> None:
        self.problem, self.tr = problem, tr
        self.model, self.path, self.limits = problem.model, problem.path, problem.limits
        self.flags = limit_flags(self.limits)
        self.tight = dict.fromkeys(PATH_TIGHTEN, tr.tighten)
        self.initial_label = "the given motion" if isinstance(self.path, MotionPath) else "the paper's cubic timing"
        self.bs = 1.0  # scale of b in the NLP (1 / the initial duration^2)
        self.grid = None
        self._energy: dict | None = None
        self.keep: dict[str, np.ndarray] | None = None  # the rows of the screened NLPs (grows, never shrinks)
        self._b_mvc: np.ndarray | None = None
        self.rounds: list[int] = []  # screening rounds of each screened solve (-1: it fell back to the whole NLP)

    # ------------------------------------------------------------ data
    def prepare(self) -> None:
        """The grid, its constraint points and the path coefficients there (once)."""
        if self.grid is not None:
            return
        pb, tr = self.problem, self.tr
        self.grid = make_grid(pb.path, tr.grid_points, pb.ramps, linear=pb.linear_accel)
        self.pts = constraint_points(self.grid)
        g = self.grid
        self.sig_p = g.sigma[self.pts.ip] + g.h[self.pts.ip] * self.pts.theta
        rates = bool(self.flags & {"jerk", "torque_rate"})
        self.coef = path_coefficients(self.model, self.path, self.sig_p, self.pts.side, rates=rates)

    def energy_coefficients(self) -> dict:
        """Path coefficients at the Gauss points of the torque-squared integral (once)."""
        self.prepare()
        if self._energy is None:
            ep, _, _ = energy_points(self.grid)
            sig = self.grid.sigma[ep.ip] + self.grid.h[ep.ip] * ep.theta
            self._energy = path_coefficients(self.model, self.path, sig, rates=False)
        return self._energy

    def params(self, pn: PathNLP) -> np.ndarray:
        """The NLP's parameters: interval lengths, scales and weights, path data."""
        lim, ob = self.limits, self.problem.objective
        ratio = lim.stall_torque / lim.no_load_speed if lim.stall_torque is not None else 1.0
        parts = [self.grid.h, [self.bs, ratio, ob.weight_time, ob.weight_torque]]
        parts += [self.coef[PARAM_KEYS[nm]].ravel(order="F") for nm in pn.param_names]
        if pn.energy:
            e = self.energy_coefficients()
            parts += [e[k].ravel(order="F") for k in ("g", "m", "c")]
        return np.concatenate([np.asarray(p, float).ravel() for p in parts])

    def bounds(self, pn: PathNLP, dur: tuple[float, float] | None) -> tuple[np.ndarray, np.ndarray]:
        """lbg, ubg: the tightened limits (the speed rows hold the squared speed), structure, duration."""
        return self._row_bounds(pn.nlp.rows, dur)

    def _row_bounds(self, rows: Any, dur: tuple[float, float] | None) -> tuple[np.ndarray, np.ndarray]:
        b = row_bounds(self.limits, self.tight, dur)
        if "speed" in b:
            b["speed"] = (-np.inf, b["speed"][1] ** 2)
        return fill_bounds(rows, rows.n, b)

    def pass_grid(self) -> path_pass.PassGrid:
        """The grid and its bounds, as the reachability pass reads them (after ``prepare``)."""
        lb, ub = self.node_bounds()
        return path_pass.PassGrid(self.path, self.grid, self.pts, self.coef, self.flags, self.limits,
                                  dict(self.tight), lb, ub, self.bs)  # fmt: skip

    def node_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Bounds on b at the nodes (1/s^2): >= 0, 0 at stops, and on constant-a grids the speed limit.

        (On constant-a grids b is linear between nodes, so the speed limit at both sides of
        every node is exact, and it is a bound on b there.)
        """
        g, n = self.grid, self.grid.n
        lb, ub = np.zeros(n + 1), np.full(n + 1, np.inf)
        if self.limits.speed is not None and not np.any(g.types == LINEAR):
            vmax = (self.limits.speed * (1 - self.tight["speed"])) ** 2
            d1sq = np.max(self.coef["d1"] ** 2, axis=1)
            with np.errstate(divide="ignore"):
                bmax = np.where(d1sq > 0, vmax / d1sq, np.inf)
            at_node = self.pts.theta != 0.5
            node = self.pts.ip + (self.pts.theta == 1)
            np.minimum.at(ub, node[at_node], bmax[at_node])
        ub[g.stop] = 0.0
        return lb, ub

    def _node_mvc(self) -> np.ndarray:
        """The maximum velocity curve at the start of every interval (1/s^2, a little above: a bound)."""
        if self._b_mvc is None:
            at = np.flatnonzero(self.pts.theta == 0)  # one per interval, in order
            coef = {k: self.coef[k][at] for k in ("g", "m", "c", "d1", "d2")}
            b = max_feasible_b(coef, self.limits, iters=32)  # within 1.1e-10 below the curve: the 1e-9 covers it
            self._b_mvc = np.where(b >= 0, b * (1 + 1e-9) + 1e-12, np.inf)
        return self._b_mvc

    def xbounds(self, pn: PathNLP, screened: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """lbx, ubx: ``node_bounds`` on b (scaled), peaks >= 0; screened, also the maximum velocity curve."""
        n, nx = self.grid.n, pn.nlp.nx
        lbx, ubx = np.full(nx, -np.inf), np.full(nx, np.inf)
        lb, ub = self.node_bounds()
        if screened:  # implied by the rows at each node's start, whichever are in: the relaxation stays bounded
            ub[:n] = np.minimum(ub[:n], self._node_mvc())
        lbx[: n + 1], ubx[: n + 1] = lb / self.bs, ub / self.bs
        lbx[n + 1 + 2 * len(pn.ilin) :] = 0.0  # peak copies
        return lbx, ubx

    def x0(self, pn: PathNLP, b_nodes: np.ndarray, peak: float = 1.0) -> np.ndarray:
        """The NLP's variables from b at the nodes (a from b; the peak copies at ``peak``)."""
        g = self.grid
        b = np.maximum(np.asarray(b_nodes, float), 0.0)
        b[g.stop] = 0.0
        a = (np.diff(b) / (2 * g.h))[pn.ilin]
        x = np.concatenate([b, a, a]) / self.bs
        if pn.nlp.nx > x.size:
            x = np.concatenate([x, np.full(pn.nlp.nx - x.size, peak)])
        return x

    # ------------------------------------------------------------ the method protocol
    def reasons(self) -> list[str]:
        """Geometry and static torque; then points where no (a, b) meets the limits (not when every
        solve goes through the pass: its empty set finds them, and ``solve`` words them then)."""
        pb = self.problem
        geo = check_geometry(pb.model, pb.path, pb.limits)
        self.prepare()
        reasons = geo + static_words(pb.model, pb.path, pb.limits)
        if reasons or self._pass_only():
            return reasons
        return self._mvc_words()

    def _mvc_words(self) -> list[str]:
        pb = self.problem
        return mvc_words(pb.path, self.coef, self.sig_p, pb.limits, self.pts.at_stop)

    def needs_start(self) -> bool:
        """Whether the solves need a start from the initial timing (not least time through the pass;
        ``solve`` then takes a function that makes the start, called only if it falls back to IPOPT)."""
        return not self._pass_only()

    def _pass_only(self) -> bool:
        """Every solve of this problem goes through the pass: least time (no IPOPT start to protect)."""
        return self.problem.objective.kind == "min_time" and path_pass.applies(self.pass_grid(), "min_time", self.tr)

    def precheck_stats(self) -> dict:
        return {"grid_points": self.tr.grid_points}

    def base_schedule(self) -> PathSchedule:
        return base_schedule(self.path)

    def initial(self, duration: float) -> tuple[PathSchedule, Any]:
        self.prepare()
        sched = self.base_schedule().scaled(duration)
        self.bs = 1.0 / sched.duration**2
        return sched, (sched.b_of_sigma(self.grid.sigma), None)

    def extra(self) -> dict:
        return {"grid_points": self.grid.n}

    def solve(
        self, kind: str, dur: tuple[float, float] | None, start: Any, progress: Progress | None, phase: str
    ) -> Solution:
        """Solve the NLP of ``kind`` from a start ``(b, x)``: without IPOPT where ``path_pass`` is exact."""
        self.prepare()
        pg = self.pass_grid()
        if path_pass.applies(pg, kind, self.tr):
            sol = (
                path_pass.min_time(pg, phase, progress) if kind == "min_time"
                else path_pass.min_peak(pg, dur, start[0], phase, progress)
            )  # fmt: skip
            if sol is not None:
                if not sol.success and self._pass_only():
                    # No timing: where no (a, b) meets the limits at all says more than the empty set does.
                    words = self._mvc_words()
                    sol = dataclasses.replace(sol, words=words) if words else sol
                return sol
        if callable(start):  # the driver's deferred start (see ``needs_start``): the pass fell back to IPOPT
            start = start()
        b0, x_start, *warm = start
        if self._screens(kind):
            return self._solve_screened(kind, dur, b0, x_start, warm[0] if warm else None, progress, phase)
        pn = path_nlp(self.grid, kind, self.flags, dur is not None, self.tr.ipopt_options())
        return self._solve_nlp(pn, kind, dur, self._x_start(pn, b0, x_start), progress, phase, False)

    def _x_start(self, pn: PathNLP, b0: np.ndarray, x_start: np.ndarray | None) -> np.ndarray:
        peak0 = float(np.max(np.abs(self.coef["g"]))) * 1.5 + 1e-3
        return self.x0(pn, b0, peak0) if x_start is None or x_start.size != pn.nlp.nx else x_start

    def _solve_nlp(self, pn: PathNLP, kind: str, dur, x0: np.ndarray, progress: Progress | None, phase: str,
                   screened: bool, iter0: int = 0, lam: tuple | None = None) -> Solution:  # fmt: skip
        """One IPOPT solve from x0 (and multipliers ``lam`` = (lam_g, lam_x) of its rows, for a warm start)."""
        lbg, ubg = self.bounds(pn, dur)
        lbx, ubx = self.xbounds(pn, screened)
        kw = {} if lam is None else {"lam_g0": lam[0], "lam_x0": lam[1]}
        out = pn.nlp.solve(np.clip(x0, lbx, ubx), self.params(pn), lbx, ubx, lbg, ubg, progress=progress, phase=phase,
                           iter0=iter0, **kw)  # fmt: skip
        return Solution(out, lbg, ubg, pn.nlp, self._schedule(out.x, pn, dur), kind, pn.nlp.build_s)

    # ------------------------------------------------------------ screening
    def _screens(self, kind: str) -> bool:
        """Whether the NLPs of this grid are screened (see ``SCREEN_ROWS``)."""
        if kind == "min_peak_torque" or not self.tr.screen:
            return False
        kinds = self.flags | {"torque"}  # the torque rows are always there
        n_limit = sum(3 * row_points(self.grid, self.pts, f).size for f in SCREENED if FAMILY_KIND[f] in kinds)
        return n_limit > SCREEN_ROWS

    @staticmethod
    def _ratios(rv: RowValues, g: np.ndarray, lbg: np.ndarray, ubg: np.ndarray) -> dict:
        """family -> (points, 3) value of every limit row (``g``) over the bound it is nearer to."""
        out = {}
        for fam in SCREENED:
            if fam not in rv.rows:
                continue
            s = rv.rows.slice(fam)
            lo, hi, v = lbg[s], ubg[s], g[s]
            with np.errstate(divide="ignore", invalid="ignore"):
                r = np.fmax(np.where(np.isfinite(hi) & (hi > 0), v / hi, np.nan),
                            np.where(np.isfinite(lo) & (lo < 0), v / lo, np.nan))  # fmt: skip
            out[fam] = np.nan_to_num(r, nan=-np.inf).reshape((-1, 3), order="F")
        return out

    @staticmethod
    def _grow(mask: np.ndarray) -> np.ndarray:
        """A mask with the SCREEN_GROW points either side of each marked one (same crank) marked too."""
        out = mask.copy()
        for k in range(1, SCREEN_GROW + 1):
            out[k:] |= mask[:-k]
            out[:-k] |= mask[k:]
        return out

    def _initial_keep(self, ratios: dict) -> dict[str, np.ndarray]:
        keep = {}
        for fam, r in ratios.items():
            k = r >= SCREEN_START
            if fam in ("torque", "speed", "accel"):  # every point keeps a bound on a and b
                k[np.arange(len(r)), np.argmax(r, axis=1)] = True
            keep[fam] = self._grow(k)
        return keep

    def _solve_screened(self, kind: str, dur, b0: np.ndarray, x_start: np.ndarray | None, warm: tuple | None,
                        progress: Progress | None, phase: str) -> Solution:  # fmt: skip
        """Solve on screened NLPs until no row left out is at or over its bound (see ``SCREEN_ROWS``);
        the whole NLP if that takes more than ``SCREEN_ROUNDS`` rounds or a screened solve fails.

        ``warm``: multipliers (lam_g of every row of the structure, lam_x) to start from, with ``x_start``.
        """
        rv = row_values(self.grid, kind, self.flags, dur is not None)
        lbg_all, ubg_all = self._row_bounds(rv.rows, dur)
        p = self.params(rv.layout)
        x = self._x_start(rv.layout, b0, x_start)
        if self.keep is None:
            self.keep = self._initial_keep(self._ratios(rv, np.asarray(rv.fn(x, p)).ravel(), lbg_all, ubg_all))
        iters, secs, pn = 0, 0.0, None
        for rnd in range(SCREEN_ROUNDS):
            ipopt = self.tr.ipopt_options() if warm is None else {**self.tr.ipopt_options(), **WARM_START}
            pn = path_nlp(self.grid, kind, self.flags, dur is not None, ipopt, keep=self.keep, base=pn)
            index = pn.index_in(rv.rows)
            lam = None if warm is None else (warm[0][index], warm[1])
            sol = self._solve_nlp(pn, kind, dur, x, progress, phase, True, iter0=iters, lam=lam)
            iters, secs = iters + sol.iterations, secs + sol.outcome.solve_s
            if not sol.success or not np.all(np.isfinite(sol.x)):
                break
            g_all = np.asarray(rv.fn(sol.x, p)).ravel()
            ratios = self._ratios(rv, g_all, lbg_all, ubg_all)
            over = False
            for fam, r in ratios.items():
                left = ~self.keep[fam]
                over |= bool(np.any(left & (r > 1 + 1e-6)))
                self.keep[fam] = self.keep[fam] | self._grow(left & (r >= SCREEN_NEAR))
            if not over:
                return self._whole(sol, rv, index, g_all, lbg_all, ubg_all, iters, secs, rnd + 1)
            lam_all = np.zeros(rv.rows.n)
            lam_all[index] = sol.outcome.lam_g
            x, warm = sol.x, (lam_all, sol.outcome.lam_x)
        pn = path_nlp(self.grid, kind, self.flags, dur is not None, self.tr.ipopt_options())
        sol = self._solve_nlp(pn, kind, dur, self._x_start(pn, b0, x_start), progress, phase, False, iter0=iters)
        return self._whole(sol, rv, None, sol.g, sol.lbg, sol.ubg, iters + sol.iterations,
                           secs + sol.outcome.solve_s, -1)  # fmt: skip

    def _whole(self, sol: Solution, rv: RowValues, index: np.ndarray | None, g_all: np.ndarray, lbg: np.ndarray,
               ubg: np.ndarray, iters: int, secs: float, rounds: int) -> Solution:  # fmt: skip
        """A screened solution as the whole structure's: every row's value and bounds, the multipliers
        of the rows left out 0 (off their bounds), the iterations and time of every round."""
        lam = sol.outcome.lam_g
        if index is not None:
            lam = np.zeros(rv.rows.n)
            lam[index] = sol.outcome.lam_g
        self.rounds.append(rounds)
        st = {**sol.outcome.stats, "t_wall_total": secs, "screen_rounds": rounds, "rows_solved": int(sol.lbg.size)}
        out = dataclasses.replace(sol.outcome, g=g_all, lam_g=lam, iterations=iters, solve_s=secs, stats=st)
        return dataclasses.replace(sol, outcome=out, lbg=lbg, ubg=ubg, nlp=RowTable(rv.rows, sol.build_s))

    def _schedule(self, x: np.ndarray, pn: PathNLP, dur: tuple[float, float] | None) -> GridSchedule | None:
        if not np.all(np.isfinite(x)):
            return None
        n, ilin, bs = self.grid.n, pn.ilin, self.bs
        try:
            aL, aR = np.zeros(n), np.zeros(n)  # derived from b except on linear-a intervals
            aL[ilin] = x[n + 1 : n + 1 + len(ilin)] * bs
            aR[ilin] = x[n + 1 + len(ilin) : n + 1 + 2 * len(ilin)] * bs
            sched = GridSchedule(self.path, self.grid, x[: n + 1] * bs, aL, aR)
            if not (math.isfinite(sched.duration) and sched.duration > 0):
                return None
            if dur is not None and dur[0] == dur[1]:
                # A fixed duration, exactly: stretch by the ~1e-9 the solver leaves (b and a
                # scale with the square of the stretch; the limits move by as little).
                k = (sched.duration / dur[0]) ** 2
                sched = GridSchedule(self.path, self.grid, x[: n + 1] * bs * k, aL * k, aR * k)
            return sched
        except (ValueError, FloatingPointError):
            return None

    def restart(self, sol: Solution) -> Any:
        if sol.solver != "IPOPT":
            return sol.schedule.b, None
        return sol.schedule.b, sol.x, (sol.outcome.lam_g, sol.outcome.lam_x)  # multipliers: screened NLPs use them

    def stretched(self, sol: Solution, duration: float) -> Any | None:
        return sol.schedule.b * (sol.schedule.duration / duration) ** 2, None

    def result_stats(self, sol: Solution) -> dict:
        """The rows the last IPOPT solve held; screened, the rounds of every solve (-1: the whole NLP)."""
        out = {"rows_solved": int(sol.outcome.stats.get("rows_solved", sol.lbg.size))} if sol.solver == "IPOPT" else {}
        if self.rounds:
            out["screen_rounds"] = list(self.rounds)
        return out

    # ------------------------------------------------------------ words
    def describe_row(self, info: RowInfo, sol: Solution) -> str:
        if info.family in FAMILY_WORDS and info.point is not None:
            return f"{FAMILY_WORDS[info.family]} of crank {info.crank} {self.path.where(float(self.sig_p[info.point]))}"
        if info.family == "duration":
            return "duration"
        return "path-parameter dynamics (b = sigma_dot^2 >= 0)"

    def place(self, family: str, points: np.ndarray, sol: Solution) -> str:
        return " " + self._spans(points, sol.schedule)

    def point_words(self, p: int, sched: GridSchedule | None) -> str:
        """Where point p is on the path, and when."""
        where = self.path.where(float(self.sig_p[p]))
        if sched is not None:
            return f"{where}, t = {self.point_time(sched, p):.4g} s"
        return where

    def point_time(self, sched: GridSchedule, p: int) -> float:
        """The time of constraint point p under a solved timing (s)."""
        i, th = int(self.pts.ip[p]), float(self.pts.theta[p])
        if th == 0:
            return float(sched.t_nodes[i])
        if th == 1:
            return float(sched.t_nodes[i + 1])
        if self.grid.types[i] == LINEAR:
            return float(sched.t_nodes[i] + sched.partial_time(np.array([i]), np.array([th]))[0])
        # Special intervals: invert their closed forms through a dense look-up.
        tt = np.linspace(sched.t_nodes[i], sched.t_nodes[i + 1], 401)
        sig = sched.state(tt)[0]
        return float(np.interp(self.sig_p[p], sig, tt))

    def _spans(self, idx: np.ndarray, sched: GridSchedule) -> str:
        """Active points as time spans; points up to 3 intervals apart belong to one span."""
        idx = np.sort(idx)
        ip = self.pts.ip[idx]
        runs = np.split(idx, np.flatnonzero(np.diff(ip) > 3) + 1)
        if len(runs) == 1 and ip[-1] - ip[0] <= 1:
            return self.point_words(int(runs[0][0]), sched)
        parts = []
        for r in runs[:4]:
            t0, t1 = self.point_time(sched, int(r[0])), self.point_time(sched, int(r[-1]))
            parts.append(f"{t0:.3g} s" if t1 - t0 < 1e-3 * sched.duration else f"{t0:.3g}-{t1:.3g} s")
        more = f" and {len(runs) - 4} more" if len(runs) > 4 else ""
        return "at the limit for t = " + ", ".join(parts) + more
