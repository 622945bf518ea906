"""Motor sizing from a survey's rows: the least torque (speed, stall torque) that makes a share feasible.

How it is computed (exact for the rows' trajectories, no re-check needed):

- The crank motion of a set at the given scales does not depend on the motor: the home
  pose, the IK and the inverse dynamics use only the kinematic limits. So a set is
  feasible with a torque limit tau_max exactly when every other limit holds
  (``feasible_except_torque``) and its peak |tau| over every sample and crank
  (``peak_torque_Nm``) is at most tau_max. The peak is the torque the set *needs*.
- Among the N sets that were checked (``status == "ok"``; failed rows have no answer and
  are left out of N), the share feasible with tau_max is #{needs <= tau_max} / N, a step
  function of tau_max. The least tau_max giving a share p is the k-th smallest need,
  k = ceil(p N); when fewer than k sets need only torque (the others fail a kinematic
  limit, or the speed limit as set), no torque gives p: the value is None with the count.
- The same for the continuous (RMS, thermal) torque rating: a set needs the largest RMS torque of
  its cranks over the record and over its D5-95 window (``rms_torque_Nm``, ``rms_torque_d5_95_Nm``:
  what ``continuous_torque_Nm`` bounds), with every other limit holding (``feasible_except_continuous``;
  the peak torque limit as set, as the peak answer takes the continuous one as set).
- The same for the speed limit (``feasible_except_speed``, ``peak_speed_degps``), the
  torque limit as set; and, for a motor line |tau|/stall + |w|/no_load <= 1, for the
  stall torque at the problem's no-load speed: a set needs
  max over samples and cranks of |tau| / (1 - |w| / no_load) (``stall_torque_needed_Nm``;
  none when |w| reaches no_load somewhere), with every other limit holding
  (``feasible_except_line``).

The needs come from the check on the record's own samples (the solve grid); ``quake
check`` re-checks a feasible table on the export grid too, which may ask a fraction of a
percent more. The check itself passes a limit exceeded by at most 0.1 % (the package's
tolerance): the needs are the peaks, not the peaks less that tolerance.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from capaman_opt.limits import DEG, Limits

LEVELS = (0.5, 0.9, 1.0)


def level_name(p: float) -> str:
    """'50%', '90%', '100%'."""
    return f"{round(100 * p):d}%"


def least_for_share(needs: Sequence[float], answered: int, share: float) -> tuple[float | None, int]:
    """The least limit that makes ``share`` of ``answered`` sets feasible, and the number of sets that is.

    ``needs`` : what each candidate set needs (sets that fail another limit are not candidates).
    Returns (the k-th smallest need, k) with k = ceil(share answered), or (None, k) when
    there are fewer than k candidates (or no set was answered).
    """
    k = max(1, math.ceil(share * answered - 1e-9))
    v = sorted(float(x) for x in needs)
    if answered == 0 or k > len(v):
        return None, k
    return v[k - 1], k


def share_feasible(needs: Sequence[float], answered: int, limit: np.ndarray) -> np.ndarray:
    """Share of the answered sets feasible at each value of ``limit`` (a step function)."""
    v = np.sort(np.asarray(needs, float))
    if answered == 0:
        return np.zeros_like(np.asarray(limit, float))
    return np.searchsorted(v, np.asarray(limit, float), side="right") / answered


def _need(row: dict, cols: tuple[str, ...]) -> float | None:
    """What a row needs of a limit: the largest of its columns ``cols`` that have a value (None: none has)."""
    vals = [float(row[c]) for c in cols if row.get(c) is not None]
    return max(vals) if vals else None


def _one(rows: list[dict], flag: str | tuple[str, ...], need: str | tuple[str, ...], unit: str,
         now: float | None) -> dict:  # fmt: skip
    flags = (flag,) if isinstance(flag, str) else flag
    cols = (need,) if isinstance(need, str) else need
    cands = [r for r in rows if all(r.get(f) is True for f in flags) and _need(r, cols) is not None]
    needs = sorted(_need(r, cols) for r in cands)
    n = len(rows)
    least, sets, why = {}, {}, {}
    for p in LEVELS:
        v, k = least_for_share(needs, n, p)
        name = level_name(p)
        least[name], sets[name] = v, k
        if v is None:
            why[name] = (
                f"no value: {k} of {n} sets needed, {len(needs)} feasible once this limit is free"
                if n
                else "no set was checked"
            )
    out = {
        "unit": unit,
        "limit_now": now,
        "column": ";".join(cols),
        "candidates": len(needs),
        "least": least,
        "sets_needed": sets,
        "needs": needs,
        "sets": [r["set"] for r in sorted(cands, key=lambda r: _need(r, cols))],
    }
    if why:
        out["reason"] = why
    return out


def motor_sizing(rows: Sequence[dict], limits: Limits, length_scale: float | None, time_scale: float | None) -> dict:
    """The ``sizing`` entry of survey.json (see the module docstring for the method).

    Parameters
    ----------
    rows : the survey's rows (``status``, ``feasible``, ``feasible_except_*``, ``peak_*``).
    limits : the limits the survey checked (their current torque, speed, motor line).
    length_scale, time_scale : the scales of the check (reported with the answer).
    """
    ok = [r for r in rows if r.get("status") == "ok"]
    out: dict = {
        "method": (
            "per checked set, the peak |tau| (|crank speed|; the largest RMS torque over the record and its D5-95 "
            "window) at the given scales is the torque (speed; continuous torque) it needs when every other limit "
            "holds; the least limit for a share p of the N checked sets is the "
            "ceil(p N)-th smallest need (none when fewer sets can be made feasible by that limit alone)"
        ),
        "length_scale": length_scale,
        "time_scale": time_scale,
        "sets_checked": len(ok),
        "sets_failed": len(rows) - len(ok),
        "feasible_now": sum(r.get("feasible") is True for r in ok),
        "feasible_any_motor": sum(r.get("feasible_any_motor") is True for r in ok),
        "torque_Nm": _one(ok, "feasible_except_torque", "peak_torque_Nm", "N m", limits.torque),
        "continuous_torque_Nm": _one(ok, "feasible_except_continuous", ("rms_torque_Nm", "rms_torque_d5_95_Nm"), "N m",
                                     limits.continuous_torque),  # fmt: skip
        "speed_degps": _one(
            ok,
            "feasible_except_speed",
            "peak_speed_degps",
            "deg/s",
            None if limits.speed is None else limits.speed / DEG,
        ),  # fmt: skip
    }
    if limits.stall_torque is not None and limits.no_load_speed is not None:
        e = _one(ok, "feasible_except_line", "stall_torque_needed_Nm", "N m", limits.stall_torque)
        e["no_load_speed_degps"] = limits.no_load_speed / DEG
        out["stall_torque_Nm"] = e
    return out
