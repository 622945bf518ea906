"""The path method: retime a fixed path alpha(sigma) in the (a, b) form (``path_nlp``; min_time and
min_peak_torque without IPOPT where ``path_pass`` is exact).

Where a limit is exceeded between grid points on the dense check, the driver tightens it
on the grid and solves again from the previous solution (``restart``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from capaman_opt.nlp import RowInfo
from capaman_opt.timing import path_pass
from capaman_opt.timing.coefficients import path_coefficients
from capaman_opt.timing.constraints import (
    FAMILY_WORDS,
    LIMIT_KEYS,
    PEAK_FAMILIES,
    fill_bounds,
    limit_flags,
    row_bounds,
)  # fmt: skip
from capaman_opt.timing.method import Solution
from capaman_opt.timing.path_nlp import PARAM_KEYS, PathNLP, constraint_points, energy_points, path_nlp
from capaman_opt.timing.paths import CrankPath, LinearPath, MotionPath
from capaman_opt.timing.problem import Progress, TimingProblem, Transcription
from capaman_opt.timing.schedules import LINEAR, BlendSchedule, GridSchedule, LinearSchedule, PathSchedule, make_grid
from capaman_opt.timing.verify import check_geometry, mvc_words, static_words

PATH_TIGHTEN = ("torque", "speed", "accel", "torque_speed", "jerk", "torque_rate")  # limits that timing moves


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
        b = row_bounds(self.limits, self.tight, dur)
        if "speed" in b:
            b["speed"] = (-np.inf, b["speed"][1] ** 2)
        return fill_bounds(pn.nlp.rows, pn.nlp.ng, b)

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

    def xbounds(self, pn: PathNLP) -> tuple[np.ndarray, np.ndarray]:
        """lbx, ubx: ``node_bounds`` on b (scaled), peaks >= 0."""
        n, nx = self.grid.n, pn.nlp.nx
        lbx, ubx = np.full(nx, -np.inf), np.full(nx, np.inf)
        lb, ub = self.node_bounds()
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
        """Geometry and static torque; then points where no (a, b) meets the limits."""
        pb = self.problem
        geo = check_geometry(pb.model, pb.path, pb.limits)
        self.prepare()
        reasons = geo + static_words(pb.model, pb.path, pb.limits)
        return reasons or mvc_words(pb.path, self.coef, self.sig_p, pb.limits, self.pts.at_stop)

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
        if path_pass.applies(self, kind):
            sol = (
                path_pass.min_time(self, phase, progress) if kind == "min_time"
                else path_pass.min_peak(self, dur, start[0], phase, progress)
            )  # fmt: skip
            if sol is not None:
                return sol
        pn = path_nlp(self.grid, kind, self.flags, dur is not None, self.tr.ipopt_options())
        lbg, ubg = self.bounds(pn, dur)
        lbx, ubx = self.xbounds(pn)
        b0, x_start = start
        peak0 = float(np.max(np.abs(self.coef["g"]))) * 1.5 + 1e-3
        x0 = self.x0(pn, b0, peak0) if x_start is None or x_start.size != pn.nlp.nx else x_start
        out = pn.nlp.solve(np.clip(x0, lbx, ubx), self.params(pn), lbx, ubx, lbg, ubg, progress=progress, phase=phase)
        return Solution(out, lbg, ubg, pn.nlp, self._schedule(out.x, pn, dur), kind, pn.nlp.build_s)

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
        return sol.schedule.b, (sol.x if sol.solver == "IPOPT" else None)

    def stretched(self, sol: Solution, duration: float) -> Any | None:
        return sol.schedule.b * (sol.schedule.duration / duration) ** 2, None

    def result_stats(self, sol: Solution) -> dict:
        return {}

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
