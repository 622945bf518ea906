"""The home pose of a reproduction and the room it leaves on each axis.

:func:`choose_home` puts the home on the level line alpha1 = alpha2 = alpha3
(x = y = 0; theta, z follow), below the alpha = 90 deg singularity (MODEL.md
section 6), chosen to maximise the symmetric room on the mapped axes relative to
what the record asks of each. The user may set it instead (:func:`home_from_alpha`).

The room along a ray depends only on the robot, the limits, the IK bound and the ray
(home, axis, sign): :func:`axis_rooms` solves all the rays a search step asks for in
one IK call per chunk, and keeps every room in a bounded cache per model, so that a
second record (any demand ratios on the same axes) finds most of them there.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from capaman_opt.caching import PerModel
from capaman_opt.errors import InputError
from capaman_opt.limits import Limits, within
from capaman_opt.model.model import IKResult, Model, cone_angle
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
    cone = cone_angle(dk["R"])
    ok = ik.converged & np.all(np.isfinite(a), axis=1) & (margin >= 0.0)
    return ok & within(
        limits, np.zeros(len(a)), alpha=a, s=dk["s"], cone=cone, dk_margin=margin, ik_cond=ik.cond,
        ik_cond_max=ik_cond_max,
    )  # fmt: skip


ROOM_CACHE_SIZE = 2048  # rooms (one ray each) kept per model: a home search visits ~40 angles x axes x signs
_ROOMS = PerModel(ROOM_CACHE_SIZE)  # a ray's room is the same bits whatever else was solved with it
_RAY = np.linspace(0.0, 1.0, 81) ** 2  # ray samples as a fraction of the reach: fine near home
_RAY_CHUNK = 8  # ray samples solved per step: a ray stops at its first failing chunk
_REFINE_LEVELS = 3  # each level shrinks the first failure's bracket five-fold with 4 IK samples


@dataclass(frozen=True)
class Ray:
    """A ray of IK targets from a home pose along +-axis, the other translations held.

    Attributes
    ----------
    alpha : (3,) home crank angles (rad).
    axis : "x", "y" or "z".
    sign : +1 or -1.
    """

    alpha: tuple[float, float, float]
    axis: str
    sign: float


def _reach(model: Model, limits: Limits, p0: np.ndarray, axis: str, sign: float) -> float:
    """A bound on the displacement along +-axis that the geometry cannot exceed (m).

    Rods at most h_k + b_k high (and at least h_k + b_k sin(alpha) at the crank range's ends);
    a joint at most b_k + r_p from the base centre.
    """
    rb = model.robot
    b, h = np.asarray(rb.crank_length_m), np.asarray(rb.rod_length_m)
    if axis == "z" and sign > 0:
        return float(np.max(h + b) - p0[2])
    if axis == "z":
        lo = limits.alpha_min if limits.alpha_min is not None else 0.0
        hi = limits.alpha_max if limits.alpha_max is not None else math.pi
        smin = min(math.sin(lo), math.sin(hi)) if hi > math.pi / 2 or lo > 0 else 0.0
        return float(p0[2] - np.min(h + b * smin))
    return float(np.max(b) + rb.platform_radius_m)


def _solve_rays(
    model: Model, limits: Limits, p0: np.ndarray, axis_j: np.ndarray, sign: np.ndarray, s: np.ndarray,
    seeds: np.ndarray, ik_cond_max: float,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """IK of R rays' samples ``s`` (R, m) in one call, each ray warm-started from its seed.

    Returns (R, m) within the kinematic limits and (R, m, 3) crank angles.
    """
    r, m = s.shape
    tgt = np.repeat(p0[:, None, :], m, axis=1)
    tgt[np.arange(r), :, axis_j] += sign[:, None] * s
    ik = model.inverse(tgt.reshape(-1, 3), alpha0=seeds, tol=IK_TOL, starts=m * np.arange(r))
    return kinematic_ok(model, limits, ik, ik_cond_max).reshape(r, m), ik.alpha.reshape(r, m, 3)


def _ray_rooms(model: Model, limits: Limits, rays: Sequence[Ray], ik_cond_max: float) -> np.ndarray:
    """The room of each ray (m), all rays solved together (see :func:`axis_room`)."""
    homes = np.array([r.alpha for r in rays], float)
    p0 = model.direct(homes)["pose"][:, :3]
    j = np.array([AXES.index(r.axis) for r in rays])
    sign = np.array([r.sign for r in rays], float)
    reach = np.array([_reach(model, limits, p0[i], r.axis, r.sign) for i, r in enumerate(rays)])
    s = np.maximum(reach, 0.0)[:, None] * _RAY
    room = np.where(reach > 0, s[:, -1], 0.0)  # the whole ray when no chunk fails
    a_prev = homes.copy()
    alive = reach > 0
    s_good, s_bad, a_good = np.zeros(len(rays)), np.zeros(len(rays)), homes.copy()
    failed = np.zeros(len(rays), bool)
    for c in range((len(_RAY) - 1) // _RAY_CHUNK):
        idx = np.flatnonzero(alive)
        if not idx.size:
            break
        cols = slice(_RAY_CHUNK * c + 1, _RAY_CHUNK * c + _RAY_CHUNK + 1)
        ok, al = _solve_rays(model, limits, p0[idx], j[idx], sign[idx], s[idx, cols], a_prev[idx], ik_cond_max)
        for q, i in enumerate(idx):
            if ok[q].all():
                a_prev[i] = al[q, -1]
                continue
            k = int(np.argmin(ok[q]))  # first failure in the chunk
            kk = _RAY_CHUNK * c + 1 + k
            s_good[i], s_bad[i] = s[i, kk - 1], s[i, kk]
            a_good[i] = al[q, k - 1] if k > 0 else a_prev[i]
            alive[i], failed[i] = False, True
    idx = np.flatnonzero(failed)
    for _ in range(_REFINE_LEVELS if idx.size else 0):
        fine = np.linspace(s_good[idx], s_bad[idx], 6, axis=1)[:, 1:-1]
        ok, al = _solve_rays(model, limits, p0[idx], j[idx], sign[idx], fine, a_good[idx], ik_cond_max)
        for q, i in enumerate(idx):
            k2 = int(np.argmin(ok[q])) if not ok[q].all() else fine.shape[1]
            if k2 > 0:
                s_good[i], a_good[i] = fine[q, k2 - 1], al[q, k2 - 1]
            if k2 < fine.shape[1]:
                s_bad[i] = fine[q, k2]
    room[idx] = s_good[idx]
    return room


def axis_rooms(model: Model, limits: Limits, rays: Sequence[Ray], *, ik_cond_max: float = IK_COND_MAX) -> np.ndarray:
    """Reachable displacement of H from each ray's home along its +-axis within the kinematic limits (m).

    Rays already solved for this model, limits and IK bound come from a bounded cache
    (they depend on nothing else); the others are solved together, in one IK call per step.
    """
    cache = _ROOMS.of(model)
    keys = [(limits, float(ik_cond_max), r) for r in rays]
    # The known rooms are read before the new ones go in: storing those may evict rooms this call
    # found (the cache is bounded), which must still be this call's answer (read back after the
    # insertions they came back NaN, and the home then depended on what the process had solved before).
    out = np.array([cache.get(k, lambda: math.nan) if k in cache else math.nan for k in keys])
    todo = [i for i, k in enumerate(keys) if k not in cache]
    if todo:
        fresh = _ray_rooms(model, limits, [rays[i] for i in todo], ik_cond_max)
        for i, v in zip(todo, fresh, strict=True):
            out[i] = float(v)
            cache.put(keys[i], float(v))
    return out


def known_rooms(model: Model, limits: Limits, ik_cond_max: float = IK_COND_MAX) -> dict[Ray, float]:
    """The rooms solved so far in this process for this model, limits and IK bound, by ray (m)."""
    cache = _ROOMS.of(model)
    want = (limits, float(ik_cond_max))
    return {k[2]: v for k, v in cache.items() if k[:2] == want and math.isfinite(v)}


def add_rooms(model: Model, limits: Limits, rooms: dict[Ray, float], ik_cond_max: float = IK_COND_MAX) -> None:
    """Rooms solved before (e.g. by an earlier run, read from a disk cache) for this model, limits
    and IK bound: :func:`axis_rooms` takes them instead of solving their rays again."""
    cache = _ROOMS.of(model)
    for ray, v in rooms.items():
        cache.put((limits, float(ik_cond_max), ray), float(v))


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
    first failure 125-fold. :func:`axis_rooms` solves many rays at once.
    """
    return float(axis_rooms(model, limits, [_ray(home_alpha, axis, sign)], ik_cond_max=ik_cond_max)[0])


def _ray(alpha: np.ndarray, axis: str, sign: float) -> Ray:
    a = np.asarray(alpha, float).reshape(3)
    return Ray((float(a[0]), float(a[1]), float(a[2])), axis, float(sign))


ALLOW_KEY = "allow_singular_home"  # the [quake] key that accepts a home at or beyond the singularity


def singular_home(model: Model, alpha: np.ndarray, ik_cond_max: float = IK_COND_MAX) -> str | None:
    """Why a home (rad) is at, beyond or too near the alpha = 90 deg singularity, or None when it is not.

    At alpha_k = 90 deg the rod's height z_k = h_k + b_k sin(alpha_k) is at its top:
    dz_k/dalpha_k = b_k cos(alpha_k) vanishes (MODEL.md section 6). A crank beyond it sits on
    the far side of that fold, and the IK condition number at home measures how near it is.
    """
    alpha = np.asarray(alpha, float).reshape(3)
    deg = np.degrees(alpha)
    beyond = np.flatnonzero(deg >= 90.0 - 1e-9)
    fix = (
        f"choose a home below 90 deg (e.g. 60-65 deg for a vertical part), or set [quake] {ALLOW_KEY} = true "
        "(--allow-singular-home) to use it anyway"
    )
    if beyond.size:
        k = int(beyond[0])
        at = abs(deg[k] - 90.0) < 1e-9
        why = (
            "there the inverse kinematics loses rank (dz/dalpha = b cos(alpha) = 0: the rod is at its highest point)"
            if at
            else "the rod is past its highest point (dz/dalpha = b cos(alpha) < 0), on the far side of the fold "
            "where the inverse kinematics loses rank, so a motion that turns the crank back towards 90 deg meets "
            "the singularity and the IK fails there"
        )
        where = "at" if at else "beyond"
        return f"crank {k + 1} at {deg[k]:.4g} deg is {where} the alpha = 90 deg singularity: {why}; {fix}"
    pose = model.direct(alpha)["pose"][:, :3]
    cond = float(model.inverse(pose, alpha0=alpha, tol=IK_TOL).cond[0])
    if not cond < ik_cond_max:
        return (
            f"crank angles {np.round(deg, 4).tolist()} deg are so near the alpha = 90 deg singularity that the "
            f"inverse kinematics' condition number at home is {cond:.3g}, at or above ik_cond_max = "
            f"{ik_cond_max:g}: every sample near home would break the IK condition bound; {fix}"
        )
    return None


def home_from_alpha(
    model: Model, limits: Limits, alpha: np.ndarray, axes: Sequence[str], how: str, ik_cond_max: float = IK_COND_MAX,
    allow_singular: bool = False,
) -> HomeChoice:  # fmt: skip
    """A HomeChoice at the given crank angles (rad), with its room on ``axes``; refuses an unusable home.

    A home at, beyond or too near the alpha = 90 deg singularity (:func:`singular_home`) is
    refused unless ``allow_singular``.
    """
    alpha = np.asarray(alpha, float).reshape(3)
    why = None if allow_singular else singular_home(model, alpha, ik_cond_max)
    if why is not None:
        raise InputError(why, table="quake", key="home_alpha_deg")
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
    rays = [_ray(alpha, a, sg) for a in axes for sg in (1.0, -1.0)]
    r = axis_rooms(model, limits, rays, ik_cond_max=ik_cond_max)
    room = {a: {"plus_m": float(r[2 * i]), "minus_m": float(r[2 * i + 1])} for i, a in enumerate(axes)}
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

    def rays(a_deg: float) -> list[Ray]:
        return [_ray(np.full(3, math.radians(a_deg)), ax, sg) for ax in axes for sg in (1.0, -1.0)]

    def scores(angles: Sequence[float]) -> list[float]:
        # min over axes of symmetric room / demand, every angle's rays in one batch
        rooms = axis_rooms(model, limits, [r for a in angles for r in rays(a)], ik_cond_max=ik_cond_max)
        per = rooms.reshape(len(angles), len(axes), 2)
        return [min(min(per[i, k]) / dem[ax] for k, ax in enumerate(axes)) for i in range(len(angles))]

    def score(a_deg: float) -> float:
        return scores([a_deg])[0]

    grid = [float(a) for a in np.arange(lo + 1.0, hi + 1e-9, 3.0)]
    best, best_val = lo, -math.inf
    for a, v in zip(grid, scores(grid), strict=True):
        if v > best_val:
            best, best_val = a, v
    # golden-section refinement to 0.1 deg (the score is unimodal near its maximum)
    a, b = max(lo, best - 3.0), min(hi, best + 3.0)
    g = (math.sqrt(5.0) - 1.0) / 2.0
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = scores([c, d])
    while b - a > 0.1:
        if fc >= fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = score(c)
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = score(d)
    for cand, val in ((c, fc), (d, fd)):
        if val > best_val:
            best, best_val = cand, val
    best = round(best, 2)
    if not best_val > 0:
        raise InputError("home: no level home pose has room on the mapped axes within the limits; give home_alpha_deg")
    # its rooms already count the IK condition bound
    h = home_from_alpha(model, limits, np.full(3, math.radians(best)), axes, "default", ik_cond_max, True)
    return h


def resolve_home(
    motion: RecordMotion, model: Model, limits: Limits, home: np.ndarray | None, ik_cond_max: float = IK_COND_MAX,
    allow_singular: bool = False,
) -> HomeChoice:  # fmt: skip
    """The user's home (rad) checked (``allow_singular``: see :func:`home_from_alpha`), or the default from
    :func:`choose_home` weighted by the record's peaks."""
    if home is not None:
        return home_from_alpha(model, limits, home, motion.axes, "user", ik_cond_max, allow_singular)
    demand = {a: p["disp_m"] for a, p in motion.peaks().items()}
    return choose_home(model, limits, motion.axes, demand, ik_cond_max=ik_cond_max)
