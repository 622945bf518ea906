"""The quake check: IK of every sample of a platform target, crank rates, inverse dynamics, every limit.

:func:`check` runs the IK of every sample (warm-started, compiled ``Model.inverse``
calls on chunks of 256 samples, each chunk starting from the last converged
solution; or, with ``reuse``, every sample from a converged IK of the same positions),
crank rates from the exact IK Jacobian (alpha_dot = J^-1 v,
alpha_ddot = J^-1 (a - Jdot alpha_dot), one Function compiled once per model),
inverse dynamics (``Model.evaluate``), every limit (``limits.check``) plus the IK's
own limits ("ik", "ik_cond"), the parasitic rotation, and verdict sentences with the
contiguous violation intervals in table and record time (``verdict``).

Reach failures are kinematic verdicts: a contiguous run of attempted samples where the
IK fails (residual above IK_RESIDUAL_MAX, condition above ``ik_cond_max``, or no valid
pose) is an unreachable span (``verdict.Span``), reported once, first, with how far the
target is from the nearest reachable position (:func:`_nearest_reach`) and on which axis.
Those samples are not evaluated: every limit (the dynamic ones above all, whose rates
grow without bound at the workspace's fold) is taken over the reachable samples only.

**The approach to a span.** Next to a span the target is reachable, but the IK amplifies its
rates without bound towards the fold. The *approach window* of a span is the contiguous run of
reachable samples next to it (before it: the approach; after it: the way back) on which the
IK condition number exceeds :data:`~capaman_opt.quake.defaults.APPROACH_COND_RATIO` times its
value at home (:func:`approach_windows`). The dynamic limits (``limits.DYNAMIC``) are taken over
the *demand* samples only (reachable, outside every approach window): that is the record's
demand, what ``limits.<kind>.peak``, the survey's columns and the motor sizing report; the
approach's own peaks are kept beside them (``QuakeCheck.approach_checks``). The kinematic
limits (crank range, stroke, cone, rotation, ...) stay over every reachable sample.

**RMS torque.** Per crank over the record's rows and over its D5-95 window (the Husid curve of
the target's acceleration, every mapped axis's energy summed: ``intensity.significant_window``),
each over the demand samples, by the trapezoid rule (``limits.trapezoid_weights``); the continuous
torque limit is checked on both windows.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from capaman_opt.errors import InputError
from capaman_opt.ground_motion.intensity import significant_window
from capaman_opt.limits import (
    DYNAMIC,
    WINDOWED,
    LimitCheck,
    Limits,
    Margin,
    evaluation_margins,
    sample_margins,
    trapezoid_weights,
    weighted_rms,
    worst,
)
from capaman_opt.model.kinematics import direct_kinematics
from capaman_opt.model.model import Evaluation, IKResult, Model, condition_3x3
from capaman_opt.motion import Trajectory
from capaman_opt.nlp import Progress
from capaman_opt.quake.defaults import (
    APPROACH_COND_RATIO,
    IK_CHUNK,
    IK_COND_MAX,
    IK_RESIDUAL_MAX,
    IK_TOL,
    MAX_IK_FAILURES,
)
from capaman_opt.quake.home import wrap
from capaman_opt.quake.report import parasitic
from capaman_opt.quake.target import PlatformTarget
from capaman_opt.quake.verdict import Span, Violation, exceeded, fmt_t, reach_violation, runs, violation


def _ik_rates(model: Model) -> ca.Function:
    """(alpha, v, a) -> (alpha_dot, alpha_ddot, DK margin, det J) by the exact IK Jacobian (one sample)."""
    alpha, v, a, u = (ca.SX.sym(s, 3) for s in ("alpha", "v", "a", "u"))
    dk = direct_kinematics(model.robot, alpha)
    jac = ca.jacobian(dk["pose"][:3], alpha)
    ad = ca.solve(jac, v)
    # Jdot u = d/dt(J u) at fixed u: jtimes of J u along u (AD, not by hand).
    bias = ca.jtimes(ca.mtimes(jac, u), alpha, u)
    add = ca.solve(jac, a - ca.substitute(bias, u, ad))
    # det J: its sign is the assembly branch (it changes only through det J = 0, the fold)
    return ca.Function("ik_rates", [alpha, v, a], [ad, add, dk["margin"], ca.det(jac)], ["alpha", "v", "a"],
                       ["alpha_dot", "alpha_ddot", "margin", "det"])  # fmt: skip


def _dk_position(model: Model) -> ca.Function:
    """alpha -> (position of H, its Jacobian), for the nearest reachable position (where the IK fails)."""
    alpha = ca.SX.sym("alpha", 3)
    p = direct_kinematics(model.robot, alpha)["pose"][:3]
    return ca.Function("dk_position", [alpha], [p, ca.jacobian(p, alpha)])


def _rates(model: Model, alpha: np.ndarray, vel: np.ndarray, acc: np.ndarray) -> list[np.ndarray]:
    """``_ik_rates`` on every sample, through the model's numeric path (compiled, mapped, chunked)."""
    model.define("ik_rates", lambda: _ik_rates(model))
    return model.run("ik_rates", np.nan_to_num(alpha, nan=1.0), vel, acc)


def _position(model: Model) -> ca.Function:
    return model.define("dk_position", lambda: _dk_position(model))


REUSE_TOL_M = 1e-12  # positions closer than this to a converged IK's are "the same" (round-off of the scaling)


LM_ITERATIONS = 120  # damped least-squares steps of the nearest reachable position (linear at the fold)
LM_SAMPLES = 24  # samples of a span searched for its largest miss, evenly spaced, then around the largest


def _nearest_reach(model: Model, pos: np.ndarray, starts: list[np.ndarray]) -> np.ndarray:
    """(M, 3) the reachable positions of H nearest to the targets ``pos`` (M, 3) found, each from the
    best of several starting crank angles ``starts`` ((M, 3) each, NaN rows skipped).

    Levenberg-Marquardt on |DK(alpha) - target|^2: it ends on the workspace's fold, where the
    IK Jacobian is singular and Newton cannot step, so the miss is the distance to the
    workspace, not Newton's last iterate (which may wander far off).
    """
    m = pos.shape[0]
    a = np.vstack([np.where(np.isfinite(s0), s0, starts[0]) for s0 in starts])
    tgt = np.vstack([pos] * len(starts))
    f = _position(model).map(a.shape[0])

    def at(al: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        p, j = f(al.T)
        p = np.array(p).T
        jac = np.array(j).reshape(3, -1, 3).transpose(1, 0, 2)  # (M, 3, 3): column blocks of the map
        cost = np.sum((p - tgt) ** 2, axis=1)
        return p, jac, np.where(np.isfinite(cost) & np.all(np.isfinite(jac), axis=(1, 2)), cost, np.inf)

    p, jac, cost = at(a)
    lam = np.full(a.shape[0], 1e-3)
    eye = np.eye(3)
    for _ in range(LM_ITERATIONS):
        jtj = np.einsum("nki,nkj->nij", jac, jac)
        g = np.einsum("nki,nk->ni", jac, np.nan_to_num(p - tgt))
        damp = lam[:, None, None] * (np.diagonal(jtj, axis1=1, axis2=2)[:, None, :] * eye + 1e-12 * eye)
        step = -np.linalg.solve(np.nan_to_num(jtj) + damp, g[:, :, None])[:, :, 0]
        p2, jac2, cost2 = at(a + step)
        better = cost2 < cost
        moved = np.any(better & (cost - cost2 > 1e-12 * cost))
        a[better], p[better], jac[better], cost[better] = (a + step)[better], p2[better], jac2[better], cost2[better]
        lam = np.clip(np.where(better, lam / 3.0, lam * 5.0), 1e-12, 1e12)
        if not moved and np.all(lam[np.isfinite(cost)] > 1e6):  # no row can improve any more
            break
    best = np.argmin(cost.reshape(len(starts), m), axis=0)
    return p.reshape(len(starts), m, 3)[best, np.arange(m)]


def _spans(
    model: Model, target: PlatformTarget, ik: IKResult, reachable: np.ndarray, attempted: np.ndarray
) -> list[Span]:
    """The unreachable spans: contiguous runs of attempted samples that are not reachable, each with
    the largest distance from the target to the nearest reachable position found, and its axis."""
    bad = attempted & ~reachable
    if not bad.any():
        return []
    pos = target.positions()
    conv = ik.converged
    miss = np.zeros((len(pos), 3))
    good = np.flatnonzero(conv)

    def search(fail: np.ndarray) -> None:
        """The miss at samples ``fail``: from the nearest converged sample before (else after), and
        from Newton's end point."""
        fail = fail[~conv[fail]]  # converged samples beyond the condition bound reach the target
        if not fail.size:
            return
        before = np.searchsorted(good, fail) - 1
        seed = (
            ik.alpha[good[np.where(before >= 0, before, 0)]]
            if good.size
            else np.tile(target.home_alpha, (fail.size, 1))
        )
        miss[fail] = _nearest_reach(model, pos[fail], [seed, ik.alpha[fail]]) - pos[fail]

    spans = runs(bad)
    # a few samples of each span, then the samples around the largest miss of each
    coarse = [np.unique(np.linspace(a, b, min(LM_SAMPLES, b - a + 1)).round().astype(int)) for a, b in spans]
    search(np.concatenate(coarse))
    fine = []
    for c in coarse:
        k = int(np.argmax(np.linalg.norm(miss[c], axis=1)))
        lo, hi = c[max(k - 1, 0)], c[min(k + 1, len(c) - 1)]
        fine.append(np.setdiff1d(np.unique(np.linspace(lo, hi, min(LM_SAMPLES, hi - lo + 1)).round().astype(int)), c))
    search(np.concatenate(fine))
    dist = np.linalg.norm(miss, axis=1)
    out = []
    for a, b in spans:
        w = a + int(np.argmax(dist[a : b + 1]))
        # the axis the target leaves on: its largest excursion from home there (the nearest reachable
        # position may lie mostly along another axis, e.g. below a fold reached along x)
        axis = target.axes[int(np.argmax(np.abs(target.disp[w])))]
        out.append(Span(a, b, float(dist[w]), axis, w, bool(conv[a : b + 1].all()), miss[w]))
    return out


@dataclass
class QuakeCheck:
    """Result of :func:`check`.

    Attributes
    ----------
    target : the target checked.
    limits : the limits used.
    ik : IK result on every sample.
    alpha, alpha_dot, alpha_ddot : (N, 3) crank motion on every sample (NaN where the IK failed).
    valid : (N,) reachable samples: the IK converged within ``ik_cond_max`` and the pose is real (evaluated).
    evaluation : model evaluation of the valid samples (None if there are none).
    checks : every limit (LimitCheck) on the valid samples, plus "ik" and "ik_cond".
    violations : the violated ones, worst first, with intervals and sentences.
    parasitic : per rotation angle (theta, phi, psi) its deviation from home: peak, RMS (deg).
    ik_cond_max : the IK conditioning bound used.
    attempted : (N,) samples the IK was run on (False after too many IK failures).
    unreachable : the unreachable spans (attempted samples where the IK fails), in time order.
    approach : (N,) the approach windows of the spans (reachable samples left out of the demand).
    approach_checks : the dynamic limits on the approach samples only (empty without any).
    approach_rule : how the windows were found: ``cond_ratio``, ``home_ik_cond``, ``cond_threshold``.
    torque_rms : per window ("record", "d5_95") the RMS torque of each crank over the demand
        samples (N m, (3,); NaN where the window has no demand sample).
    d5_95_s : (start, end) table time of the D5-95 window (None without record rows).
    """

    target: PlatformTarget
    limits: Limits
    ik: IKResult
    alpha: np.ndarray
    alpha_dot: np.ndarray
    alpha_ddot: np.ndarray
    valid: np.ndarray
    evaluation: Evaluation | None
    checks: list[LimitCheck]
    violations: list[Violation]
    parasitic: dict[str, dict[str, float]]
    ik_cond_max: float = IK_COND_MAX
    attempted: np.ndarray | None = None
    unreachable: list[Span] = field(default_factory=list)
    approach: np.ndarray | None = None
    approach_checks: list[LimitCheck] = field(default_factory=list)
    approach_rule: dict = field(default_factory=dict)
    torque_rms: dict[str, np.ndarray] = field(default_factory=dict)
    d5_95_s: tuple[float, float] | None = None

    @property
    def demand(self) -> np.ndarray:
        """(N,) the samples whose dynamic figures are the record's demand: reachable, outside the approach."""
        return self.valid & ~self.approach if self.approach is not None else self.valid

    @property
    def feasible(self) -> bool:
        """Every limit respected on every sample and the IK converged everywhere."""
        return not self.violations

    @property
    def verdict(self) -> list[str]:
        """One sentence per violated limit, worst first (empty when feasible)."""
        return [v.sentence for v in self.violations]

    def trajectory(self) -> Trajectory:
        """The crank motion on every sample (only when the IK converged everywhere)."""
        if not self.valid.all():
            raise InputError("the IK did not converge on every sample; no crank table for this target")
        return Trajectory(self.target.t, self.alpha, self.alpha_dot, self.alpha_ddot)


def _chunked_ik(
    model: Model, pos: np.ndarray, alpha0: np.ndarray, max_failures: int | None, progress: Progress | None = None
) -> tuple[IKResult, np.ndarray]:
    """``Model.inverse`` over the samples in chunks of IK_CHUNK, warm-started across chunks.

    Each chunk starts from the last converged solution (so an excursion out of the
    workspace does not poison the rest). A Newton solve that cannot converge costs
    its full iteration budget, so after more than ``max_failures`` failed samples
    the rest is not attempted (``attempted`` False there).
    """
    n = pos.shape[0]
    alpha = np.full((n, 3), np.nan)
    res = np.full(n, np.inf)
    cond = np.full(n, np.inf)
    conv = np.zeros(n, bool)
    attempted = np.zeros(n, bool)
    a0 = np.asarray(alpha0, float)
    failures = 0
    for i0 in range(0, n, IK_CHUNK):
        i1 = min(n, i0 + IK_CHUNK)
        chunk = pos[i0:i1]
        if chunk.shape[0] < IK_CHUNK and n > IK_CHUNK:
            # pad with the last target (converges at once) so one mapped Function serves every chunk
            chunk = np.vstack([chunk, np.repeat(chunk[-1:], IK_CHUNK - chunk.shape[0], axis=0)])
        r = model.inverse(chunk, ("x", "y", "z"), alpha0=a0, tol=IK_TOL)
        m = i1 - i0
        alpha[i0:i1], res[i0:i1], cond[i0:i1], conv[i0:i1] = r.alpha[:m], r.residual[:m], r.cond[:m], r.converged[:m]
        attempted[i0:i1] = True
        good = np.flatnonzero(r.converged[:m])
        if good.size:
            a0 = r.alpha[good[-1]]
        failures += m - good.size
        if progress is not None:
            progress({"phase": "check", "step": "ik", "done": i1, "total": n})
        if max_failures is not None and failures > max_failures:
            break
    return IKResult(alpha, res, cond, conv), attempted


def _reused_ik(model: Model, pos: np.ndarray, base: IKBase) -> IKResult | None:
    """The IK of ``pos`` from a converged solution of the same positions (``base``), or None.

    Every sample starts from its own base solution, so Newton stops at once (the residual
    is already below its tolerance): a time-scale step moves no platform position, only
    the times. Any other case (other positions, a base that failed somewhere) returns None
    and the check solves along the record as usual.
    """
    if base.pos.shape != pos.shape or not np.max(np.abs(base.pos - pos), initial=0.0) <= REUSE_TOL_M:
        return None
    n = pos.shape[0]
    r = model.inverse(pos, ("x", "y", "z"), alpha0=base.alpha, tol=IK_TOL, starts=np.arange(n))
    return r if r.converged.all() else None


@dataclass(frozen=True)
class IKBase:
    """A converged IK of every sample of a target, for the next check of the same positions to start from.

    Attributes
    ----------
    pos : (N, 3) the target positions of H (m).
    alpha : (N, 3) their crank angles (rad), wrapped near home.
    """

    pos: np.ndarray
    alpha: np.ndarray

    @staticmethod
    def of(qc: QuakeCheck) -> IKBase | None:
        """The base of a check whose IK converged on every sample (None otherwise)."""
        if qc.attempted is not None and not qc.attempted.all():
            return None
        if not qc.ik.converged.all():
            return None
        return IKBase(qc.target.positions(), qc.ik.alpha)


def check(
    target: PlatformTarget,
    model: Model,
    limits: Limits,
    *,
    ik_cond_max: float = IK_COND_MAX,
    max_failures: int | None = MAX_IK_FAILURES,
    reuse: IKBase | None = None,
    progress: Progress | None = None,
) -> QuakeCheck:
    """IK + inverse dynamics + every limit on every sample of a platform target.

    Parameters
    ----------
    target : the platform motion (table time).
    model : the model (Functions built once and reused).
    limits : bounds to check (SI).
    ik_cond_max : bound on the IK Jacobian's condition number.
    max_failures : stop the IK after this many samples where it fails (None: never);
        the samples after that are reported as not checked (``attempted``).
    reuse : a converged IK of the same positions (e.g. the same record at another time
        scale): each sample starts from it, so the IK costs one residual evaluation.
    progress : called with ``{"phase": "check", "step": "ik", "done", "total"}`` after each
        IK chunk.

    Returns
    -------
    QuakeCheck; ``feasible`` is False if any limit is exceeded (beyond 0.1 %) or
    the IK fails anywhere ("ik": no pose reaches the target; "ik_cond": too close
    to the alpha = 90 deg singularity). Where it fails, the samples form the
    unreachable spans (``unreachable``), one verdict, first; every limit is taken
    over the reachable samples only (``valid``).
    """
    pos = target.positions()
    ik = _reused_ik(model, pos, reuse) if reuse is not None else None
    if ik is not None:
        attempted = np.ones(len(pos), bool)
    else:
        ik, attempted = _chunked_ik(model, pos, target.home_alpha, max_failures, progress)
    # Newton may land on the same pose with a crank turned by whole turns (the DK is
    # 2 pi periodic); report the angle nearest home, the one the crank can have.
    wrapped = wrap(ik.alpha, target.home_alpha)
    ik = IKResult(wrapped, ik.residual, ik.cond, ik.converged)
    ad, add, posed, det = _crank_rates(target, model, _where_converged(ik, wrapped), ik.converged)
    other = _other_branch(model, target, ik, det)
    if other.any():  # solved again from home; what stays on the other branch is not this table's pose
        ik = _home_branch(model, target, pos, ik, other)
        ad, add, posed, det = _crank_rates(target, model, _where_converged(ik, ik.alpha), ik.converged)
        still = _other_branch(model, target, ik, det)
        ik, posed = _not_reached(ik, still, target.home_alpha), posed & ~still
        wrapped = ik.alpha
    # reachable: the pose is real and the IK well conditioned; only these are evaluated (every limit)
    valid = posed & (ik.cond <= ik_cond_max)
    spans = _spans(model, target, ik, valid, attempted)
    cond0 = float(condition_3x3(_home_jacobian(model, target)[None])[0])
    near = approach_windows(valid, ik.cond, spans, APPROACH_COND_RATIO * cond0)
    rule = {"cond_ratio": APPROACH_COND_RATIO, "home_ik_cond": cond0, "cond_threshold": APPROACH_COND_RATIO * cond0}
    alpha, ad, add = (np.where(valid[:, None], x, np.nan) for x in (wrapped, ad, add))
    idx = np.flatnonzero(valid)
    ev = None
    checks: list[LimitCheck] = []
    viols: list[Violation] = []
    approach_checks: list[LimitCheck] = []
    windows, d5_95 = _rms_windows(target, valid & ~near)
    rms = {k: np.full(3, np.nan) for k in windows}
    if idx.size:
        ev = model.evaluate(Trajectory(target.t[idx], alpha[idx], ad[idx], add[idx]))
        weights = [w[idx] for w in windows.values()]
        rms = {k: weighted_rms(ev.tau, w) if w.sum() > 0 else np.full(3, np.nan) for k, w in zip(windows, weights,
               strict=True)}  # fmt: skip
        every = evaluation_margins(ev, limits, home_pose=target.home_pose, rms_weights=weights)
        margins = _only(every, ~near[idx])
        approach_checks = worst(_only(every, near[idx], dynamic_only=True)) if near.any() else []
        checks = worst(margins)
        for c in checks:
            if not c.ok:
                full = np.zeros(len(target.t), bool)
                full[idx] = exceeded(c, margins)
                viols.append(violation(c, full, int(idx[c.index]), target.t, target.t_record, unreachable=spans))
    ik_checks, reach = _ik_limits(target, ik, posed, ik_cond_max, attempted, spans)
    checks += ik_checks
    viols = reach + sorted(viols, key=lambda v: v.check.margin_rel)  # the kinematic verdict first
    par = parasitic(ev, target.home_pose, None if ev is None else target.t_record[idx])
    return QuakeCheck(target, limits, ik, alpha, ad, add, valid, ev, checks, viols, par, ik_cond_max, attempted, spans,
                      near, approach_checks, rule, rms, d5_95)  # fmt: skip


def approach_windows(valid: np.ndarray, cond: np.ndarray, spans: list[Span], threshold: float) -> np.ndarray:
    """(N,) the approach windows of the unreachable ``spans``: each contiguous run of ``valid`` samples whose
    IK condition ``cond`` exceeds ``threshold`` and that touches a span (ends just before its first sample
    or starts just after its last)."""
    near = np.zeros(len(valid), bool)
    if not spans:
        return near
    hot = valid & (cond > threshold)
    for a, b in runs(hot):
        if any(b == sp.start - 1 or a == sp.end + 1 for sp in spans):
            near[a : b + 1] = True
    return near


def _only(margins: list[Margin], keep: np.ndarray, dynamic_only: bool = False) -> list[Margin]:
    """The margins with the dynamic limits' samples outside ``keep`` left out (their value -inf: never the
    worst, never exceeded); a dynamic limit with no sample kept is dropped; with ``dynamic_only``, the
    dynamic limits alone. The RMS torque is already taken over its own windows."""
    out = []
    for m in margins:
        if m.name not in DYNAMIC or m.name in WINDOWED:
            if not dynamic_only:
                out.append(m)
        elif keep.any():
            out.append(replace(m, value=np.where(keep, m.value, -np.inf)))
    return out


def _rms_windows(target: PlatformTarget, demand: np.ndarray) -> tuple[dict[str, np.ndarray], tuple | None]:
    """The RMS torque's windows as trapezoid weights on the target's grid: the record's rows, and its
    D5-95 window, each over the ``demand`` samples; and the D5-95 window's table times (None without a
    record row)."""
    rec = np.isfinite(target.t_record)
    out = {"record": trapezoid_weights(target.t, rec & demand)}
    if np.count_nonzero(rec) < 2:
        return {**out, "d5_95": np.zeros(len(target.t))}, None
    first = int(np.flatnonzero(rec)[0])
    a, b = significant_window(target.accel[rec], target.dt)
    t5, t95 = target.t[first] + a, target.t[first] + b
    inside = rec & (target.t >= t5 - 1e-12) & (target.t <= t95 + 1e-12)
    return {**out, "d5_95": trapezoid_weights(target.t, inside & demand)}, (float(t5), float(t95))


def _crank_rates(
    target: PlatformTarget, model: Model, alpha: np.ndarray, converged: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Crank rates and accelerations of the target (NaN where invalid) and the valid samples
    (converged, finite rates, a real pose)."""
    n = len(target.t)
    vel = np.zeros((n, 3))
    acc = np.zeros((n, 3))
    vel[:, target.axis_index] = target.vel
    acc[:, target.axis_index] = target.accel
    ad, add, margin, det = _rates(model, alpha, vel, acc)
    finite = np.all(np.isfinite(alpha) & np.isfinite(ad) & np.isfinite(add), axis=1)
    with np.errstate(invalid="ignore"):
        valid = converged & finite & (np.min(margin, axis=1) > 0)
    return np.where(valid[:, None], ad, np.nan), np.where(valid[:, None], add, np.nan), valid, det.reshape(-1)


def _where_converged(ik: IKResult, alpha: np.ndarray) -> np.ndarray:
    return np.where(ik.converged[:, None], alpha, np.nan)


def _other_branch(model: Model, target: PlatformTarget, ik: IKResult, det: np.ndarray) -> np.ndarray:
    """Converged samples on another assembly branch than home's (det J of the other sign).

    A crank motion from home cannot change branch without passing det J = 0 (the workspace
    fold, infinite IK condition), so such a solution is a pose of the same platform position
    that the table, coming from home, cannot take: after an out-of-reach span Newton may land
    there (e.g. every crank at 110.9 deg instead of home's 69.1 deg, theta 30 deg off).
    """
    jac0 = _home_jacobian(model, target)
    det0 = float(np.linalg.det(jac0))
    if not abs(det0) > 1e-9 * np.linalg.norm(jac0) ** 3:  # a home on the fold itself (allow_singular_home)
        return np.zeros_like(ik.converged)
    return ik.converged & (np.sign(det) != np.sign(det0))


def _home_jacobian(model: Model, target: PlatformTarget) -> np.ndarray:
    """(3, 3) d(x, y, z)/d(alpha) at the target's home crank angles."""
    return np.array(_position(model)(target.home_alpha)[1])


def _home_branch(model: Model, target: PlatformTarget, pos: np.ndarray, ik: IKResult, other: np.ndarray) -> IKResult:
    """The IK of the ``other``-branch samples solved again, each run of them from home."""
    idx = np.flatnonzero(other)
    starts = np.flatnonzero(np.diff(idx, prepend=-2) > 1)
    r = model.inverse(pos[idx], ("x", "y", "z"), alpha0=np.tile(target.home_alpha, (starts.size, 1)), tol=IK_TOL,
                      starts=starts)  # fmt: skip
    alpha, res, cond, conv = ik.alpha.copy(), ik.residual.copy(), ik.cond.copy(), ik.converged.copy()
    alpha[idx], res[idx], cond[idx], conv[idx] = wrap(r.alpha, target.home_alpha), r.residual, r.cond, r.converged
    return IKResult(alpha, res, cond, conv)


def _not_reached(ik: IKResult, still: np.ndarray, home_alpha: np.ndarray) -> IKResult:
    """The IK with the ``still``-other-branch samples counted as not reached: a pose of the other
    assembly reaches the point, not this one."""
    if not still.any():
        return ik
    alpha, res, conv = ik.alpha.copy(), ik.residual.copy(), ik.converged.copy()
    conv[still], res[still] = False, np.inf
    alpha[still] = home_alpha  # a seed on this branch for the nearest reachable position
    return IKResult(alpha, res, ik.cond, conv)


def _ik_limits(
    target: PlatformTarget,
    ik: IKResult,
    posed: np.ndarray,
    ik_cond_max: float,
    attempted: np.ndarray,
    spans: list[Span],
) -> tuple[list[LimitCheck], list[Violation]]:
    """The IK's own limits: "ik" (residual; a sample that gives no valid pose counts as missed) and
    "ik_cond" (Jacobian conditioning, on the converged samples); their one verdict is the unreachable
    spans' (``verdict.reach_violation``), plus the samples not attempted."""
    t = target.t
    res = np.where(posed & np.isfinite(ik.residual), ik.residual, np.inf)
    cond = np.where(ik.converged, ik.cond, 0.0) if ik.converged.any() else None
    margins = sample_margins(
        Limits(), t, ik_residual=res, ik_residual_max=IK_RESIDUAL_MAX, ik_cond=cond, ik_cond_max=ik_cond_max
    )
    checks = worst(margins)
    if not spans:
        return checks, []
    by = {c.name: c for c in checks}
    v = reach_violation(spans, by["ik"], by.get("ik_cond"), t, target.t_record)
    if not attempted.all():
        stop = int(np.flatnonzero(~attempted)[0])
        failed = sum(sp.samples for sp in spans)
        v.sentence += (
            f"; the check stopped after {failed} failed IK samples, the motion after t = {fmt_t(t[stop])} s "
            "was not checked"
        )
    return checks, [v]
