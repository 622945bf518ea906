"""How much of the feedback reserve a playback used (``[limits] feedback_reserve``).

A table planned with a reserve r rides at most (1 - r) of its torque and speed limits
(``Limits.planned``); the drives' loop may spend the rest. Per limit:

- ``used``: the share of the reserve the played motion took at its worst tick,
  (peak - (1 - r) L) / (r L), 0 when it stayed within the plan, 1 at the limit (the torque
  command is clipped there: ``saturated_s`` says for how long). None without a reserve.
- ``needed``: the largest share of the limit the loop itself added at one tick, over what
  the table asked: (|u| - |tau_ff|) / L for torque (u the command, tau_ff the table's
  torque when it is fed forward, else 0), (|alpha_dot| - |alpha_dot_ref|) / L for speed.
  A reserve at least this large, re-planned, would have held this playback's feedback.
"""

from __future__ import annotations

import math

import numpy as np

from capaman_opt.limits import Limits


def _entry(limit: float, r: float, peak: float, added: float, unit: float) -> dict:
    planned = (1.0 - r) * limit
    used = max(0.0, (peak - planned) / (r * limit)) if r > 0 else None
    return {
        "limit": limit / unit, "planned": planned / unit, "peak": peak / unit,
        "used": used, "needed": max(0.0, added / limit),
    }  # fmt: skip


def reserve_use(
    limits: Limits | None,
    torque_limit: float | None,
    u: np.ndarray,
    tau_ff: np.ndarray | None,
    alpha_dot: np.ndarray,
    alpha_dot_ref: np.ndarray,
) -> dict | None:
    """The reserve record of playback.json (``feedback_reserve``), or None when neither limit is set.

    Parameters
    ----------
    limits : the limits the table was planned under (their ``feedback_reserve`` and speed).
    torque_limit : the saturation the loop played with (N m), or None.
    u : (N, 3) commands at the ticks (N m, after saturation).
    tau_ff : (N, 3) the table's torque fed forward, or None when feed-forward is off.
    alpha_dot, alpha_dot_ref : (N, 3) played and reference crank rates (rad/s).

    Returns
    -------
    ``{"fraction", "torque": {limit, planned, peak, used, needed} (N m), "speed": {...} (deg/s),
    "needed"}`` with the limits that are set; ``needed`` at the top is the larger of the two.
    """
    r = limits.feedback_reserve if limits is not None else 0.0
    out: dict = {"fraction": r}
    if torque_limit is not None:
        ff = np.abs(tau_ff) if tau_ff is not None else 0.0
        out["torque_Nm"] = _entry(torque_limit, r, float(np.max(np.abs(u))), float(np.max(np.abs(u) - ff)), 1.0)
    speed = limits.speed if limits is not None else None
    if speed is not None:
        added = float(np.max(np.abs(alpha_dot) - np.abs(alpha_dot_ref)))
        out["speed_degps"] = _entry(speed, r, float(np.max(np.abs(alpha_dot))), added, math.pi / 180.0)
    kinds = [v for k, v in out.items() if k != "fraction"]
    if not kinds:
        return None
    out["needed"] = max(v["needed"] for v in kinds)
    return out


def reserve_words(rec: dict) -> str:
    """One screen line of a reserve record: the share of the limits the loop added, and of the reserve used."""
    parts = []
    for key, words in (("torque_Nm", "torque"), ("speed_degps", "speed")):
        if key in rec:
            e = rec[key]
            used = "" if e["used"] is None else f", {100 * e['used']:.0f} % of the reserve used"
            parts.append(f"{words} peak {e['peak']:.4g} of {e['limit']:.4g}{used}")
    head = f"feedback reserve {100 * rec['fraction']:g} %: " if rec["fraction"] else "no feedback reserve: "
    return head + "; ".join(parts) + f"; the loop added up to {100 * rec['needed']:.1f} % of a limit"
