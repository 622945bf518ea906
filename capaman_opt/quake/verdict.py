"""Verdicts of a quake check: each broken limit, its contiguous violation intervals, a sentence.

A limit's meaning is ``limits.sample_margins`` (the same per-sample margins the
checks use); the sentence is ``limits.sentence`` with the span in table and record
time, e.g. "torque of crank 2 exceeds 2 N m by 18 % (peak 2.36 N m) from t = 4.31 s
to 4.36 s (record time 19.3 s)", or "(on the return ramp to home)" on ramp rows.

Reach failures (:class:`Span`: a contiguous run of samples where the IK fails) are one
kinematic verdict, first: "target out of reach from t = A s to B s (record time C to
D s), missed by X mm on axis x" (:func:`reach_violation`). A violation of a dynamic
limit (``limits.DYNAMIC``) whose worst interval is next to a span (at most
:data:`NEAR_SAMPLES` samples between them) is the approach to the workspace's edge:
the rates there are real (exact IK Jacobian) but grow without bound towards the fold,
so its sentence names the span as the cause (:func:`near_span`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from capaman_opt.limits import DYNAMIC, WINDOWED, LimitCheck, Limits, Margin, evaluation_margins, sentence
from capaman_opt.model.model import Evaluation

#: A violation interval at most this many samples away from an unreachable span is "next to" it.
NEAR_SAMPLES = 3


@dataclass
class Violation:
    """A limit exceeded: the check, its contiguous intervals and a sentence.

    Attributes
    ----------
    check : the LimitCheck (worst sample).
    intervals : (start, end) sample indices (inclusive) in the target's grid.
    worst_index : the worst sample's index in the target's grid.
    sentence : the verdict in the record's language.
    """

    check: LimitCheck
    intervals: list[tuple[int, int]]
    worst_index: int
    sentence: str
    near_unreachable: bool = False


@dataclass(frozen=True)
class Span:
    """An unreachable span: a contiguous run of attempted samples where the IK fails.

    Attributes
    ----------
    start, end : first and last sample (inclusive) in the target's grid.
    miss_m : the largest distance over the span from the target to the nearest reachable
        position found (m); 0 when every sample converged but beyond the IK condition bound.
    axis : the axis ("x", "y", "z") the target leaves the workspace on: its largest
        displacement from home at the worst sample.
    worst : the sample of the largest miss.
    cond_only : the IK converged on every sample of the span, but beyond ``ik_cond_max``.
    offset_m : (3,) nearest reachable position minus the target at the worst sample (m).
    """

    start: int
    end: int
    miss_m: float
    axis: str | None
    worst: int
    cond_only: bool = False
    offset_m: np.ndarray | None = field(default=None, compare=False)

    @property
    def samples(self) -> int:
        """Number of samples of the span."""
        return self.end - self.start + 1


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Contiguous True runs of a boolean array as inclusive (start, end) index pairs."""
    if not mask.any():
        return []
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1) - 1
    return list(zip(starts.tolist(), ends.tolist(), strict=True))


def exceeded(c: LimitCheck, margins: list[Margin]) -> np.ndarray:
    """(N,) samples where the limit of check ``c`` (either side of a range) is broken beyond the tolerance."""
    mask = np.zeros(len(margins[0].t) if margins else 0, bool)
    for m in margins:
        if m.name == c.name and m.crank == c.crank:
            mask |= m.exceeded()
    return mask


def fmt_t(x: float) -> str:
    """A time as the verdicts print it."""
    return f"{x:.4g}"


def when(
    t: np.ndarray,
    t_record: np.ndarray,
    spans: list[tuple[int, int]],
    worst: int,
    *,
    record_span: bool = False,
    noun: str = "interval",
) -> tuple[str, str]:
    """The span of the worst sample's interval in table and record time, and a note on the other intervals.

    ``t``, ``t_record`` : (N,) table and record time of the samples; ``spans`` the
    violation intervals (sample indices); ``worst`` the worst sample; ``record_span``:
    the interval's record times ("record time C to D s") instead of the worst sample's;
    ``noun`` names the other intervals ("2 more spans between ...").
    """
    run = next((r for r in spans if r[0] <= worst <= r[1]), (worst, worst))
    a, b = t[run[0]], t[run[1]]
    span = f"at t = {fmt_t(a)} s" if run[0] == run[1] else f"from t = {fmt_t(a)} s to {fmt_t(b)} s"
    rec = t_record[worst]
    where = f"(record time {fmt_t(rec)} s)" if math.isfinite(rec) else "(on the return ramp to home)"
    if record_span and run[0] != run[1]:
        ra, rb = t_record[run[0]], t_record[run[1]]
        if math.isfinite(ra) and math.isfinite(rb):
            where = f"(record time {fmt_t(ra)} to {fmt_t(rb)} s)"
        elif math.isfinite(ra):
            where = f"(record time {fmt_t(ra)} s, then the return ramp to home)"
    others = [r for r in spans if r != run]
    more = ""
    if others:
        more = (
            f"; {len(others)} more {noun}{'s' if len(others) > 1 else ''} between t = "
            f"{fmt_t(t[spans[0][0]])} s and {fmt_t(t[spans[-1][1]])} s"
        )
    return f"{span} {where}", more


def violation(
    c: LimitCheck,
    mask: np.ndarray,
    worst: int,
    t: np.ndarray,
    t_record: np.ndarray,
    residual_m: float | None = None,
    unreachable: list[Span] | None = None,
) -> Violation:
    """A Violation of check ``c`` from its (N,) mask of broken samples (the worst one included).

    ``unreachable`` : the check's unreachable spans; a dynamic limit broken next to one
    says so (:func:`near_span`).
    """
    mask = mask.copy()
    mask[worst] = True
    spans = runs(mask)
    # an RMS is of its whole window: say the window's record times, not its first sample's
    span, more = when(t, t_record, spans, worst, record_span=c.name in WINDOWED)
    run = next(r for r in spans if r[0] <= worst <= r[1])
    # an RMS over a window is no peak of the approach, even when its window ends next to a span
    cause = near_span(run, unreachable or [], t) if c.name in DYNAMIC - WINDOWED else ""
    if cause:
        span += f", {cause}"
    return Violation(c, spans, worst, sentence(c, span, residual_m=residual_m) + more, bool(cause))


def near_span(run: tuple[int, int], spans: list[Span], t: np.ndarray) -> str:
    """ "as the target approaches the out-of-reach span at t = A s" (or "leaves ... at t = B s") when
    the interval ``run`` ends (starts) at most NEAR_SAMPLES samples before (after) a span; else ""."""
    for sp in spans:
        if 0 <= sp.start - run[1] <= NEAR_SAMPLES + 1:
            return f"as the target approaches the out-of-reach span at t = {fmt_t(t[sp.start])} s"
        if 0 <= run[0] - sp.end <= NEAR_SAMPLES + 1:
            return f"as the target leaves the out-of-reach span at t = {fmt_t(t[sp.end])} s"
    return ""


def reach_violation(
    spans: list[Span], ik_check: LimitCheck, cond_check: LimitCheck | None, t: np.ndarray, t_record: np.ndarray
) -> Violation:
    """The one kinematic verdict of the unreachable ``spans`` (non-empty): the worst span (largest
    miss, then most samples) named, "N more spans between ..." for the others.

    ``ik_check``, ``cond_check`` : the IK residual and condition checks; the verdict is the
    residual's, or the condition's when every span is reached only beyond its bound.
    """
    w = max(spans, key=lambda sp: (sp.miss_m, sp.samples))
    runs_ = [(sp.start, sp.end) for sp in spans]
    span, more = when(t, t_record, runs_, w.worst, record_span=True, noun="span")
    c = cond_check if w.cond_only and cond_check is not None else ik_check
    text = sentence(c, span, residual_m=w.miss_m, axis=w.axis or "-") + more
    return Violation(c, runs_, w.worst, text)


def evaluation_violations(
    ev: Evaluation, checks: list[LimitCheck], limits: Limits, t_record: np.ndarray
) -> list[Violation]:
    """Violations (intervals and sentences) of checks made on a whole evaluated trajectory (e.g. a fit).

    Parameters
    ----------
    ev : the evaluation the checks were made on (every sample valid).
    checks : ``limits.check(ev, limits)`` (other names are reported at their worst sample).
    limits : the limits.
    t_record : (N,) record time of each sample of ``ev`` (NaN on ramps).
    """
    margins = evaluation_margins(ev, limits)
    out = [
        violation(c, exceeded(c, margins) if margins else np.zeros(len(ev.t), bool), c.index, ev.t, t_record)
        for c in checks
        if not c.ok
    ]
    return sorted(out, key=lambda v: v.check.margin_rel)
