"""The home pose of a reproduction and the room it leaves on each axis.

:func:`choose_home` puts the home on the level line alpha1 = alpha2 = alpha3
(x = y = 0; theta, z follow), below the alpha = 90 deg singularity (MODEL.md
section 6), chosen to maximise the symmetric room on the mapped axes relative to
what the record asks of each. The user may set it instead (:func:`home_from_alpha`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from capaman_opt.errors import InputError
from capaman_opt.limits import Limits, within
from capaman_opt.model.model import IKResult, Model
from capaman_opt.quake.defaults import IK_COND_MAX, IK_TOL
from capaman_opt.quake.ground import RecordMotion
from capaman_opt.quake.target import AXES


@dataclass(frozen=True)
class HomeChoice:
    """The home pose of a reproduction.

    Attributes
    ----------
    alpha : (3,) crank angles (rad).
    pose : (6,) pose of H there (m, rad).
    how : "default" (chosen by :func:`choose_home`) or "user".
    room : per mapped axis, the reachable displacement from home within the
        kinematic limits: ``{"plus_m", "minus_m"}``.
    """

    alpha: np.ndarray
    pose: np.ndarray
    how: str
    room: dict[str, dict[str, float]]

    def to_dict(self) -> dict:
        """JSON-friendly description (deg, m)."""
        return {
            "alpha_deg": np.degrees(self.alpha).tolist(),
            "pose": {
                "x_m": float(self.pose[0]),
                "y_m": float(self.pose[1]),
                "z_m": float(self.pose[2]),
                "theta_deg": math.degrees(self.pose[3]),
                "phi_deg": math.degrees(self.pose[4]),
                "psi_deg": math.degrees(self.pose[5]),
            },
            "how": self.how,
            "room_m": self.room,
        }


def wrap(alpha: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Angles (rad) shifted by whole turns into ref +- pi."""
    return ref + np.mod(alpha - ref + math.pi, 2 * math.pi) - math.pi


def kinematic_ok(model: Model, limits: Limits, ik: IKResult, ik_cond_max: float) -> np.ndarray:
    """(N,) samples of an IK result within the kinematic limits (range, stroke, cone, DK margin, IK).

    The limits' one meaning (``limits.within``, exact: a room search needs no tolerance);
    the DK must stay real (margin >= 0) even without a ``dk_margin`` bound.
    """
    a = wrap(ik.alpha, np.full(3, math.pi / 2))
    dk = model.direct(np.nan_to_num(a, nan=math.pi / 2))
    margin = np.min(dk["margin"], axis=1)
    cone = np.arccos(np.clip(dk["R"][:, 2, 2], -1, 1))
    ok = ik.converged & np.all(np.isfinite(a), axis=1) & (margin >= 0.0)
    return ok & within(
        limits, np.zeros(len(a)), alpha=a, s=dk["s"], cone=cone, dk_margin=margin, ik_cond=ik.cond,
        ik_cond_max=ik_cond_max,
    )  # fmt: skip


def axis_room(
    model: Model,
    limits: Limits,
    home_alpha: np.ndarray,
    axis: str,
    sign: float,
    *,
    ik_cond_max: float = IK_COND_MAX,
) -> float:
    """Reachable displacement of H from home along +-axis within the kinematic limits (m).

    A ray of IK targets from home (the other translations held), warm-started, with
    quadratic spacing (fine near home) out to a bound the geometry cannot exceed
    (rods at most h_k + b_k high; a joint at most b_k + r_p from the base centre);
    the ray is solved in chunks of 8 and stops at the first failing chunk (a Newton
    solve that cannot converge is slow), then three levels of 4-sample rays narrow the
    first failure 125-fold.
    """
    home_alpha = np.asarray(home_alpha, float)
    p0 = model.direct(home_alpha)["pose"][0, :3]
    j = AXES.index(axis)
    rb = model.robot
    b, h = np.asarray(rb.crank_length_m), np.asarray(rb.rod_length_m)
    if axis == "z" and sign > 0:
        reach = float(np.max(h + b) - p0[2])
    elif axis == "z":
        lo = limits.alpha_min if limits.alpha_min is not None else 0.0
        hi = limits.alpha_max if limits.alpha_max is not None else math.pi
        smin = min(math.sin(lo), math.sin(hi)) if hi > math.pi / 2 or lo > 0 else 0.0
        reach = float(p0[2] - np.min(h + b * smin))
    else:
        reach = float(np.max(b) + rb.platform_radius_m)
    if not reach > 0:
        return 0.0

    def ray(s: np.ndarray, a0: np.ndarray) -> tuple[np.ndarray, IKResult]:
        tgt = np.tile(p0, (s.size, 1))
        tgt[:, j] += sign * s
        ik = model.inverse(tgt, alpha0=a0, tol=IK_TOL)
        return kinematic_ok(model, limits, ik, ik_cond_max), ik

    s = reach * np.linspace(0.0, 1.0, 81) ** 2
    a0 = home_alpha
    for c in range(10):
        chunk = s[8 * c + 1 : 8 * c + 9]
        ok, ik = ray(chunk, a0)
        if not ok.all():
            k = int(np.argmin(ok))
            s_good = chunk[k - 1] if k > 0 else s[8 * c]
            a_good = ik.alpha[k - 1] if k > 0 else a0
            s_bad = chunk[k]
            for _ in range(3):  # each level shrinks the bracket five-fold with 4 IK samples
                fine = np.linspace(s_good, s_bad, 6)[1:-1]
                ok2, ik2 = ray(fine, a_good)
                k2 = int(np.argmin(ok2)) if not ok2.all() else len(fine)
                if k2 > 0:
                    s_good, a_good = float(fine[k2 - 1]), ik2.alpha[k2 - 1]
                if k2 < len(fine):
                    s_bad = float(fine[k2])
            return float(s_good)
        a0 = ik.alpha[-1]
    return float(s[-1])


def home_from_alpha(
    model: Model, limits: Limits, alpha: np.ndarray, axes: Sequence[str], how: str, ik_cond_max: float = IK_COND_MAX
) -> HomeChoice:
    """A HomeChoice at the given crank angles (rad), with its room on ``axes``; refuses an unusable home."""
    alpha = np.asarray(alpha, float).reshape(3)
    dk = model.direct(alpha)
    margin = float(np.min(dk["margin"]))
    if not margin > 0:
        raise InputError(
            f"{np.degrees(alpha).round(4).tolist()} deg is not an assembly of the mechanism "
            f"(direct-kinematics margin {margin:.3g})",
            key="home_alpha_deg",
        )
    lo = -math.inf if limits.alpha_min is None else limits.alpha_min
    hi = math.inf if limits.alpha_max is None else limits.alpha_max
    if np.any(alpha < lo) or np.any(alpha > hi):
        raise InputError(
            f"{np.degrees(alpha).round(4).tolist()} deg is outside the crank range "
            f"{math.degrees(lo):g} .. {math.degrees(hi):g} deg",
            key="home_alpha_deg",
        )
    room = {
        a: {
            "plus_m": axis_room(model, limits, alpha, a, 1.0, ik_cond_max=ik_cond_max),
            "minus_m": axis_room(model, limits, alpha, a, -1.0, ik_cond_max=ik_cond_max),
        }
        for a in axes
    }
    return HomeChoice(alpha, dk["pose"][0], how, room)


def choose_home(
    model: Model,
    limits: Limits,
    axes: Sequence[str],
    demand: dict[str, float] | None = None,
    *,
    ik_cond_max: float = IK_COND_MAX,
) -> HomeChoice:
    """The default home pose: on the level line alpha1 = alpha2 = alpha3 = a, below 90 deg.

    For each a the room along +-axis (:func:`axis_room`) is found on every mapped
    axis; the symmetric room of an axis is min(room+, room-). The chosen a maximises
    min over the mapped axes of symmetric room / demand (demand: the record's peak
    |displacement| on that axis; its ratios do not depend on the length scale, so
    the home does not either). With one axis this is the a of largest symmetric room.
    The search is a 3 deg grid from the crank range's lower end to 89 deg, refined by
    golden section to 0.1 deg around the best.

    Returns
    -------
    HomeChoice (how = "default").
    """
    axes = list(axes)
    dem = {a: (demand or {}).get(a, 1.0) or 1.0 for a in axes}
    lo = math.degrees(limits.alpha_min) if limits.alpha_min is not None else 1.0
    lo = max(lo, 1.0)
    hi = min(89.0, math.degrees(limits.alpha_max) if limits.alpha_max is not None else 89.0)
    if hi <= lo:
        raise InputError(
            "home: the crank range leaves no level home pose below the alpha = 90 deg singularity; give home_alpha_deg"
        )
    cache: dict[float, float] = {}

    def score(a_deg: float, floor: float = -math.inf) -> float:
        # min over axes of symmetric room / demand; stops early once at or below ``floor``
        key = round(a_deg, 6)
        if key in cache:
            return cache[key]
        alpha = np.full(3, math.radians(a_deg))
        val = math.inf
        for ax in axes:
            for sign in (1.0, -1.0):
                val = min(val, axis_room(model, limits, alpha, ax, sign, ik_cond_max=ik_cond_max) / dem[ax])
                if val <= floor:
                    return val  # not cached: only a bound
        cache[key] = val
        return val

    best, best_val = lo, -math.inf
    for a in np.arange(lo + 1.0, hi + 1e-9, 3.0):
        v = score(float(a), best_val)
        if v > best_val:
            best, best_val = float(a), v
    # golden-section refinement to 0.1 deg (the score is unimodal near its maximum)
    a, b = max(lo, best - 3.0), min(hi, best + 3.0)
    g = (math.sqrt(5.0) - 1.0) / 2.0
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = score(c), score(d)
    while b - a > 0.1:
        if fc >= fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = score(c)
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = score(d)
    for cand in (c, d):
        if score(cand) > best_val:
            best, best_val = cand, score(cand)
    best = round(best, 2)
    if not best_val > 0:
        raise InputError("home: no level home pose has room on the mapped axes within the limits; give home_alpha_deg")
    h = home_from_alpha(model, limits, np.full(3, math.radians(best)), axes, "default", ik_cond_max)
    return h



def resolve_home(
    motion: RecordMotion, model: Model, limits: Limits, home: np.ndarray | None, ik_cond_max: float = IK_COND_MAX
) -> HomeChoice:
    """The user's home (rad) checked, or the default from :func:`choose_home` weighted by the record's peaks."""
    if home is not None:
        return home_from_alpha(model, limits, home, motion.axes, "user", ik_cond_max)
    demand = {a: p["disp_m"] for a, p in motion.peaks().items()}
    return choose_home(model, limits, motion.axes, demand, ik_cond_max=ik_cond_max)

