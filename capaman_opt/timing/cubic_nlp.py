"""The NLPs of the cubic-times method: the paper's cubic law through waypoints with the
segment durations as variables, shared by the cranks or per crank.

Shared times: at fixed fractions s of segment j the law gives tau = g + d / T_j^2, speed
v / T_j and acceleration a / T_j^2, with g, d, v, a computed once from the model (the
samples' data are parameters). Per-crank times: between two consecutive events (waypoint
times and segment midpoints of any crank, in a given order) every crank is in a known
segment, so samples at fixed fractions of each sub-interval are smooth in the variables;
the order is kept by rows (gaps >= 0) and the driver's method swaps events that press on
each other.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import casadi as ca
import numpy as np

from capaman_opt import nlp
from capaman_opt.model.model import Model
from capaman_opt.timing.cache import CUBIC_NLPS, PER_CRANK_NLPS
from capaman_opt.timing.schedules import gauss01

CUBIC_FLAGS = frozenset({"speed", "accel", "torque_speed"})
NQ_ENERGY = 8  # Gauss points per segment for the torque-squared integral (shared times)


def _blend(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return 3 * s**2 - 2 * s**3, 6 * s - 6 * s**2, 6 - 12 * s


def cubic_samples(w: np.ndarray, s: np.ndarray, model: Model) -> dict:
    """Per segment j and fraction s: g, d (tau = g + d / T_j^2), speed and acceleration numerators (x T)."""
    M = len(w) - 1
    j = np.repeat(np.arange(M), len(s))
    ss = np.tile(s, M)
    f, f1, f2 = (x[:, None] for x in _blend(ss))
    dw = w[j + 1] - w[j]
    al = w[j] + dw * f
    z = np.zeros_like(al)
    g = model.torques(al, z, z)
    d = model.torques(al, dw * f1, dw * f2) - g
    return {"g": g, "d": d, "v": dw * f1, "a": dw * f2, "seg": j, "alpha": al}


def _limit_rows(rows: nlp.Rows, tau, speed, accel, flags: frozenset, ratio, peak) -> None:
    """Torque, speed, acceleration, motor-line and peak rows (each (samples, 3))."""
    rows.add("torque", tau)
    if "speed" in flags:
        rows.add("speed", speed)
    if "accel" in flags:
        rows.add("accel", accel)
    if "torque_speed" in flags:
        spd = ratio * ca.fabs(speed)
        rows.add("torque_speed_pos", tau + spd)
        rows.add("torque_speed_neg", -tau + spd)
    if peak is not None:
        rows.add("peak_pos", tau - peak)
        rows.add("peak_neg", -tau - peak)


def _objective(rows: nlp.Rows, kind: str, total, peak, energy: Callable[[], Any], wts, duration_row: bool):
    """The duration row (when the duration is bounded) and the objective of ``kind``:
    time, the peak, or the torque-squared integral ``energy()`` (alone or weighted with time)."""
    if duration_row:
        rows.add("duration", total)
    if kind == "min_time":
        return total
    if peak is not None:
        return peak
    E = energy()
    return E if kind == "min_torque_squared" else wts[0] * total + wts[1] * E


def _shared_energy(T: ca.SX, M: int) -> tuple[ca.SX, list]:
    """The torque-squared integral of shared times (Gauss rule per segment) and its parameters."""
    s, wq = gauss01(NQ_ENERGY)
    Gq, Dq = ca.SX.sym("Gq", M * NQ_ENERGY, 3), ca.SX.sym("Dq", M * NQ_ENERGY, 3)
    Tq = T[[int(j) for j in np.repeat(np.arange(M), NQ_ENERGY)], 0]  # a column even for one segment
    tq = Gq + Dq / ca.repmat(Tq, 1, 3) ** 2
    return ca.sum1(ca.DM(np.tile(wq, M)) * Tq * ca.sum2(tq**2)), [ca.vec(Gq), ca.vec(Dq)]


def _build_shared(M: int, S: int, kind: str, flags: frozenset, duration_row: bool, ipopt: dict) -> nlp.NLP:
    n = M * S
    T = ca.SX.sym("T", M)
    xs = [T]
    xP = None
    if kind == "min_peak_torque":
        xP = ca.SX.sym("peak")
        xs.append(xP)
    Ts = ca.repmat(T[[int(j) for j in np.repeat(np.arange(M), S)], 0], 1, 3)  # a column even for one segment
    par = {nm: ca.SX.sym(nm, n, 3) for nm in ("G", "D", "V", "A")}
    ratio = ca.SX.sym("ratio")
    plist = [ratio] + [ca.vec(par[nm]) for nm in ("G", "D", "V", "A")]
    rows = nlp.Rows()
    _limit_rows(rows, par["G"] + par["D"] / Ts**2, par["V"] / Ts, par["A"] / Ts**2, flags, ratio, xP)
    wts = ca.SX.sym("w", 2)

    def energy() -> ca.SX:
        E, pe = _shared_energy(T, M)
        plist.extend([*pe, wts])  # parameters only of the torque-squared objectives
        return E

    f = _objective(rows, kind, ca.sum1(T), xP, energy, wts, duration_row)
    return nlp.NLP("cubic_times", ca.vertcat(*xs), f, ca.vertcat(*plist), rows, ipopt)


def shared_nlp(M: int, S: int, kind: str, flags: frozenset, duration_row: bool, ipopt: dict) -> nlp.NLP:
    """Shared segment times (M segments, S samples each), built once (bounded cache).

    Variables: the M segment times, then the peak (min_peak_torque). Parameters: the
    motor-line ratio, the samples' g, d, v, a, then (torque-squared objectives) the Gauss
    points' g, d and the two weights.
    """
    flags = flags & CUBIC_FLAGS
    key = (M, S, kind, flags, duration_row, tuple(sorted(ipopt.items())))
    return CUBIC_NLPS.get(key, lambda: _build_shared(M, S, kind, flags, duration_row, ipopt))


class _PerCrankLaw:
    """The cubic law of each crank over the sub-intervals between events, symbolically."""

    def __init__(self, K: int, order: tuple) -> None:
        M = K - 1
        self.M, self.order = M, order
        self.T, self.W = ca.MX.sym("T", M, 3), ca.MX.sym("W", K, 3)
        T = self.T
        self.starts = [ca.vertcat(0, ca.cumsum(T[:, k])) for k in range(3)]  # waypoint times of each crank
        self.total = self.starts[0][M]
        # Events: interior waypoints (j integer) and segment midpoints (j + 0.5, where the speed peaks).
        st = self.starts
        self.events = [st[k][int(j)] if j == int(j) else st[k][int(j)] + T[int(j), k] / 2 for k, j in order]
        self.edges = [ca.MX(0)] + self.events + [self.total]

    def samples(self, fracs: list[np.ndarray]) -> tuple[list[dict], list]:
        """alpha, alpha_dot, alpha_ddot (3, n) at the fractions of every sub-interval, per set of
        fractions; and each sub-interval's length."""
        seg = [0, 0, 0]
        out: list[dict] = [{"A": [], "AD": [], "ADD": []} for _ in fracs]
        lengths = []
        for ell in range(len(self.edges) - 1):
            if ell > 0 and self.order[ell - 1][1] == int(self.order[ell - 1][1]):
                seg[self.order[ell - 1][0]] += 1
            e0, e1 = self.edges[ell], self.edges[ell + 1]
            lengths.append(e1 - e0)
            for frac, cols in zip(fracs, out, strict=True):
                for name, r in zip(("A", "AD", "ADD"), self._law(seg, e0 + (e1 - e0) * ca.DM(frac).T), strict=True):
                    cols[name].append(ca.vertcat(*r))
        return [{k: ca.horzcat(*v) for k, v in cols.items()} for cols in out], lengths

    def _law(self, seg: list[int], t: ca.MX) -> tuple[list, list, list]:
        rows_: tuple[list, list, list] = ([], [], [])
        T, W = self.T, self.W
        for k in range(3):
            j = seg[k]
            Tj = T[j, k]
            sk = (t - self.starts[k][j]) / Tj
            dw = W[j + 1, k] - W[j, k]
            rows_[0].append(W[j, k] + dw * (3 * sk**2 - 2 * sk**3))
            rows_[1].append(dw * (6 * sk - 6 * sk**2) / Tj)
            rows_[2].append(dw * (6 - 12 * sk) / Tj**2)
        return rows_


def _build_per_crank(model: Model, K: int, order: tuple, S: int, kind: str, flags: frozenset, duration_row: bool,
                     ipopt: dict) -> nlp.NLP:  # fmt: skip
    law = _PerCrankLaw(K, order)
    ratio, wts = ca.MX.sym("ratio"), ca.MX.sym("w", 2)
    xs = [ca.vec(law.T)]
    xP = None
    if kind == "min_peak_torque":
        xP = ca.MX.sym("peak")
        xs.append(xP)
    s_q, w_q = gauss01(6)
    (smp, qd), lengths = law.samples([np.linspace(0.0, 1.0, S), s_q])
    L = len(lengths)
    tau = model.tau_fun.map(L * S, "serial")(smp["A"], smp["AD"], smp["ADD"])  # (3, L S)
    rows = nlp.Rows()
    # Rows are (samples, 3), stored crank-major like every other family.
    _limit_rows(rows, tau.T, smp["AD"].T, smp["ADD"].T, flags, ratio, xP)
    T, total, events = law.T, law.total, law.events
    rows.add("sum", ca.vertcat(ca.sum1(T[:, 1]) - total, ca.sum1(T[:, 2]) - total))
    if len(events) > 1:
        rows.add("order", ca.vertcat(*[events[i + 1] - events[i] for i in range(len(events) - 1)]))

    def energy() -> ca.MX:
        tq = model.tau_fun.map(L * len(s_q), "serial")(qd["A"], qd["AD"], qd["ADD"])
        wq = ca.repmat(ca.DM(w_q).T, 1, L) * ca.horzcat(*[lengths[ell] for ell in range(L) for _ in s_q])
        return ca.sum2(wq * ca.sum1(tq**2))

    f = _objective(rows, kind, total, xP, energy, wts, duration_row)
    # Few variables, an expensive exact Hessian (second derivatives of the model at every sample):
    # a quasi-Newton Hessian is much cheaper here.
    ipopt = {**dict(ipopt), "hessian_approximation": "limited-memory"}
    p = ca.vertcat(ca.vec(law.W), ratio, wts)
    return nlp.NLP("cubic_times_per_crank", ca.vertcat(*xs), f, p, rows, ipopt)


def per_crank_nlp(
    model: Model, K: int, order: tuple, S: int, kind: str, flags: frozenset, duration_row: bool, ipopt: dict
) -> nlp.NLP:
    """Per-crank segment times for one order of the cranks' events, built once (bounded cache).

    Variables: the (K-1, 3) segment times (crank-major), then the peak. Parameters: the
    (K, 3) waypoints (crank-major), the motor-line ratio, the two weights.
    """
    flags = flags & CUBIC_FLAGS
    key = (model, K, order, S, kind, flags, duration_row, tuple(sorted(ipopt.items())))
    return PER_CRANK_NLPS.get(key, lambda: _build_per_crank(model, K, order, S, kind, flags, duration_row, ipopt))
