"""Excitation motions for identification: a periodic crank motion whose regressor is well conditioned.

Each crank follows a finite Fourier series (Swevers, Ganseman, Tukel, De Schutter, Van Brussel 1997):

    alpha_k(t) = q0_k + sum_l a_kl / (w_f l) sin(w_f l t) - b_kl / (w_f l) cos(w_f l t),   w_f = 2 pi / T

so alpha_dot_k = sum_l a_kl cos(w_f l t) + b_kl sin(w_f l t). The motion starts (and, being periodic,
ends) at rest: sum_l a_kl = 0 and sum_l l b_kl = 0. IPOPT (through CasADi) chooses q0, a and b to
maximise log det of the identification regressor's information matrix with its columns scaled to
unit norm (a correlation matrix: log det 0 exactly when the columns are orthogonal, i.e. condition
number 1), under the crank range, speed, torque (the problem's model), stroke, cone and DK-margin
limits on the NLP grid. The answer is then checked on a dense grid against every limit (the force-
system condition too) and its condition number computed there, as ``identify`` computes it.
Several deterministic starts; the best that keeps every limit is kept.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from capaman_opt.errors import InfeasibleError
from capaman_opt.limits import LimitCheck, Limits, check, limits_report
from capaman_opt.model.model import Evaluation, Model
from capaman_opt.motion import Trajectory
from capaman_opt.playback.identify import N_PARAMS, Regressor, scaled_condition

LIMIT_MARGIN = 0.03  # the NLP keeps 3 % inside each bound: its grid is coarser than the dense check


@dataclass(frozen=True)
class ExcitationSpec:
    """What to optimise (the ``[excitation]`` table), SI.

    Attributes
    ----------
    period_s : T, the period of the motion (s).
    harmonics : L, harmonics per crank.
    periods : periods in the exported table.
    grid_points : samples per period on which the NLP evaluates regressor and limits.
    starts : deterministic starting points tried.
    max_iter : IPOPT iterations per start.
    seed : seed of the starting points.
    """

    period_s: float = 5.0
    harmonics: int = 4
    periods: int = 1
    grid_points: int = 60
    starts: int = 3
    max_iter: int = 60
    seed: int = 0


@dataclass
class Fourier:
    """A Fourier crank motion: q0 (3,), a, b (3, L) in rad/s, period (s)."""

    q0: np.ndarray
    a: np.ndarray
    b: np.ndarray
    period: float

    def sample(self, t: np.ndarray) -> Trajectory:
        """The motion at times t (s): angles, rates, accelerations and jerk (rad, s)."""
        wl = 2 * math.pi / self.period * np.arange(1, self.a.shape[1] + 1)
        s, c = np.sin(np.outer(t, wl)), np.cos(np.outer(t, wl))
        alpha = self.q0 + s @ (self.a / wl).T - c @ (self.b / wl).T
        ad = c @ self.a.T + s @ self.b.T
        add = -s @ (self.a * wl).T + c @ (self.b * wl).T
        addd = -c @ (self.a * wl**2).T - s @ (self.b * wl**2).T
        return Trajectory(np.asarray(t, float), alpha, ad, add, addd)

    def to_dict(self) -> dict:
        """JSON-friendly: the coefficients in the series' own units, and q0 in degrees."""
        return {"period_s": self.period, "q0_deg": np.degrees(self.q0).tolist(), "a_radps": self.a.tolist(),
                "b_radps": self.b.tolist(), "harmonics": int(self.a.shape[1])}  # fmt: skip


@dataclass
class ExcitationResult:
    """The optimised motion and its figures.

    Attributes
    ----------
    motion : the Fourier motion.
    condition_number : of the identification regressor on the dense grid (columns scaled to unit norm).
    evaluation : the motion over ``periods`` periods on the dense grid.
    checks : every limit on the dense grid.
    starts : per start: IPOPT status, condition number, whether it kept every limit.
    stats : wall times.
    """

    motion: Fourier
    condition_number: float
    evaluation: Evaluation
    checks: list[LimitCheck]
    starts: list[dict]
    stats: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """True when every limit holds on the dense grid."""
        return all(c.ok for c in self.checks)

    def to_dict(self, spec: ExcitationSpec, rate_hz: float, problem: dict | None = None) -> dict:
        """The record of crank_table.json (versions added by the writer): the objective, the motion, the
        limits on the dense grid, the starts, the settings and the table's entry."""
        n = self.evaluation.traj.n
        return {
            "objective": {"kind": "excitation", "value": self.condition_number, "unit": "",
                          "meaning": "condition number of the identification regressor on the table's samples, "
                          "columns scaled to unit Euclidean norm (capaman-opt identify's)",
                          "nlp": "max log det of the column-scaled information matrix (IPOPT)"},
            "motion": self.motion.to_dict() | {"law": "finite Fourier series per crank (Swevers et al. 1997), "
                                               "starts and ends at rest", "periods": spec.periods},
            "optimal": True, "duration_s": self.evaluation.traj.duration,
            "limits": limits_report(self.checks), "within_limits": self.ok,
            "starts": self.starts, "stats": self.stats, "settings": spec.__dict__,
            "crank_table": {"file": "crank_table.csv", "rate_hz": rate_hz, "rows": n}, "problem": problem,
        }  # fmt: skip


def _basis(spec: ExcitationSpec, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(M, 1 + 2L) matrices E0, E1, E2 with alpha_k = E0 c_k (rates E1, accelerations E2), c_k = (q0, a, b)."""
    wl = 2 * math.pi / spec.period_s * np.arange(1, spec.harmonics + 1)
    s, c = np.sin(np.outer(t, wl)), np.cos(np.outer(t, wl))
    one, zero = np.ones((t.size, 1)), np.zeros((t.size, 1))
    return (np.hstack([one, s / wl, -c / wl]), np.hstack([zero, c, s]), np.hstack([zero, -s * wl, c * wl]))


class ExcitationNLP:
    """The NLP of one problem: built once, solved from each start.

    Parameters
    ----------
    model : the problem's model (its torque is the torque limit's).
    limits : the limits (SI).
    spec : the excitation settings.
    reg : the identification regressor of the model's robot.
    """

    def __init__(self, model: Model, limits: Limits, spec: ExcitationSpec, reg: Regressor) -> None:
        self.spec, self.limits = spec, limits
        m, L = spec.grid_points, spec.harmonics
        nc = 1 + 2 * L
        self.t = np.arange(m) * spec.period_s / m
        e0, e1, e2 = (ca.DM(e) for e in _basis(spec, self.t))
        x = ca.MX.sym("c", 3 * nc)
        cm = ca.reshape(x, nc, 3)  # column k: (q0_k, a_k1..a_kL, b_k1..b_kL)
        q, qd, qdd = (ca.transpose(e @ cm) for e in (e0, e1, e2))  # (3, M)
        yv = reg.fun.map(m)(q, qd, qdd)[0]  # (3 N_PARAMS, M): each column a 3 x N_PARAMS block, column-major
        info = sum(yv[r : 3 * N_PARAMS : 3, :] @ ca.transpose(yv[r : 3 * N_PARAMS : 3, :]) for r in range(3))
        # log det of the information matrix with unit-norm columns (<= 0; 0 for orthogonal columns)
        logdet = ca.log(ca.det(info)) - ca.sum1(ca.log(ca.diag(info)))
        g, lo, hi = [], [], []

        def bound(expr: ca.MX, low: float | None, high: float | None) -> None:
            if low is None and high is None:
                return
            n = expr.numel()
            g.append(ca.vec(expr))
            lo.append(np.full(n, -np.inf if low is None else low))
            hi.append(np.full(n, np.inf if high is None else high))

        mg = 1 - LIMIT_MARGIN
        lim = limits
        if lim.alpha_min is not None or lim.alpha_max is not None:
            span = (lim.alpha_max or 0) - (lim.alpha_min or 0) if lim.alpha_min is not None and lim.alpha_max \
                is not None else 0.0  # fmt: skip
            pad = LIMIT_MARGIN * span / 2
            bound(q, None if lim.alpha_min is None else lim.alpha_min + pad,
                  None if lim.alpha_max is None else lim.alpha_max - pad)  # fmt: skip
        if lim.speed is not None:
            bound(qd, -mg * lim.speed, mg * lim.speed)
        if lim.accel is not None:
            bound(qdd, -mg * lim.accel, mg * lim.accel)
        if lim.torque is not None:
            bound(model.tau_fun.map(m)(q, qd, qdd), -mg * lim.torque, mg * lim.torque)
        _pose, s, _h, rot, margin = model.dk.map(m)(q)
        if lim.stroke is not None:
            bound(s, -mg * lim.stroke, mg * lim.stroke)
        if lim.cone is not None:
            bound(rot[8, :], math.cos(mg * lim.cone), None)  # R_zz = cos(cone angle)
        bound(margin, (lim.dk_margin or 0.0) / mg, None)
        # start (and end) at rest: alpha_dot(0) = sum_l a_kl = 0, alpha_ddot(0) = w_f sum_l l b_kl = 0
        bound(ca.transpose(e1[0, :] @ cm), 0.0, 0.0)
        bound(ca.transpose(e2[0, :] @ cm), 0.0, 0.0)
        self.lbg, self.ubg = np.concatenate(lo), np.concatenate(hi)
        opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.max_iter": spec.max_iter,
                "ipopt.hessian_approximation": "limited-memory", "ipopt.tol": 1e-6}  # fmt: skip
        self.solver = ca.nlpsol("excitation", "ipopt", {"x": x, "f": -logdet, "g": ca.vertcat(*g)}, opts)
        self.nc = nc

    def start(self, i: int) -> np.ndarray:
        """The i-th deterministic starting point: small random coefficients about the range's lower third."""
        lim, L = self.limits, self.spec.harmonics
        lo = lim.alpha_min if lim.alpha_min is not None else math.radians(45)
        hi = lim.alpha_max if lim.alpha_max is not None else math.radians(135)
        rng = np.random.default_rng(self.spec.seed + i)
        wl = 2 * math.pi / self.spec.period_s * np.arange(1, L + 1)
        amp = 0.08 * (hi - lo) * wl / np.sqrt(L)  # each harmonic's angle amplitude about 8 % of the range
        cols = []
        for _k in range(3):
            a = rng.uniform(-1, 1, L) * amp
            b = rng.uniform(-1, 1, L) * amp
            a -= a.mean()  # sum a = 0
            b -= (np.arange(1, L + 1) @ b) / (np.arange(1, L + 1) @ np.arange(1, L + 1)) * np.arange(1, L + 1)
            cols.append(np.concatenate([[lo + (hi - lo) * rng.uniform(0.2, 0.35)], a, b]))
        return np.concatenate(cols)

    def solve(self, x0: np.ndarray) -> tuple[Fourier, str]:
        """IPOPT from x0; the motion and IPOPT's status."""
        res = self.solver(x0=x0, lbg=self.lbg, ubg=self.ubg)
        c = np.asarray(res["x"]).reshape(3, self.nc)
        L = self.spec.harmonics
        return Fourier(c[:, 0], c[:, 1 : 1 + L], c[:, 1 + L :], self.spec.period_s), \
            str(self.solver.stats()["return_status"])  # fmt: skip


def dense_check(motion: Fourier, model: Model, limits: Limits, reg: Regressor, periods: int,
                rate_hz: float) -> tuple[float, Evaluation, list[LimitCheck]]:  # fmt: skip
    """Condition number (columns scaled), evaluation and limit checks of ``periods`` periods at ``rate_hz``."""
    n = int(round(periods * motion.period * rate_hz)) + 1
    tr = motion.sample(np.linspace(0.0, periods * motion.period, n))
    ev = model.evaluate(tr)
    w, _ = reg.stacked(tr.alpha, tr.alpha_dot, tr.alpha_ddot)
    return scaled_condition(w), ev, check(ev, limits)


def optimise_excitation(model: Model, limits: Limits, spec: ExcitationSpec, rate_hz: float = 1000.0,
                        reg: Regressor | None = None) -> ExcitationResult:  # fmt: skip
    """The best excitation motion over ``spec.starts`` starts (least condition number keeping every limit).

    Parameters
    ----------
    model : the problem's model.
    limits : the limits (SI); the crank range should be set (default 45..135 deg otherwise).
    spec : the excitation settings.
    rate_hz : rate of the dense check and of the exported table.
    reg : the regressor (default: the model's robot, no load, default friction law).

    Returns
    -------
    ExcitationResult. Raises InfeasibleError when no start gives a motion within the limits.
    """
    t0 = time.perf_counter()
    reg = reg or Regressor(model.robot, model.load)
    nlp = ExcitationNLP(model, limits, spec, reg)
    t_built = time.perf_counter()
    best, starts = None, []
    for i in range(spec.starts):
        motion, status = nlp.solve(nlp.start(i))
        try:
            cond, ev, checks = dense_check(motion, model, limits, reg, spec.periods, rate_hz)
        except Exception as e:  # noqa: BLE001 - a start that leaves the reachable set is reported, not fatal
            starts.append({"start": i, "ipopt": status, "error": str(e).splitlines()[0]})
            continue
        ok = all(c.ok for c in checks)
        starts.append({"start": i, "ipopt": status, "condition_number": cond, "within_limits": ok})
        if ok and (best is None or cond < best.condition_number):
            best = ExcitationResult(motion, cond, ev, checks, starts)
    if best is None:
        raise InfeasibleError(f"no excitation motion within the limits from {spec.starts} starts: {starts}")
    best.stats = {"build_s": t_built - t0, "solve_s": time.perf_counter() - t_built, "nlp_grid_points":
                  spec.grid_points, "dense_samples": int(best.evaluation.traj.n)}  # fmt: skip
    return best
