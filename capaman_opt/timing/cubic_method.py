"""The cubic-times method: the paper's cubic law through waypoints, its segment durations
(shared by the cranks, or per crank) optimised (``cubic_nlp``).

A start of its NLP is the segment times: (M,) shared, or (M,) / (3 M,) per crank.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from capaman_opt.nlp import Progress, RowInfo
from capaman_opt.timing.constraints import FAMILY_WORDS, LIMIT_KEYS, fill_bounds, limit_flags, row_bounds
from capaman_opt.timing.cubic_nlp import NQ_ENERGY, cubic_samples, per_crank_nlp, shared_nlp
from capaman_opt.timing.method import Solution
from capaman_opt.timing.paths import LinearPath
from capaman_opt.timing.problem import CubicTimesProblem, Transcription
from capaman_opt.timing.schedules import LinearSchedule, PerCrankSchedule, Schedule, gauss01
from capaman_opt.timing.verify import check_geometry, static_words

CUBIC_TIGHTEN = ("torque", "speed", "accel", "torque_speed")


def snap_ties(times: np.ndarray, rel: float = 1e-7) -> np.ndarray:
    """Waypoint times (K, 3) with near-ties across cranks made exact ties and the end made common.

    The optimum often has two cranks reach waypoints together; the solver returns them a
    few nanoseconds apart, and that sliver would show as a torque blip in the dense check.
    """
    t = times.copy()
    t[-1] = np.mean(t[-1])
    tol = rel * max(float(t[-1, 0]), 1e-9)
    inner = t[1:-1].ravel()
    order = np.argsort(inner)
    vals = inner[order]
    groups = np.split(np.arange(len(vals)), np.flatnonzero(np.diff(vals) > tol) + 1) if len(vals) else []
    for grp in groups:
        inner[order[grp]] = vals[grp].mean()
    t[1:-1] = inner.reshape(t[1:-1].shape)
    return t


def event_order(T: np.ndarray) -> tuple:
    """Order of the cranks' events for segment durations T (M, 3): ((crank, j), ...) with j an interior
    waypoint index, or j + 0.5 for the midpoint of segment j.
    """
    M = T.shape[0]
    start = np.vstack([np.zeros((1, 3)), np.cumsum(T, axis=0)])
    ev = [(start[j, k], k, float(j)) for k in range(3) for j in range(1, M)]
    ev += [(start[j, k] + T[j, k] / 2, k, j + 0.5) for k in range(3) for j in range(M)]
    return tuple((k, j) for _, k, j in sorted(ev))


class CubicMethod:
    """One cubic-times problem: sample data computed once, NLPs from the bounded caches.

    Parameters
    ----------
    problem : the cubic-times problem.
    tr : the transcription (``samples_per_segment``).
    """

    binding_families = tuple(LIMIT_KEYS)
    too_short_words = "of the cubic law under these limits"
    initial_label = "the paper's cubic timing (equal segment times)"

    def __init__(self, problem: CubicTimesProblem, tr: Transcription) -> None:
        self.problem, self.tr = problem, tr
        self.w = np.asarray(problem.waypoints, float)
        self.M = len(self.w) - 1
        self.S = tr.samples_per_segment
        self.nT = self.M * (3 if problem.per_crank else 1)  # number of time variables
        self.line = LinearPath(self.w, where="[motion]")
        self.path = None if problem.per_crank else self.line  # per-crank times have no path in crank space
        self.flags = limit_flags(problem.limits)
        self.tight = dict.fromkeys(CUBIC_TIGHTEN, tr.tighten)
        if not problem.per_crank:
            # The samples include s = 0.5, where a segment's speed peaks.
            self.smp = cubic_samples(self.w, np.union1d(np.linspace(0.0, 1.0, self.S), [0.5]), problem.model)
            self.per_seg = len(self.smp["g"]) // self.M
            self.eq = cubic_samples(self.w, gauss01(NQ_ENERGY)[0], problem.model)

    def schedule(self, T: np.ndarray) -> Schedule:
        """The cubic law with segment times T ((M,) shared, (3 M,) per crank, crank-major)."""
        if self.problem.per_crank:
            times = np.vstack([np.zeros((1, 3)), np.cumsum(T.reshape(self.M, 3, order="F"), axis=0)])
            return PerCrankSchedule(self.w, snap_ties(times))
        return LinearSchedule(self.line, self.line.waypoint_sigma, np.concatenate([[0.0], np.cumsum(T)]))

    # ------------------------------------------------------------ the method protocol
    def reasons(self) -> list[str]:
        """Geometry (per crank: at the waypoints only, the rest is checked densely) and static torque."""
        pb = self.problem
        if pb.per_crank:  # the crank-space path depends on the times
            pb.model.require_reachable(self.w, [f"waypoint {i + 1}" for i in range(len(self.w))])
            geo = [s for s in check_geometry(pb.model, self.line, pb.limits) if "at waypoint" in s]
        else:
            geo = check_geometry(pb.model, self.line, pb.limits)
        return geo + static_words(pb.model, self.line, pb.limits)

    def precheck_stats(self) -> dict:
        return {}

    def base_schedule(self) -> Schedule:
        return self.schedule(np.full(self.nT, 1.0 / self.M))

    def initial(self, duration: float) -> tuple[Schedule, Any]:
        T0 = np.full(self.M, duration / self.M)
        return self.schedule(np.tile(T0, 3) if self.problem.per_crank else T0), T0

    def needs_start(self) -> bool:
        return True  # the segment times' NLP starts from the paper's timing

    def extra(self) -> dict:
        return {"segments": self.M, "per_crank": self.problem.per_crank, "samples_per_segment": self.S}

    def solve(
        self, kind: str, dur: tuple[float, float] | None, start: Any, progress: Progress | None, phase: str
    ) -> Solution:
        """Solve for segment times from a start; per crank, over orders of the cranks' events."""
        if not self.problem.per_crank:
            return self._solve_once(kind, dur, start, None, progress, phase)
        T = np.asarray(start, float).ravel()
        T = np.tile(T, 3) if T.size == self.M else T
        order = event_order(T.reshape(self.M, 3, order="F"))
        best, seen = None, {order}
        for _ in range(2 * len(order) + 1):
            sol = self._solve_once(kind, dur, T, order, progress, phase)
            if sol.success and (best is None or sol.f < best.f - 1e-12 * max(1.0, abs(best.f))):
                best = sol
            new = self._swap(sol, order) if sol.success and "order" in sol.nlp.rows else None
            if new is None or new in seen:  # no event pushes, or ties pushing both ways: the tie is optimal
                break
            order, T = new, sol.x[: self.nT]
            seen.add(order)
        return best if best is not None else sol

    def _swap(self, sol: Solution, order: tuple) -> tuple | None:
        """The order with the first two events pressed together by an active order row swapped
        (a negative multiplier: the row pushes back), or None."""
        s = sol.nlp.rows.slice("order")
        lam, gap = sol.outcome.lam_g[s], sol.g[s]
        push = np.flatnonzero((gap <= 1e-7 * max(sol.x[: self.M].sum(), 1e-9)) & (lam < -1e-9))
        if push.size == 0:
            return None
        new = list(order)
        i = int(push[0])
        new[i], new[i + 1] = new[i + 1], new[i]
        return tuple(new)

    def _nlp_and_params(self, kind: str, dur, order) -> tuple[Any, np.ndarray]:
        pb, lim, ob = self.problem, self.problem.limits, self.problem.objective
        ipopt = self.tr.ipopt_options()
        ratio = lim.stall_torque / lim.no_load_speed if lim.stall_torque is not None else 1.0
        if pb.per_crank:
            S = max(5, self.S // 2) | 1  # per sub-interval: there are about 6 of them per segment
            solver = per_crank_nlp(pb.model, self.M + 1, order, S, kind, self.flags, dur is not None, ipopt)
            return solver, np.concatenate([self.w.ravel(order="F"), [ratio, ob.weight_time, ob.weight_torque]])
        solver = shared_nlp(self.M, self.per_seg, kind, self.flags, dur is not None, ipopt)
        p = [[ratio]] + [self.smp[k].ravel(order="F") for k in ("g", "d", "v", "a")]
        if kind in ("min_torque_squared", "weighted"):
            p += [self.eq["g"].ravel(order="F"), self.eq["d"].ravel(order="F"), [ob.weight_time, ob.weight_torque]]
        return solver, np.concatenate([np.asarray(x, float).ravel() for x in p])

    def _xbounds(self, nx: int) -> tuple[np.ndarray, np.ndarray]:
        """Segment times >= 1 ms (or within segment_bounds_s), the peak >= 0."""
        nT, pb = self.nT, self.problem
        lbx, ubx = np.full(nx, 1e-3), np.full(nx, np.inf)
        if pb.segment_bounds is not None:
            b = np.asarray(pb.segment_bounds, float)
            reps = 3 if pb.per_crank else 1
            lbx[:nT], ubx[:nT] = np.tile(b[:, 0], reps), np.tile(b[:, 1], reps)
        if nx > nT:
            lbx[nT:], ubx[nT:] = 0.0, np.inf
        return lbx, ubx

    def _solve_once(self, kind: str, dur, T0: np.ndarray, order, progress: Progress | None, phase: str) -> Solution:
        solver, p = self._nlp_and_params(kind, dur, order)
        lbg, ubg = fill_bounds(solver.rows, solver.ng, row_bounds(self.problem.limits, self.tight, dur))
        lbx, ubx = self._xbounds(solver.nx)
        x0 = np.full(solver.nx, 1.5 * self._static_peak() + 1e-3)  # the peak variable, if any, after the times
        x0[: self.nT] = np.tile(T0, self.nT // len(T0))
        out = solver.solve(np.clip(x0, lbx, ubx), p, lbx, ubx, lbg, ubg, progress=progress, phase=phase)
        T = out.x[: self.nT]
        if dur is not None and dur[0] == dur[1] and np.all(np.isfinite(T)):  # a fixed duration, exactly
            T = T * (dur[0] / (T[: self.M].sum()))
        sched = self.schedule(T) if np.all(np.isfinite(T)) and np.all(T > 0) else None
        return Solution(out, lbg, ubg, solver, sched, kind, solver.build_s)

    def _static_peak(self) -> float:
        z = np.zeros_like(self.w)
        return float(np.max(np.abs(self.problem.model.torques(self.w, z, z))))

    def restart(self, sol: Solution) -> Any:
        return sol.x[: self.nT]

    def stretched(self, sol: Solution, duration: float) -> Any | None:
        return None  # the main solve starts from the equal times already

    def result_stats(self, sol: Solution) -> dict:
        times = sol.x[: self.nT]
        return {"segment_times_s": times.reshape(self.M, 3, order="F").tolist() if self.problem.per_crank
                else times.tolist()}  # fmt: skip

    # ------------------------------------------------------------ words
    def describe_row(self, info: RowInfo, sol: Solution) -> str:
        if info.family not in FAMILY_WORDS:
            return info.family
        if self.problem.per_crank:
            where = f"at sample {info.point + 1} of {sol.nlp.rows.size(info.family) // 3}"
        else:
            where = f"in segment {info.point // self.per_seg + 1}"
        return f"{FAMILY_WORDS[info.family]} of crank {info.crank} {where}"

    def place(self, family: str, points: np.ndarray, sol: Solution) -> str:
        if self.problem.per_crank:
            return ""
        segs = sorted({int(q) // self.per_seg + 1 for q in points})
        return f" in segment{'s' if len(segs) > 1 else ''} {', '.join(map(str, segs))}"
