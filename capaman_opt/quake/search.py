"""Scale searches on the check's verdict: the largest feasible length scale, the fastest time scale.

:func:`max_length_scale` and :func:`min_time_scale` bracket the scale on a decade
grid, then shrink the bracket (secant steps on the binding limit's margin, bisection
otherwise) to a relative width ``tol``; the verdicts are assumed monotone in the scale.

Each step reuses what the scale does not change: the processed record, the home pose,
every compiled and mapped Function (a step has the same sample count), and the IK of
the last fully converged step when the platform positions are the same (time-scale
steps on the record's own samples: ``_Feasibility``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TypedDict, Unpack

import numpy as np

from capaman_opt.limits import TOL, Limits
from capaman_opt.model.model import Model
from capaman_opt.nlp import Progress
from capaman_opt.quake.defaults import IK_COND_MAX, L_RANGE, SCALE_TOL, T_RANGE
from capaman_opt.quake.feasibility import IKBase, QuakeCheck
from capaman_opt.quake.ground import RecordMotion
from capaman_opt.quake.home import HomeChoice
from capaman_opt.quake.mapping import to_platform
from capaman_opt.quake.ramp import MAX_ACCEL_FRACTION, checked
from capaman_opt.quake.similitude import Similitude
from capaman_opt.quake.target import PlatformTarget


@dataclass
class ScaleSearch:
    """Result of a bisection over a scale.

    Attributes
    ----------
    name : "length_scale" or "time_scale".
    value : the best scale found (largest feasible L, smallest feasible T), or None.
    reason : why the value is None (or a note when the search ran off its range).
    rule : how the other scale follows (e.g. "time_scale = sqrt(length_scale)").
    tol : relative bracket width at the end (value feasible, value (1 + tol) infeasible).
    infeasible_above : the nearest infeasible scale found (L) / below (T).
    binding : the worst violation at that infeasible scale.
    trials : every (scale, feasible, worst violation) evaluated, in order.
    """

    name: str
    value: float | None
    reason: str | None
    rule: str
    tol: float
    infeasible_at: float | None
    binding: str | None
    trials: list[dict]

    @property
    def is_bound(self) -> bool:
        """True when the value is the search's own bound (feasible at every scale tried up to the end of its
        range): the record allows at least this much, and how much more is not known."""
        return self.value is not None and self.infeasible_at is None

    def to_dict(self) -> dict:
        """JSON-friendly copy."""
        return {
            "value": self.value,
            "is_bound": self.is_bound,
            "reason": self.reason,
            "rule": self.rule,
            "tol_rel": self.tol,
            "infeasible_at": self.infeasible_at,
            "binding": self.binding,
            "evaluations": len(self.trials),
            "trials": self.trials,
        }


def _margins(qc: QuakeCheck) -> dict[tuple[str, int | None], float]:
    """Relative margin of every check, by (limit, crank)."""
    return {(c.name, c.crank): c.margin_rel for c in qc.checks}


@dataclass
class _Trial:
    scale: float
    ok: bool
    worst: str | None
    worst_key: tuple[str, int | None] | None
    margins: dict[tuple[str, int | None], float]

    def to_dict(self) -> dict:
        return {"scale": self.scale, "feasible": self.ok, "worst": self.worst}


def _bisect(
    feasible: Callable[[float], _Trial],
    good: _Trial,
    bad: _Trial,
    tol: float,
    trials: list[dict],
    phi: Callable[[float], float] = lambda s: s,
    told: Callable[[_Trial, tuple[float, float] | None], None] = lambda tr, br: None,
) -> tuple[float, float, str | None]:
    """Shrink a (feasible, infeasible) bracket of a scale to a relative width ``tol``.

    Secant steps (regula falsi) on the margin of the limit that fails at the
    infeasible end, in a variable ``phi(scale)`` where that margin is nearly linear
    (the length scale itself; 1 / T^2 for a time scale, as inertial torques go), each
    followed by a probe just across the estimate (0.9 tol away) that closes the
    bracket when the estimate is good. When two secant steps in a row land on the same
    side (the far end's margin, e.g. a torque 800 % over, makes the estimates fall short),
    the end kept has its margin halved for the next one (the Illinois rule) and no probe
    is spent until a secant step crosses over: 9 steps instead of 17 on El Centro UP's
    time scale, never more on the records of ``tests/quake``. Bisection in log scale
    whenever the margin is not usable (IK failure is not a smooth measure).
    """
    probe, last_ok = False, True
    w_good, w_bad = 1.0, 1.0  # weights of the ends' margins (Illinois)
    last_secant: bool | None = None  # the side the last secant step landed on (feasible or not)
    while max(good.scale, bad.scale) / min(good.scale, bad.scale) > 1.0 + tol:
        lo, hi = min(good.scale, bad.scale), max(good.scale, bad.scale)
        key = bad.worst_key
        gg, gb = good.margins.get(key, math.nan), bad.margins.get(key, math.nan)
        usable = (
            key is not None and key[0] not in ("ik", "ik_cond", "dk_margin", "cond")
            and math.isfinite(gg) and math.isfinite(gb) and gg > -TOL > gb > -10.0
        )  # fmt: skip
        step = 1.0 + 0.9 * tol
        kind = "probe" if probe else ("secant" if usable else "bisection")
        if probe:
            # just across the last estimate, towards the other end
            x = good.scale * step if bad.scale > good.scale else good.scale / step
            x = x if lo < x < hi else math.sqrt(lo * hi)
            if last_ok is False:
                x = bad.scale / step if bad.scale > good.scale else bad.scale * step
                x = x if lo < x < hi else math.sqrt(lo * hi)
            probe = False
        elif usable:
            pg, pb = phi(good.scale), phi(bad.scale)
            fg, fb = (gg + TOL) * w_good, (gb + TOL) * w_bad
            pr = pg + (pb - pg) * fg / (fg - fb)  # root of margin + 0.1 % = 0
            x = _phi_inverse(phi, pr, lo, hi)
            x = min(max(x, lo * (1 + 0.45 * tol)), hi / (1 + 0.45 * tol))
        else:
            x = math.sqrt(lo * hi)
        tr = feasible(x)
        trials.append(tr.to_dict())
        last_ok = tr.ok
        if tr.ok:  # the end replaced counts its own margin again
            w_good = 1.0
        else:
            w_bad = 1.0
        if kind == "secant":
            creeping = tr.ok == last_secant
            if creeping:  # the other end kept by two secant steps in a row: weigh its margin down (Illinois)
                if tr.ok:
                    w_bad *= 0.5
                else:
                    w_good *= 0.5
            probe = not creeping  # no probe while the estimates fall short on one side
            last_secant = tr.ok
        elif kind == "bisection":
            last_secant = None  # the next secant starts afresh
        if tr.ok:
            good = tr
        else:
            bad = tr
        told(tr, (min(good.scale, bad.scale), max(good.scale, bad.scale)))
    return good.scale, bad.scale, bad.worst


def _phi_inverse(phi: Callable[[float], float], value: float, lo: float, hi: float) -> float:
    """The scale in [lo, hi] where the monotone ``phi`` equals ``value`` (bisection in log scale)."""
    a, b = math.log(lo), math.log(hi)
    fa = phi(lo) - value
    for _ in range(60):
        m = 0.5 * (a + b)
        fm = phi(math.exp(m)) - value
        if (fm > 0) == (fa > 0):
            a, fa = m, fm
        else:
            b = m
    return math.exp(0.5 * (a + b))


class _Feasibility:
    """The verdict at a scale: target, check and trial, reusing all that the scale does not change.

    The processed record, home pose, limits and compiled Functions are the caller's, built
    once; the IK of the last fully converged check is kept (``check(reuse=...)``), so a
    step that moves no platform position (a time-scale step on the record's own samples)
    does not solve the IK again.
    """

    def __init__(
        self,
        motion: RecordMotion,
        model: Model,
        limits: Limits,
        home: HomeChoice,
        sim_of: Callable[[float], Similitude],
        opts: _Options,
    ) -> None:
        self.motion, self.model, self.limits, self.home = motion, model, limits, home
        self.sim_of, self.opts = sim_of, opts
        self.base: IKBase | None = opts.base

    def __call__(self, s: float) -> _Trial:
        o = self.opts
        sim = self.sim_of(s)

        def build(level: int) -> PlatformTarget:
            return to_platform(self.motion, sim, self.home, rate_hz=o.rate_hz, ramp=o.ramp, ramp_level=level,
                               ramp_accel_fraction=o.ramp_accel_fraction)  # fmt: skip

        # Only the verdict is needed: stop the IK at the first failing chunk. The return ramp is
        # planned as a run's check plans it (slower ramps when it alone breaks a limit).
        rc = checked(build, self.model, self.limits, mode="verdict", ik_cond_max=o.ik_cond_max, max_failures=0,
                     reuse=self.base)  # fmt: skip
        qc = rc.check
        self.base = IKBase.of(qc) or self.base
        v = rc.violations[0] if rc.violations else None
        key = (v.check.name, v.check.crank) if v else None
        return _Trial(s, rc.feasible, v.sentence if v else None, key, _margins(qc))


@dataclass
class _Options:
    """What every step of a search shares (see ``max_length_scale``)."""

    rate_hz: float | None
    ramp: bool
    ik_cond_max: float
    base: IKBase | None = None
    ramp_accel_fraction: float = MAX_ACCEL_FRACTION


def _search(
    name: str,
    feas: Callable[[float], _Trial],
    grid: np.ndarray,
    rule: str,
    tol: float,
    none_feasible: Callable[[float, str | None, list[dict]], str],
    phi: Callable[[float], float] = lambda s: s,
    progress: Progress | None = None,
    start: float | None = None,
    start_check: QuakeCheck | None = None,
) -> ScaleSearch:
    """Walk ``grid`` (easiest scale first) to the first infeasible scale, then shrink the bracket.

    ``start``: a scale expected feasible (the run's own, when its check passed): tried first, and
    when feasible the walk goes on from there (the grid's easier scales are not tried).
    ``start_check``: the feasible check at ``start`` when it is known (the run's own): its margins
    stand for that first step, which is then not evaluated again.
    ``none_feasible(scale, worst, trials)`` gives the reason when the first scale already fails.
    ``progress`` hears of every step: ``{"phase": name, "trial", "scale", "feasible", "bracket"}``
    (the (feasible, infeasible) bracket, low end first, once there is one).
    """
    trials: list[dict] = []

    def told(tr: _Trial, bracket: tuple[float, float] | None) -> None:
        if progress is not None:
            progress({"phase": name, "trial": len(trials), "scale": tr.scale, "feasible": tr.ok, "bracket": bracket})

    last_good: _Trial | None = None
    if start is not None:
        known = start_check is not None and start_check.feasible
        tr = _Trial(float(start), True, None, None, _margins(start_check)) if known else feas(float(start))
        trials.append(tr.to_dict())
        told(tr, None)
        if tr.ok:
            last_good = tr
            harder = grid[-1] > grid[0]  # the grid runs from the easiest scale to the hardest
            grid = np.array([g for g in grid if (g > start if harder else g < start)])
    for x in grid:
        tr = feas(float(x))
        trials.append(tr.to_dict())
        told(tr, None if tr.ok or last_good is None else tuple(sorted((last_good.scale, tr.scale))))
        if tr.ok:
            last_good = tr
            continue
        if last_good is None:
            why = none_feasible(float(x), tr.worst, trials)
            return _told_end(progress, ScaleSearch(name, None, why, rule, tol, float(x), tr.worst, trials))
        good, bad, binding = _bisect(feas, last_good, tr, tol, trials, phi, told)
        return _told_end(progress, ScaleSearch(name, good, None, rule, tol, bad, binding or tr.worst, trials))
    word = "length scale tried, up to" if name == "length_scale" else "time scale tried, down to"
    last = last_good.scale if last_good is not None else float(grid[-1])
    why = f"feasible at every {word} {last:g}"
    return _told_end(progress, ScaleSearch(name, last, why, rule, tol, None, None, trials))


def _told_end(progress: Progress | None, s: ScaleSearch) -> ScaleSearch:
    """Tell ``progress`` the search's end (``{"phase", "final": True, "value", "trials"}``) and return it."""
    if progress is not None:
        progress({"phase": s.name, "final": True, "value": s.value, "trials": len(s.trials)})
    return s


class SearchOptions(TypedDict, total=False):
    """The keyword options both scale searches take (each optional).

    ``rate_hz``: the solve rate in table time (None: the record's own samples); ``ramp``: plan the
    return ramp; ``ramp_accel_fraction``: its acceleration bound (``ramp.plan``); ``tol``: the relative
    bracket width to stop at (default ``SCALE_TOL``);
    ``ik_cond_max``: the IK condition bound; ``reuse``: a converged IK to start from where a step's
    positions are the same (see ``feasibility.check``); ``progress``: hears of every step (see
    ``_search``); ``start``: a scale expected feasible (the run's own), where the walk begins;
    ``start_check``: the run's check there, when it passed (not evaluated again).
    """

    rate_hz: float | None
    ramp: bool
    ramp_accel_fraction: float
    tol: float
    ik_cond_max: float
    reuse: IKBase | None
    progress: Progress | None
    start: float | None
    start_check: QuakeCheck | None


def _options(o: SearchOptions) -> tuple[_Options, float, dict]:
    """A search's options as the feasibility's, its tolerance, and the walk's keywords (refuses unknown ones)."""
    known = set(SearchOptions.__annotations__)
    if set(o) - known:
        raise TypeError(f"unknown scale-search option(s) {sorted(set(o) - known)}; expected {sorted(known)}")
    feas = _Options(o.get("rate_hz"), o.get("ramp", True), o.get("ik_cond_max", IK_COND_MAX), o.get("reuse"),
                    o.get("ramp_accel_fraction", MAX_ACCEL_FRACTION))  # fmt: skip
    return feas, o.get("tol", SCALE_TOL), {k: o.get(k) for k in ("progress", "start", "start_check")}


def max_length_scale(
    motion: RecordMotion,
    model: Model,
    limits: Limits,
    home: HomeChoice,
    *,
    time_scale: float | None = None,
    scale_range: tuple[float, float] = L_RANGE,
    **options: Unpack[SearchOptions],
) -> ScaleSearch:
    """The largest length scale at which the record is feasible.

    The time scale follows the user's rule: sqrt(L) (similitude keeping
    accelerations) when ``time_scale`` is None, else that fixed value. Scales
    ``scale_range[0] * 10^k`` are tried upwards until one is infeasible, then the
    bracket is bisected geometrically to a relative width ``tol``. The verdict is
    assumed monotone in L (larger motions are harder). Each step reuses the processed
    record, the home pose and every compiled Function; ``reuse`` is a converged IK to
    start from where a step's positions are the same (see ``feasibility.check``);
    ``progress`` hears of every step (see ``_search``); ``start``: a length scale expected
    feasible (the run's own), where the walk up begins; ``start_check``: the run's check there,
    when it passed (not evaluated again).

    Returns
    -------
    ScaleSearch; value None with the reason when even the smallest scale is infeasible.
    """
    rule = "time_scale = sqrt(length_scale)" if time_scale is None else f"time_scale = {time_scale:g} (fixed)"
    opts, tol, walk = _options(options)

    def feasibility(sim_of: Callable[[float], Similitude]) -> Callable[[float], _Trial]:
        return _Feasibility(motion, model, limits, home, sim_of, opts)

    def none_feasible(L: float, worst: str | None, trials: list[dict]) -> str:
        T = math.sqrt(L) if time_scale is None else time_scale
        # Would a slow motion (accelerations near zero) at this tiny L pass? Tells
        # inertial from static causes (e.g. the weight alone at home over the torque limit).
        slow = feasibility(lambda s: Similitude(length_scale=L, time_scale=s))(T_RANGE[1])
        trials.append({**slow.to_dict(), "scale": L, "time_scale": T_RANGE[1]})
        if not slow.ok:
            return (
                f"infeasible at every length scale and time scale: even at L = {L:g} and a slow time scale "
                f"{T_RANGE[1]:g} (accelerations near zero) {slow.worst}; the limits are not met at rest near "
                "home (e.g. the weight alone); change the home pose or the limits"
            )
        if time_scale is None:
            return (
                f"infeasible at every length scale: even at L = {L:g} (time scale {T:.3g}) {worst}. "
                "Under similitude with time scale sqrt(L) the table's accelerations equal the record's at "
                "every L, so the inertial torques do not shrink with L; only a slower time scale helps "
                "(see min_time_scale)"
            )
        return f"infeasible at every length scale: even at L = {L:g} (time scale {T:.3g}) {worst}"

    lo, hi = scale_range
    grid = lo * 10.0 ** np.arange(0, int(round(math.log10(hi / lo))) + 1)
    feas = feasibility(lambda L: Similitude(length_scale=L, time_scale=time_scale))
    return _search("length_scale", feas, grid, rule, tol, none_feasible, **walk)


def min_time_scale(
    motion: RecordMotion,
    model: Model,
    limits: Limits,
    home: HomeChoice,
    *,
    length_scale: float,
    scale_range: tuple[float, float] = T_RANGE,
    **options: Unpack[SearchOptions],
) -> ScaleSearch:
    """The smallest (fastest) time scale at which the record stays feasible at length scale L.

    Time scales ``scale_range[1] / 10^k`` are tried downwards until one is
    infeasible, then the bracket is bisected geometrically to a relative width
    ``tol``. A larger time scale is slower: velocities shrink as 1/T and
    accelerations as 1/T^2, displacements do not change: on the record's own samples
    (``rate_hz`` None) every step has the same platform positions, so the IK is solved
    once (or taken from ``reuse``) and each step costs the rates, the inverse dynamics
    and the limits. ``start``: a time scale expected feasible (the run's own), where the walk
    down begins; ``start_check``: the run's check there, when it passed (not evaluated again).

    Returns
    -------
    ScaleSearch; value None with the reason when even the slowest time scale is
    infeasible (the displacements alone exceed a limit).
    """
    rule = f"length_scale = {length_scale:g} (fixed)"

    def none_feasible(T: float, worst: str | None, trials: list[dict]) -> str:
        return (
            f"infeasible at every time scale: even at T = {T:g} (slow motion, accelerations near zero) "
            f"{worst}. The displacements at length scale {length_scale:g} alone exceed a limit; only a "
            "smaller length scale helps"
        )

    def sim_of(T: float) -> Similitude:
        return Similitude(length_scale=length_scale, time_scale=T)

    opts, tol, walk = _options(options)
    feas = _Feasibility(motion, model, limits, home, sim_of, opts)
    lo, hi = scale_range
    grid = hi / 10.0 ** np.arange(0, int(round(math.log10(hi / lo))) + 1)
    return _search(
        "time_scale", feas, grid, rule, tol, none_feasible, phi=lambda T: 1.0 / T**2, **walk,
    )
