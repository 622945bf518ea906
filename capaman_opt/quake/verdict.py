"""Verdicts of a quake check: each broken limit, its contiguous violation intervals, a sentence.

A limit's meaning is ``limits.sample_margins`` (the same per-sample margins the
checks use); the sentence is ``limits.sentence`` with the span in table and record
time, e.g. "torque of crank 2 exceeds 2 N m by 18 % (peak 2.36 N m) from t = 4.31 s
to 4.36 s (record time 19.3 s)", or "(on the return ramp to home)" on ramp rows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from capaman_opt.limits import LimitCheck, Limits, Margin, evaluation_margins, sentence
from capaman_opt.model.model import Evaluation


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


def when(t: np.ndarray, t_record: np.ndarray, spans: list[tuple[int, int]], worst: int) -> tuple[str, str]:
    """The span of the worst sample's interval in table and record time, and a note on the other intervals.

    ``t``, ``t_record`` : (N,) table and record time of the samples; ``spans`` the
    violation intervals (sample indices); ``worst`` the worst sample.
    """
    run = next((r for r in spans if r[0] <= worst <= r[1]), (worst, worst))
    a, b = t[run[0]], t[run[1]]
    span = f"at t = {fmt_t(a)} s" if run[0] == run[1] else f"from t = {fmt_t(a)} s to {fmt_t(b)} s"
    rec = t_record[worst]
    where = f"(record time {fmt_t(rec)} s)" if math.isfinite(rec) else "(on the return ramp to home)"
    others = [r for r in spans if r != run]
    more = ""
    if others:
        more = (
            f"; {len(others)} more interval{'s' if len(others) > 1 else ''} between t = "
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
) -> Violation:
    """A Violation of check ``c`` from its (N,) mask of broken samples (the worst one included)."""
    mask = mask.copy()
    mask[worst] = True
    spans = runs(mask)
    span, more = when(t, t_record, spans, worst)
    return Violation(c, spans, worst, sentence(c, span, residual_m=residual_m) + more)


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
