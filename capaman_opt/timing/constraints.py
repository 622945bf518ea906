"""The limit rows both timing methods share: which limit each row family is, its tightened
bounds, and the words for rows that fail or bind (from ``Rows.explain``).

A family is named after its limit in ``limits.KINDS`` (``torque``, ``speed``, ``accel``,
``jerk``, ``torque_rate``), or a side of it (``torque_speed_pos``/``_neg``: the motor
line for either sign of the torque); ``peak_pos``/``peak_neg`` bound |tau| by the peak
variable of min_peak_torque; the other families are structure (dynamics, sums, orders).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from capaman_opt.limits import FILE_KEYS, KINDS, MAX, Limits
from capaman_opt.nlp import RowInfo

# row family -> limit kind (a key of limits.KINDS)
FAMILY_KIND = {
    "torque": "torque", "speed": "speed", "accel": "accel", "torque_speed_pos": "torque_speed",
    "torque_speed_neg": "torque_speed", "jerk": "jerk", "torque_rate": "torque_rate",
}  # fmt: skip
PEAK_FAMILIES = ("peak_pos", "peak_neg")
FAMILY_WORDS = {
    **{f: KINDS[k].words for f, k in FAMILY_KIND.items()},
    **dict.fromkeys(PEAK_FAMILIES, "|torque| at the peak"),
}
LIMIT_KEYS = {f: KINDS[k].keys[MAX] for f, k in FAMILY_KIND.items()}
# Structure rows and their bounds (the limit rows get theirs from the limits).
STRUCTURE_BOUNDS = {
    "peak_pos": (-np.inf, 0.0), "peak_neg": (-np.inf, 0.0), "peak_chain": (0.0, 0.0), "b_mid": (0.0, np.inf),
    "dynamics": (0.0, 0.0), "sum": (0.0, 0.0), "order": (0.0, np.inf),
}  # fmt: skip
_FIELD = {key: name for name, (key, _) in FILE_KEYS.items()}  # problem-file key -> Limits field


def bound_of(limits: Limits, kind: str) -> float | None:
    """The SI bound of a limit kind (the stall torque for the motor line), or None when not set."""
    return getattr(limits, _FIELD[KINDS[kind].keys[MAX]])


def limit_flags(limits: Limits) -> frozenset:
    """The limit kinds beyond torque that need rows of their own (an NLP's structure)."""
    kinds = ("speed", "accel", "torque_speed", "jerk", "torque_rate")
    return frozenset(k for k in kinds if bound_of(limits, k) is not None)


def row_bounds(limits: Limits, tight: dict[str, float], duration: tuple[float, float] | None) -> dict:
    """(lo, hi) of every row family: each limit tightened by its fraction in ``tight``, the
    motor line one-sided (its rows add the speed term to +-tau), structure rows, duration."""
    out = dict(STRUCTURE_BOUNDS)
    for fam, kind in FAMILY_KIND.items():
        bound = bound_of(limits, kind)
        if bound is not None:
            hi = bound * (1 - tight[kind])
            out[fam] = (-np.inf, hi) if kind == "torque_speed" else (-hi, hi)
    if duration is not None:
        out["duration"] = duration
    return out


def fill_bounds(rows, ng: int, bounds: dict) -> tuple[np.ndarray, np.ndarray]:
    """lbg, ubg of an NLP's rows from family bounds (families absent from the NLP are skipped)."""
    lbg, ubg = np.full(ng, -np.inf), np.full(ng, np.inf)
    for fam, (lo, hi) in bounds.items():
        if fam in rows:
            s = rows.slice(fam)
            lbg[s], ubg[s] = lo, hi
    return lbg, ubg


def relative_violation(g: np.ndarray, lbg: np.ndarray, ubg: np.ndarray) -> np.ndarray:
    """Each row's violation relative to its bound (the upper one when finite)."""
    viol = np.maximum(lbg - g, 0) + np.maximum(g - ubg, 0)
    bound = np.where(np.isfinite(ubg), np.abs(ubg), np.abs(lbg))
    return viol / np.where((bound > 0) & np.isfinite(bound), bound, 1.0)


def failure_words(sol, describe: Callable[[RowInfo], str], top: int = 3) -> list[str]:
    """The constraints most violated at the last iterate, in the user's terms (``describe`` a row)."""
    rel = relative_violation(sol.g, sol.lbg, sol.ubg)
    out, seen = [], set()
    for row in np.argsort(-rel):
        if rel[row] <= 1e-6 or len(out) >= top:
            break
        words = describe(sol.nlp.explain(int(row)))
        if words not in seen:
            seen.add(words)
            out.append(f"{words} (off by {100 * rel[row]:.3g} %)")
    return out


def _active(sol, fam: str, peak: float) -> np.ndarray:
    """Rows of a family at their bound."""
    s = sol.nlp.rows.slice(fam)
    g, lo, hi = sol.g[s], sol.lbg[s], sol.ubg[s]
    if fam in PEAK_FAMILIES:
        return np.abs(g - hi) <= 1e-6 * max(peak, 1e-9)
    act = np.zeros(len(g), bool)
    for bound in (lo, hi):
        fin = np.isfinite(bound)
        act[fin] |= np.abs(g[fin] - bound[fin]) <= 1e-5 * np.abs(bound[fin]) + 1e-9
    return act


def _binding(sol, families: tuple[str, ...]) -> list[tuple[str, str, np.ndarray]]:
    """(``"<limit> of crank k (<key>)"``, family, points) of each limit at its (tightened) bound.

    The second side of a limit (``_neg``) is left out when the first was reported for that crank.
    """
    rows = sol.nlp.rows
    out: list[tuple[str, str, np.ndarray]] = []
    reported: set[str] = set()  # "<limit> of crank k": one line each, whichever side binds first
    peak = float(np.max(np.abs(sol.g[rows.slice("torque")]))) if "torque" in rows else 1.0
    for fam in rows.families():
        if fam not in families:
            continue
        crank, point = rows.locate(fam, np.flatnonzero(_active(sol, fam, peak)))
        key = "min_peak_torque" if fam in PEAK_FAMILIES else LIMIT_KEYS[fam]
        for k in (1, 2, 3):
            pts = point[crank == k]
            label = f"{FAMILY_WORDS[fam]} of crank {k}"
            if pts.size == 0 or label in reported:
                continue
            reported.add(label)
            out.append((f"{label} ({key})", fam, pts))
    return out


def binding_limits(sol, families: tuple[str, ...]) -> list[str]:
    """The names of the limits at their (tightened) bound, ``"<limit> of crank k (<key>)"`` (no duration)."""
    return [name for name, _, _ in _binding(sol, families)]


def binding_words(sol, families: tuple[str, ...], place: Callable[[str, np.ndarray], str]) -> list[str]:
    """The limits at their (tightened) bound, one line per family and crank, then the duration bound.

    ``place(family, points)`` gives the words for where (" at the limit for t = ...",
    " in segments 1, 2", or "").
    """
    return [f"{name}{place(fam, pts)}" for name, fam, pts in _binding(sol, families)] + duration_words(sol)


def duration_words(sol) -> list[str]:
    """The duration bound, when the solution is at it."""
    rows = sol.nlp.rows
    if "duration" not in rows:
        return []
    s = rows.slice("duration").start
    if abs(sol.g[s] - sol.ubg[s]) <= 1e-6 * max(sol.ubg[s], 1e-9):
        fixed = sol.lbg[s] == sol.ubg[s]
        return [f"duration ({'duration_s' if fixed else 'max_duration_s'} = {sol.ubg[s]:.6g} s)"]
    return []
