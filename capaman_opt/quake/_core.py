"""Earthquake reproduction on CaPaMan: records -> platform target -> feasibility, limit by limit.

Pure core (no printing, no files). The pipeline:

1. :func:`prepare`: each record component is processed in *record* time
   (``processing.process``; quake defaults in :func:`quake_processing`) and mapped to
   a translation axis of H (x, y or z).
2. :func:`choose_home`: the home pose, on the level line alpha1 = alpha2 = alpha3
   (x = y = 0; theta, z follow), below the alpha = 90 deg singularity (MODEL.md
   section 6), chosen to maximise the symmetric room on the mapped axes relative to
   what the record asks of each (see the function). The user may set it instead.
3. :func:`to_platform`: similitude scaling to table time (``processing.scale``
   factors), optional resampling to a solve rate, and a return ramp to rest at home
   when the processed record does not end at rest: a ``PlatformTarget``.
4. :func:`check`: IK of every sample (warm-started, vectorised ``Model.inverse`` calls
   on chunks of 256 samples, each chunk starting from the last converged solution),
   crank rates from the exact IK Jacobian (alpha_dot = J^-1 v,
   alpha_ddot = J^-1 (a - Jdot alpha_dot), one CasADi Function built once per model),
   inverse dynamics (``Model.evaluate``), every limit (``limits.check``) plus the IK's
   own checks, the parasitic rotation, and verdict sentences with the contiguous
   violation intervals in table and record time.
5. :func:`max_length_scale`, :func:`min_time_scale`: bisections on the check's verdict.

Choices (documented here once):

- **No start ramp.** ``process`` integrates from rest, so every processed record
  starts with zero displacement and velocity at home. A **return ramp** (a quintic
  from the record's final displacement, velocity and acceleration to rest at home)
  is appended only when the record does not end at rest (|d| > 1e-6 m,
  |v| > 1e-6 m/s or |a| > 1e-4 m/s^2 on a mapped axis after scaling); its rows
  reproduce no record time (``t_record`` NaN).
- **Check grid.** By default the check runs on the record's own samples (table step
  dt * time_scale), so every record sample is checked whatever the time scale; a
  solve rate (``rate_hz``) resamples the scaled target instead.
- **Default limits** (:data:`DEFAULT_LIMITS`) apply only when a problem has no
  ``[limits]`` table; a ``[limits]`` table replaces them entirely.
"""

from __future__ import annotations

import math
import re
import weakref
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from capaman_opt.errors import InputError
from capaman_opt.io.records import Record
from capaman_opt.limits import DEG, LimitCheck, Limits
from capaman_opt.limits import check as check_limits
from capaman_opt.model.kinematics import direct_kinematics
from capaman_opt.model.model import Evaluation, IKResult, Model
from capaman_opt.motion import Trajectory
from capaman_opt.quake.processing import ProcessingSettings, Similitude, process, resample
from capaman_opt.quake.target import AXES, PlatformTarget

#: Limits used when a problem has no ``[limits]`` table. Crank range 45..135 deg and
#: stroke 0.04 m are MODEL.md's stated values (section 2). Torque 2 N m: about 2.5
#: times the paper's own example peak (0.81 N m, MODEL.md section 8), a small geared
#: motor's continuous rating. Speed 360 deg/s (60 rpm at the crank), twice the
#: example's peak crank rate (180 deg/s). Cone 30 deg: a common ball-joint cone half
#: angle. DK margin 1e-3 and force-system condition 1e4: the package defaults.
DEFAULT_LIMITS = Limits(
    torque=2.0,
    speed=360.0 * DEG,
    alpha_min=45.0 * DEG,
    alpha_max=135.0 * DEG,
    stroke=0.04,
    cone=30.0 * DEG,
    dk_margin=1e-3,
    cond_max=1e4,
)
#: Bound on the condition number of the 3x3 translation-IK Jacobian d(x, y, z)/d(alpha):
#: beyond it the motion is too close to the alpha = 90 deg singularity to be trusted.
IK_COND_MAX = 1e3
#: IK residual that counts as converged (m): the exported table's DK equals the target to this.
IK_TOL = 1e-10
#: Relative tolerance of the scale bisections: the result L* is feasible and
#: L* (1 + SCALE_TOL) was found infeasible (monotone verdicts assumed).
SCALE_TOL = 1e-3
L_RANGE = (1e-4, 10.0)  # length scales tried by max_length_scale
T_RANGE = (1e-3, 100.0)  # time scales tried by min_time_scale
#: The tolerance of ``LimitCheck.ok`` (0.1 % of the bound), used for violation intervals.
_REL_TOL = 1e-3
IK_CHUNK = 256  # samples per Model.inverse call in check()
MAX_IK_FAILURES = 256  # failed IK samples after which check() stops (each costs a full Newton budget)
_VERTICAL = re.compile(r"^(up|dwn|down|ud|v|vert|vertical|z|hnz?up)$", re.I)
_DOWN = re.compile(r"^(dwn|down)$", re.I)
# Processing defaults for the table: the displacement baseline is on (also the package
# default now), since the displacement drives the crank range and stroke: without it
# El Centro UP drifts by 0.2 m; with it its correlation with PEER's DT2 is 0.96.
QUAKE_PROCESSING: dict[str, Any] = {"displacement_baseline_order": 6}
_DEFAULT_BAND = (0.1, 25.0)


# --------------------------------------------------------------------------- records -> axes
@dataclass(frozen=True)
class RecordMotion:
    """Processed ground motion per mapped axis, in record time, SI.

    Attributes
    ----------
    t : (n,) record time from the window start (s).
    t0 : record time of the first sample (s), the window start.
    dt : sample step (s).
    axes : mapped axes in column order.
    accel, vel, disp : (n, m) ground acceleration (m/s^2), velocity (m/s), displacement (m).
    components : per mapped axis: file, component, units, sign, description.
    settings : per mapped axis the processing record (``Ground.settings``).
    """

    t: np.ndarray
    t0: float
    dt: float
    axes: tuple[str, ...]
    accel: np.ndarray
    vel: np.ndarray
    disp: np.ndarray
    components: list[dict]
    settings: list[dict]

    def peaks(self) -> dict[str, dict[str, float]]:
        """Per axis: peak |disp| (m), |vel| (m/s), |accel| (m/s^2) in record units."""
        return {
            a: {
                "disp_m": float(np.max(np.abs(self.disp[:, j]))),
                "vel_mps": float(np.max(np.abs(self.vel[:, j]))),
                "accel_mps2": float(np.max(np.abs(self.accel[:, j]))),
            }
            for j, a in enumerate(self.axes)
        }


def is_vertical(component: str) -> bool:
    """True for component names of a vertical channel (UP, Up, DWN, V, ...; a CSV column's unit suffix
    such as ``UP_m/s^2`` or ``UP [g]`` is ignored)."""
    c = component.strip()
    return bool(_VERTICAL.match(c.replace(" ", "")) or _VERTICAL.match(re.split(r"[_\s\[(]", c)[0]))


def default_axes(components: Sequence[str]) -> list[str | None]:
    """The default axis of each component.

    One component: z if it is vertical (UP, DWN, ...), else x. Two or three: the
    horizontal ones take x then y in order, a vertical one takes z. More than three
    horizontal or two vertical components need explicit ``axes``.
    """
    out: list[str | None] = []
    horizontal = iter(("x", "y"))
    n_vertical = 0
    for c in components:
        if is_vertical(c):
            n_vertical += 1
            out.append("z")
        else:
            out.append(next(horizontal, None))
    if n_vertical > 1 or None in out:
        raise InputError(
            f"axes: cannot map components {list(components)} by default (at most two horizontal and one "
            "vertical); give --axes, e.g. --axes x,y,z, with '-' to skip a component"
        )
    return out


def parse_axes(spec: str | Sequence[str], n_components: int, components: Sequence[str] = ()) -> list[str | None]:
    """Parse ``"x,y,z"`` (or a list): one axis per component, ``-`` to skip one.

    Raises InputError for an unknown or repeated axis, or a count that differs from
    the number of components.
    """
    items = [s.strip() for s in spec.split(",")] if isinstance(spec, str) else [str(s).strip() for s in spec]
    out: list[str | None] = []
    for s in items:
        if s in ("-", "_", "skip"):
            out.append(None)
        elif s.lower() in AXES:
            out.append(s.lower())
        else:
            raise InputError(f"axes: unknown axis {s!r}; expected x, y or z (or '-' to skip a component)")
    named = [a for a in out if a is not None]
    if len(set(named)) != len(named):
        raise InputError(f"axes: each axis may drive one component only, got {','.join(a or '-' for a in out)}")
    if not named:
        raise InputError("axes: no component is mapped to an axis")
    comp = f" ({', '.join(components)})" if components else ""
    if len(out) > n_components:
        raise InputError(f"axes: {len(out)} axes given but the records have {n_components} component(s){comp}")
    if len(out) < n_components:
        raise InputError(
            f"axes: {len(out)} axes given for {n_components} components{comp}; give one per component, "
            "'-' to skip one"
        )
    return out


def quake_processing(user: dict | None, dt: float) -> ProcessingSettings:
    """Processing settings for the table: package defaults, the quake defaults, then the user's.

    Quake defaults: ``displacement_baseline_order = 6`` (PEER NGA practice; the
    displacement drives the crank range and stroke). Unless the user sets
    ``bandpass_hz``, the band is 0.1 .. min(25, 0.8 Nyquist) Hz, so a 50 Hz record
    (Nyquist 25 Hz) keeps a valid low-pass corner.
    """
    d = dict(QUAKE_PROCESSING)
    d.update(user or {})
    if "bandpass_hz" not in (user or {}):
        d["bandpass_hz"] = (_DEFAULT_BAND[0], min(_DEFAULT_BAND[1], 0.4 / dt))
    s = ProcessingSettings.from_dict(d)
    return s


def prepare(
    records: Sequence[Record],
    axes: Sequence[str | None] | str | None = None,
    processing: dict | None = None,
    window_s: tuple[float, float] | None = None,
) -> RecordMotion:
    """Process the record components and map them to translation axes of H.

    Parameters
    ----------
    records : the components, in order (e.g. the three of El Centro, or a V2 file's channels).
    axes : one axis (x, y, z) per component, None or '-' to skip; default :func:`default_axes`.
    processing : user processing settings (``ProcessingSettings`` field names); see
        :func:`quake_processing` for the defaults.
    window_s : optional (start, end) record time (s) to keep before processing.

    Returns
    -------
    RecordMotion in record time. A component named DWN/DOWN is sign-flipped to
    positive up. Components are cut to the shortest one; they must share DT.
    """
    if not records:
        raise InputError("no record component given")
    comps = [r.component or f"component {i + 1}" for i, r in enumerate(records)]
    if axes is None:
        mapping = default_axes(comps)
    elif isinstance(axes, str):
        mapping = parse_axes(axes, len(records), comps)
    else:
        mapping = parse_axes(list(a if a is not None else "-" for a in axes), len(records), comps)
    used = [(r, a) for r, a in zip(records, mapping, strict=True) if a is not None]
    dt = used[0][0].dt
    for r, _ in used[1:]:
        if abs(r.dt - dt) > 1e-9 * dt:
            raise InputError(
                f"{r.source}: component {r.component!r} has DT = {r.dt:g} s but {used[0][0].source} has "
                f"{dt:g} s; combined components must share their sample step"
            )
    n = min(r.n for r, _ in used)
    i0, t0 = 0, 0.0
    if window_s is not None:
        w0, w1 = float(window_s[0]), float(window_s[1])
        if not (math.isfinite(w0) and math.isfinite(w1) and 0 <= w0 < w1):
            raise InputError(f"record_window_s: expected [start, end] with 0 <= start < end (s), got {window_s}")
        i0 = int(math.ceil(w0 / dt - 1e-9))
        i1 = min(n, int(math.floor(w1 / dt + 1e-9)) + 1)
        if i1 - i0 < 8:
            raise InputError(
                f"record_window_s: [{w0:g}, {w1:g}] s keeps {max(i1 - i0, 0)} samples of a {n * dt:g} s record; "
                "need at least 8"
            )
        n, t0 = i1 - i0, i0 * dt
    settings = quake_processing(processing, dt)
    acc, vel, disp, info, sets = [], [], [], [], []
    for r, a in used:
        sign = -1.0 if (a == "z" and _DOWN.match(re.split(r"[_\s\[(]", r.component.strip())[0])) else 1.0
        g = process(sign * np.asarray(r.accel[i0 : i0 + n]), dt, settings)
        acc.append(g.accel)
        vel.append(g.vel)
        disp.append(g.disp)
        info.append(
            {
                "file": r.source,
                "component": r.component,
                "axis": a,
                "units": r.units,
                "sign": sign,
                "description": r.description,
                "dt_s": r.dt,
                "npts": r.n,
            }
        )
        sets.append(g.settings)
    return RecordMotion(
        t=dt * np.arange(n),
        t0=t0,
        dt=dt,
        axes=tuple(a for _, a in used),
        accel=np.column_stack(acc),
        vel=np.column_stack(vel),
        disp=np.column_stack(disp),
        components=info,
        settings=sets,
    )


# --------------------------------------------------------------------------- home pose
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


def _kinematic_ok(model: Model, limits: Limits, ik: IKResult, ik_cond_max: float) -> np.ndarray:
    """(N,) samples of an IK result within the kinematic limits (range, stroke, cone, DK margin, IK)."""
    a = _wrap(ik.alpha, np.full(3, math.pi / 2))
    ok = ik.converged & np.all(np.isfinite(a), axis=1) & (ik.cond <= ik_cond_max)
    if limits.alpha_min is not None:
        ok &= np.all(a >= limits.alpha_min, axis=1)
    if limits.alpha_max is not None:
        ok &= np.all(a <= limits.alpha_max, axis=1)
    dk = model.direct(np.nan_to_num(a, nan=math.pi / 2))
    ok &= np.min(dk["margin"], axis=1) >= (limits.dk_margin or 0.0)
    if limits.stroke is not None:
        ok &= np.all(np.abs(dk["s"]) <= limits.stroke, axis=1)
    if limits.cone is not None:
        ok &= np.arccos(np.clip(dk["R"][:, 2, 2], -1, 1)) <= limits.cone
    return ok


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
        return _kinematic_ok(model, limits, ik, ik_cond_max), ik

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
            f"home_alpha_deg: {np.degrees(alpha).round(4).tolist()} deg is not an assembly of the mechanism "
            f"(direct-kinematics margin {margin:.3g})"
        )
    lo = -math.inf if limits.alpha_min is None else limits.alpha_min
    hi = math.inf if limits.alpha_max is None else limits.alpha_max
    if np.any(alpha < lo) or np.any(alpha > hi):
        raise InputError(
            f"home_alpha_deg: {np.degrees(alpha).round(4).tolist()} deg is outside the crank range "
            f"{math.degrees(lo):g} .. {math.degrees(hi):g} deg"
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


# --------------------------------------------------------------------------- platform target
def _return_ramp(
    dt: float, d: np.ndarray, v: np.ndarray, a: np.ndarray, peaks: np.ndarray, time_scale: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Quintic per axis from (d, v, a) to rest at 0 (home).

    Duration: the shortest of 0.5, 1, 2, ... 32 s of record time (times the time
    scale) whose peak |accel| stays within max(10 % of the record's peak, |a|), its
    peak |vel| within max(record peak, |v|) and its peak |disp| within
    max(record peak, |d|), per axis (``peaks``: (3, m) record peaks of disp, vel,
    accel); when none does, the one closest to those bounds. The bounds scale with the
    record, so the ramp's length in samples does not change with the scales.

    Returns
    -------
    disp, vel, accel : (k, m) samples after the last record sample; duration (s).
    """
    allowed = np.vstack([np.maximum(peaks[0], np.abs(d)), np.maximum(peaks[1], np.abs(v)),
                         np.maximum(0.1 * peaks[2], np.abs(a))])  # fmt: skip
    allowed = np.where(allowed > 0, allowed, 1e-300)
    best = None
    for rec_s in (0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0):
        T = rec_s * time_scale
        k = max(2, int(math.ceil(T / dt)))
        T = k * dt
        tau = dt * np.arange(1, k + 1)[:, None]
        # c3..c5 of d + v t + a/2 t^2 + c3 t^3 + c4 t^4 + c5 t^5 with d = v = a = 0 at T
        m = np.array([[T**3, T**4, T**5], [3 * T**2, 4 * T**3, 5 * T**4], [6 * T, 12 * T**2, 20 * T**3]])
        rhs = -np.vstack([d + v * T + a * T**2 / 2, v + a * T, a])
        c3, c4, c5 = np.linalg.solve(m, rhs)
        dd = d + v * tau + a / 2 * tau**2 + c3 * tau**3 + c4 * tau**4 + c5 * tau**5
        vv = v + a * tau + 3 * c3 * tau**2 + 4 * c4 * tau**3 + 5 * c5 * tau**4
        aa = a + 6 * c3 * tau + 12 * c4 * tau**2 + 20 * c5 * tau**3
        used = np.vstack([np.max(np.abs(x), axis=0) for x in (dd, vv, aa)])
        score = float(np.max(used / allowed))
        if best is None or score < best[0] - 1e-12:
            best = (score, dd, vv, aa, T)
        if score <= 1.0 + 1e-9:
            break
    _, dd, vv, aa, T = best
    dd[-1], vv[-1], aa[-1] = 0.0, 0.0, 0.0  # exactly at rest at home (round-off of the solve)
    return dd, vv, aa, T


def to_platform(
    motion: RecordMotion,
    similitude: Similitude,
    home: HomeChoice,
    *,
    rate_hz: float | None = None,
    ramp: bool = True,
) -> PlatformTarget:
    """Scale a processed record to table time and put it on the platform about home.

    Parameters
    ----------
    motion : processed record (record time).
    similitude : length / time (or amplitude) scales.
    home : home pose.
    rate_hz : solve rate in table time (Hz); default the record's own samples
        (step dt * time_scale).
    ramp : append the return ramp to rest at home when needed (see module notes).

    Returns
    -------
    PlatformTarget in table time; ``t_record = t0 + t / time_scale`` on record rows,
    NaN on ramp rows.
    """
    similitude.validate()
    f = similitude.factors()
    T, L = f["time"], f["length"]
    t = motion.t * T
    disp = motion.disp * L
    vel = motion.vel * f["velocity"]
    acc = motion.accel * f["acceleration"]
    if rate_hz is not None:
        if not (isinstance(rate_hz, (int, float)) and math.isfinite(rate_hz) and rate_hz > 0):
            raise InputError(f"rate_hz: expected a positive rate in Hz, got {rate_hz!r}")
        if (t[-1] - t[0]) * rate_hz < 3:
            raise InputError(
                f"rate_hz: {rate_hz:g} Hz gives fewer than 4 samples over the {t[-1]:.4g} s of table time"
            )
        cols = []
        for x in (disp, vel, acc):
            out = []
            for j in range(x.shape[1]):
                tn, xn = resample(t, x[:, j], rate_hz)
                out.append(xn)
            cols.append(np.column_stack(out))
        t = tn
        disp, vel, acc = cols
        disp[0], vel[0] = 0.0, 0.0  # the processed record starts at rest; resampling keeps it there
    t_record = motion.t0 + t / T
    dt = float(t[1] - t[0])
    ramp_info: dict[str, Any] = {"added": False}
    if ramp:
        d1, v1, a1 = disp[-1], vel[-1], acc[-1]
        if np.any(np.abs(d1) > 1e-6) or np.any(np.abs(v1) > 1e-6) or np.any(np.abs(a1) > 1e-4):
            peaks = np.vstack([np.max(np.abs(x), axis=0) for x in (disp, vel, acc)])
            dd, vv, aa, dur = _return_ramp(dt, d1, v1, a1, peaks, T)
            k = dd.shape[0]
            t = np.concatenate([t, t[-1] + dt * np.arange(1, k + 1)])
            disp, vel, acc = np.vstack([disp, dd]), np.vstack([vel, vv]), np.vstack([acc, aa])
            t_record = np.concatenate([t_record, np.full(k, np.nan)])
            ramp_info = {
                "added": True,
                "duration_s": dur,
                "samples": k,
                "from": {"disp_m": d1.tolist(), "vel_mps": v1.tolist(), "accel_mps2": a1.tolist()},
                "law": "quintic to rest at home",
            }
    info = {
        "components": motion.components,
        "processing": motion.settings,
        "similitude": similitude.to_dict(),
        "home": home.to_dict(),
        "ramp": ramp_info,
        "record_window_s": [motion.t0, motion.t0 + motion.t[-1]],
        "rate_hz": rate_hz if rate_hz is not None else 1.0 / dt,
        "grid": "resampled" if rate_hz is not None else "record samples",
    }
    return PlatformTarget(
        t=t - t[0],
        axes=motion.axes,
        disp=disp,
        vel=vel,
        accel=acc,
        home_alpha=np.asarray(home.alpha, float),
        home_pose=np.asarray(home.pose, float),
        t_record=t_record,
        time_scale=T,
        length_scale=L,
        info=info,
    )


def build_target(
    records: Sequence[Record],
    axes: Sequence[str | None] | str | None,
    similitude: Similitude,
    processing: dict | None,
    home: np.ndarray | None,
    model: Model,
    limits: Limits,
    rate_hz: float | None = None,
    *,
    window_s: tuple[float, float] | None = None,
    ramp: bool = True,
    ik_cond_max: float = IK_COND_MAX,
) -> PlatformTarget:
    """Records -> PlatformTarget in one call (:func:`prepare`, :func:`choose_home`, :func:`to_platform`).

    Parameters
    ----------
    records, axes, processing, window_s : see :func:`prepare`.
    similitude : scales to table time.
    home : (3,) home crank angles (rad), or None for :func:`choose_home`.
    model, limits : the model and limits the home must respect.
    rate_hz, ramp : see :func:`to_platform`.
    """
    motion = prepare(records, axes, processing, window_s)
    h = resolve_home(motion, model, limits, home, ik_cond_max)
    return to_platform(motion, similitude, h, rate_hz=rate_hz, ramp=ramp)


def resolve_home(
    motion: RecordMotion, model: Model, limits: Limits, home: np.ndarray | None, ik_cond_max: float = IK_COND_MAX
) -> HomeChoice:
    """The user's home (rad) checked, or the default from :func:`choose_home` weighted by the record's peaks."""
    if home is not None:
        return home_from_alpha(model, limits, home, motion.axes, "user", ik_cond_max)
    demand = {a: p["disp_m"] for a, p in motion.peaks().items()}
    return choose_home(model, limits, motion.axes, demand, ik_cond_max=ik_cond_max)


# --------------------------------------------------------------------------- check
_RATES: weakref.WeakKeyDictionary[Model, dict] = weakref.WeakKeyDictionary()


def _rates(model: Model, n: int) -> ca.Function:
    """Mapped Function (alpha, v, a) -> (alpha_dot, alpha_ddot) by the exact IK Jacobian, built once per model."""
    cache = _RATES.setdefault(model, {})
    if "f" not in cache:
        alpha, v, a, u = (ca.SX.sym(s, 3) for s in ("alpha", "v", "a", "u"))
        p = direct_kinematics(model.robot, alpha)["pose"][:3]
        jac = ca.jacobian(p, alpha)
        ad = ca.solve(jac, v)
        # Jdot u = d/dt(J u) at fixed u: jtimes of J u along u (AD, not by hand).
        bias = ca.jtimes(ca.mtimes(jac, u), alpha, u)
        add = ca.solve(jac, a - ca.substitute(bias, u, ad))
        cache["f"] = ca.Function("ik_rates", [alpha, v, a], [ad, add], ["alpha", "v", "a"], ["alpha_dot", "alpha_ddot"])
    if n not in cache:
        cache[n] = cache["f"].map(n, "serial")
    return cache[n]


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


@dataclass
class QuakeCheck:
    """Result of :func:`check`.

    Attributes
    ----------
    target : the target checked.
    limits : the limits used.
    ik : IK result on every sample.
    alpha, alpha_dot, alpha_ddot : (N, 3) crank motion on every sample (NaN where the IK failed).
    valid : (N,) samples where the IK converged and the pose is real (evaluated).
    evaluation : model evaluation of the valid samples (None if there are none).
    checks : every limit (LimitCheck) on the valid samples, plus "ik" and "ik_cond".
    violations : the violated ones, worst first, with intervals and sentences.
    parasitic : per rotation angle (theta, phi, psi) its deviation from home: peak, RMS (deg).
    ik_cond_max : the IK conditioning bound used.
    attempted : (N,) samples the IK was run on (False after too many IK failures).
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


def _wrap(alpha: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Angles (rad) shifted by whole turns into ref +- pi."""
    return ref + np.mod(alpha - ref + math.pi, 2 * math.pi) - math.pi


def _chunked_ik(
    model: Model, pos: np.ndarray, alpha0: np.ndarray, max_failures: int | None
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
        if max_failures is not None and failures > max_failures:
            break
    return IKResult(alpha, res, cond, conv), attempted


def check(
    target: PlatformTarget,
    model: Model,
    limits: Limits,
    *,
    ik_cond_max: float = IK_COND_MAX,
    max_failures: int | None = MAX_IK_FAILURES,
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

    Returns
    -------
    QuakeCheck; ``feasible`` is False if any limit is exceeded (beyond 0.1 %) or
    the IK fails anywhere ("ik": no pose reaches the target; "ik_cond": too close
    to the alpha = 90 deg singularity).
    """
    n = len(target.t)
    ik, attempted = _chunked_ik(model, target.positions(), target.home_alpha, max_failures)
    # Newton may land on the same pose with a crank turned by whole turns (the DK is
    # 2 pi periodic); report the angle nearest home, the one the crank can have.
    wrapped = _wrap(ik.alpha, target.home_alpha)
    ik = IKResult(wrapped, ik.residual, ik.cond, ik.converged)
    alpha = np.where(ik.converged[:, None], wrapped, np.nan)
    vel = np.zeros((n, 3))
    acc = np.zeros((n, 3))
    vel[:, target.axis_index] = target.vel
    acc[:, target.axis_index] = target.accel
    rates = _rates(model, n)(np.nan_to_num(alpha, nan=1.0).T, vel.T, acc.T)
    ad, add = (np.array(r).T for r in rates)
    finite = np.all(np.isfinite(alpha) & np.isfinite(ad) & np.isfinite(add), axis=1)
    valid = ik.converged & finite
    if valid.any():
        margin = model.direct(alpha[valid])["margin"]
        vi = np.flatnonzero(valid)
        valid[vi[np.min(margin, axis=1) <= 0]] = False
    ad = np.where(valid[:, None], ad, np.nan)
    add = np.where(valid[:, None], add, np.nan)
    idx = np.flatnonzero(valid)
    ev = None
    checks: list[LimitCheck] = []
    if idx.size:
        ev = model.evaluate(Trajectory(target.t[idx], alpha[idx], ad[idx], add[idx]))
        checks = check_limits(ev, limits)
    checks += _ik_checks(target, ik, valid, ik_cond_max)
    viols = _violations(target, checks, ev, limits, idx, ik, valid, ik_cond_max, attempted)
    par = _parasitic(target, ev, idx)
    return QuakeCheck(target, limits, ik, alpha, ad, add, valid, ev, checks, viols, par, ik_cond_max, attempted)


def _ik_checks(target: PlatformTarget, ik: IKResult, valid: np.ndarray, ik_cond_max: float) -> list[LimitCheck]:
    t = target.t
    res = np.where(np.isfinite(ik.residual), ik.residual, np.inf)
    bad = np.flatnonzero(~valid)
    # Worst sample: the first failure (what follows it is not meaningful), else the largest residual.
    i = int(bad[0]) if bad.size else int(np.argmax(res))
    peak = float(res[i])
    lim = 1e-9  # m: the IK must reproduce the target displacement to this
    out = [
        LimitCheck(
            "ik", None, peak, lim, lim - peak, (lim - peak) / lim if math.isfinite(peak) else -math.inf,
            float(t[i]), "m", "inverse-kinematics residual", i,
        )
    ]  # fmt: skip
    cond = np.where(ik.converged, ik.cond, np.nan)
    if np.isfinite(cond).any():
        j = int(np.nanargmax(cond))
        c = float(cond[j])
        out.append(
            LimitCheck(
                "ik_cond", None, c, ik_cond_max, ik_cond_max - c, (ik_cond_max - c) / ik_cond_max,
                float(t[j]), "", "condition number of the IK Jacobian", j,
            )
        )  # fmt: skip
    return out


def _limit_mask(c: LimitCheck, ev: Evaluation, limits: Limits) -> np.ndarray:
    """(n_valid,) samples where the limit of check ``c`` is exceeded beyond the 0.1 % tolerance."""
    k = (c.crank or 1) - 1
    up = 1.0 + _REL_TOL
    if c.name == "torque":
        return np.abs(ev.tau[:, k]) > limits.torque * up
    if c.name == "speed":
        return np.abs(ev.traj.alpha_dot[:, k]) > limits.speed * up
    if c.name == "accel":
        return np.abs(ev.traj.alpha_ddot[:, k]) > limits.accel * up
    if c.name == "torque_speed":
        r = np.abs(ev.tau[:, k]) / limits.stall_torque + np.abs(ev.traj.alpha_dot[:, k]) / limits.no_load_speed
        return r > up
    if c.name == "stroke":
        return np.abs(ev.s[:, k]) > limits.stroke * up
    if c.name == "torque_rate":
        return np.abs(_ddt(ev.tau, ev.t)[:, k]) > limits.torque_rate * up
    if c.name == "jerk":
        return np.abs(_ddt(ev.traj.alpha_ddot, ev.t)[:, k]) > limits.jerk * up
    if c.name == "crank_range":
        a = ev.traj.alpha[:, k] / DEG
        m = np.zeros(a.shape, bool)
        if limits.alpha_max is not None:
            hi = limits.alpha_max / DEG
            m |= a > hi + _REL_TOL * abs(hi)
        if limits.alpha_min is not None:
            lo = limits.alpha_min / DEG
            m |= a < lo - _REL_TOL * abs(lo)
        return m
    if c.name == "cone":
        return ev.cone > limits.cone * up
    if c.name == "dk_margin":
        return np.min(ev.margin, axis=1) < limits.dk_margin * (1.0 - _REL_TOL)
    if c.name == "cond":
        return ev.cond > limits.cond_max * up
    m = np.zeros(ev.t.shape, bool)
    m[c.index] = True
    return m


def _ddt(x: np.ndarray, t: np.ndarray) -> np.ndarray:
    return np.gradient(x, t, axis=0) if len(t) >= 3 else np.zeros_like(x)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Contiguous True runs of a boolean array as inclusive (start, end) index pairs."""
    if not mask.any():
        return []
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1) - 1
    return list(zip(starts.tolist(), ends.tolist(), strict=True))


def _violations(
    target: PlatformTarget,
    checks: list[LimitCheck],
    ev: Evaluation | None,
    limits: Limits,
    idx: np.ndarray,
    ik: IKResult,
    valid: np.ndarray,
    ik_cond_max: float,
    attempted: np.ndarray,
) -> list[Violation]:
    n = len(target.t)
    out = []
    for c in checks:
        if c.ok:
            continue
        full = np.zeros(n, bool)
        if c.name == "ik":
            full = ~valid & attempted
            worst = c.index
        elif c.name == "ik_cond":
            full = ik.converged & (ik.cond > ik_cond_max * (1 + _REL_TOL))
            worst = c.index
        else:
            assert ev is not None
            full[idx] = _limit_mask(c, ev, limits)
            worst = int(idx[c.index])
            full[worst] = True
        runs = _runs(full)
        sentence = _sentence(c, target.t, target.t_record, runs, worst, ik.residual)
        if c.name == "ik" and not attempted.all():
            stop = int(np.flatnonzero(~attempted)[0])
            sentence += (
                f"; the check stopped after {int(np.count_nonzero(full))} failed IK samples, the motion after "
                f"t = {_fmt_t(target.t[stop])} s was not checked"
            )
        out.append(Violation(c, runs, worst, sentence))
    return sorted(out, key=lambda v: v.check.margin_rel)


def _fmt_t(x: float) -> str:
    return f"{x:.4g}"


def _sentence(
    c: LimitCheck,
    t: np.ndarray,
    t_record: np.ndarray,
    runs: list[tuple[int, int]],
    worst: int,
    residual: np.ndarray | None = None,
) -> str:
    """E.g. 'torque of crank 2 exceeds 1.5 N m by 18 % from t = 4.31 s to 4.36 s (record time 19.3 s)'.

    ``t``, ``t_record`` : (N,) table and record time of the samples; ``runs`` the
    violation intervals (sample indices); ``worst`` the worst sample.
    """
    unit = f" {c.unit}" if c.unit else ""
    run = next((r for r in runs if r[0] <= worst <= r[1]), (worst, worst))
    a, b = t[run[0]], t[run[1]]
    span = f"at t = {_fmt_t(a)} s" if run[0] == run[1] else f"from t = {_fmt_t(a)} s to {_fmt_t(b)} s"
    rec = t_record[worst]
    where = f"(record time {_fmt_t(rec)} s)" if math.isfinite(rec) else "(on the return ramp to home)"
    if c.name == "ik":
        res = residual[worst] if residual is not None else math.inf
        miss = f"misses by {res * 1e3:.3g} mm" if math.isfinite(res) else "has no solution"
        what = f"inverse kinematics {miss}: no pose of the mechanism reaches the target"
    elif c.name == "dk_margin":
        what = f"{c.label} falls to {c.peak:.3g} (needs >= {c.limit:.3g})"
    elif c.name == "crank_range" and "(min)" in c.label:
        what = f"{c.label.replace(' (min)', '')} goes below {c.limit:.4g}{unit} (to {c.peak:.4g}{unit})"
    elif c.name == "crank_range":
        what = f"{c.label.replace(' (max)', '')} goes above {c.limit:.4g}{unit} (to {c.peak:.4g}{unit})"
    else:
        what = f"{c.label} exceeds {c.limit:.4g}{unit} by {-c.margin_rel * 100:.3g} %"
    s = f"{what} {span} {where}"
    others = [r for r in runs if r != run]
    if others:
        s += (
            f"; {len(others)} more interval{'s' if len(others) > 1 else ''} between t = "
            f"{_fmt_t(t[runs[0][0]])} s and {_fmt_t(t[runs[-1][1]])} s"
        )
    return s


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
    out = []
    for c in checks:
        if c.ok:
            continue
        mask = _limit_mask(c, ev, limits)
        mask[c.index] = True
        runs = _runs(mask)
        out.append(Violation(c, runs, c.index, _sentence(c, ev.t, t_record, runs, c.index)))
    return sorted(out, key=lambda v: v.check.margin_rel)


def _parasitic(target: PlatformTarget, ev: Evaluation | None, idx: np.ndarray) -> dict[str, dict[str, float]]:
    out = {}
    for j, name in enumerate(("theta", "phi", "psi")):
        home = math.degrees(target.home_pose[3 + j])
        if ev is None:
            out[f"{name}_deg"] = {"home": home, "peak": math.nan, "rms": math.nan, "t_s": math.nan}
            continue
        dev = np.degrees(ev.pose[:, 3 + j] - target.home_pose[3 + j])
        i = int(np.argmax(np.abs(dev)))
        out[f"{name}_deg"] = {
            "home": home,
            "peak": float(abs(dev[i])),
            "rms": float(np.sqrt(np.mean(dev**2))),
            "t_s": float(ev.t[i]),
            "t_record_s": float(target.t_record[idx[i]]),
        }
    return out


# --------------------------------------------------------------------------- report
def _entry(c: LimitCheck, t_record: np.ndarray, idx_full: int) -> dict:
    tr = float(t_record[idx_full]) if 0 <= idx_full < len(t_record) else math.nan
    return {
        "checked": True,
        "peak": c.peak,
        "limit": c.limit,
        "margin": c.margin,
        "margin_rel": c.margin_rel,
        "t_s": c.t_s,
        "t_record_s": tr if math.isfinite(tr) else None,
        "crank": c.crank,
        "unit": c.unit,
        "label": c.label,
        "ok": c.ok,
    }


def limits_report(qc: QuakeCheck) -> dict[str, dict]:
    """Per limit name: the worst crank's entry (peak, limit, margin, t_s, t_record_s, crank) plus ``per_crank``.

    Limits that are not set are listed with ``checked: false`` and the peak the
    motion reaches, so the report shows every quantity a limit could bound.
    """
    idx = np.flatnonzero(qc.valid)
    by: dict[str, list[LimitCheck]] = {}
    for c in qc.checks:
        by.setdefault(c.name, []).append(c)
    out: dict[str, dict] = {}
    for name, cs in by.items():
        full = [c.index if name in ("ik", "ik_cond") else int(idx[c.index]) for c in cs]
        worst = min(range(len(cs)), key=lambda i: cs[i].margin_rel)
        e = _entry(cs[worst], qc.target.t_record, full[worst])
        if len(cs) > 1 or cs[0].crank is not None:
            e["per_crank"] = [_entry(c, qc.target.t_record, f) for c, f in zip(cs, full, strict=True)]
        out[name] = e
    ev = qc.evaluation
    if ev is not None:
        peaks = {
            "torque": (np.abs(ev.tau), "N m", 1.0),
            "speed": (np.abs(ev.traj.alpha_dot), "deg/s", DEG),
            "accel": (np.abs(ev.traj.alpha_ddot), "deg/s^2", DEG),
            "stroke": (np.abs(ev.s), "m", 1.0),
            "cone": (ev.cone[:, None], "deg", DEG),
            "cond": (ev.cond[:, None], "", 1.0),
        }
        for name, (v, unit, f) in peaks.items():
            if name in out:
                continue
            i, k = np.unravel_index(int(np.argmax(v)), v.shape)
            out[name] = {
                "checked": False,
                "peak": float(v[i, k] / f),
                "limit": None,
                "margin": None,
                "t_s": float(ev.t[i]),
                "t_record_s": _finite_or_none(qc.target.t_record[idx[i]]),
                "crank": int(k) + 1 if v.shape[1] == 3 else None,
                "unit": unit,
            }
        if "crank_range" not in out:
            a = np.degrees(ev.traj.alpha)
            out["crank_range"] = {"checked": False, "limit": None, "min_deg": float(a.min()), "max_deg": float(a.max())}
    return out


def _finite_or_none(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def check_report(qc: QuakeCheck) -> dict:
    """The check's part of report.json: feasible, verdict, limits, parasitic rotation, target summary."""
    tg = qc.target
    rec = np.isfinite(tg.t_record)
    peaks = {
        a: {
            "disp_m": float(np.max(np.abs(tg.disp[:, j]))),
            "vel_mps": float(np.max(np.abs(tg.vel[:, j]))),
            "accel_mps2": float(np.max(np.abs(tg.accel[:, j]))),
        }
        for j, a in enumerate(tg.axes)
    }
    return {
        "feasible": qc.feasible,
        "verdict": qc.verdict,
        "violations": [
            {
                "limit": v.check.name,
                "crank": v.check.crank,
                "sentence": v.sentence,
                "intervals_s": [[float(tg.t[a]), float(tg.t[b])] for a, b in v.intervals],
                "intervals_record_s": [
                    [_finite_or_none(tg.t_record[a]), _finite_or_none(tg.t_record[b])] for a, b in v.intervals
                ],
            }
            for v in qc.violations
        ],
        "limits": limits_report(qc),
        "ik": {
            "samples": int(len(tg.t)),
            "converged": int(np.count_nonzero(qc.ik.converged)),
            "max_residual_m": float(np.max(qc.ik.residual)),
            "max_cond": float(np.nanmax(np.where(qc.ik.converged, qc.ik.cond, np.nan)))
            if qc.ik.converged.any()
            else None,
            "cond_max": qc.ik_cond_max,
            "tol_m": IK_TOL,
        },
        "parasitic_rotation": qc.parasitic,
        "target": {
            "axes": list(tg.axes),
            "samples": int(len(tg.t)),
            "duration_s": float(tg.t[-1]),
            "record_samples": int(np.count_nonzero(rec)),
            "dt_s": tg.dt,
            "time_scale": tg.time_scale,
            "length_scale": tg.length_scale,
            "peaks_table": peaks,
        },
    }


# --------------------------------------------------------------------------- scale searches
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

    def to_dict(self) -> dict:
        """JSON-friendly copy."""
        return {
            "value": self.value,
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
) -> tuple[float, float, str | None]:
    """Shrink a (feasible, infeasible) bracket of a scale to a relative width ``tol``.

    Secant steps (regula falsi) on the margin of the limit that fails at the
    infeasible end, in a variable ``phi(scale)`` where that margin is nearly linear
    (the length scale itself; 1 / T^2 for a time scale, as inertial torques go), each
    followed by a probe just across the estimate (0.9 tol away) that closes the
    bracket when the estimate is good. Bisection in log scale whenever the margin is
    not usable (IK failure is not a smooth measure) or a probe failed to close.
    """
    probe, last_ok = False, True
    while max(good.scale, bad.scale) / min(good.scale, bad.scale) > 1.0 + tol:
        lo, hi = min(good.scale, bad.scale), max(good.scale, bad.scale)
        key = bad.worst_key
        gg, gb = good.margins.get(key, math.nan), bad.margins.get(key, math.nan)
        usable = (
            key is not None and key[0] not in ("ik", "ik_cond", "dk_margin", "cond")
            and math.isfinite(gg) and math.isfinite(gb) and gg > -_REL_TOL > gb > -10.0
        )  # fmt: skip
        step = 1.0 + 0.9 * tol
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
            pr = pg + (pb - pg) * (gg + _REL_TOL) / (gg - gb)  # root of margin + 0.1 % = 0
            x = _phi_inverse(phi, pr, lo, hi)
            x = min(max(x, lo * (1 + 0.45 * tol)), hi / (1 + 0.45 * tol))
            probe = True
        else:
            x = math.sqrt(lo * hi)
        tr = feasible(x)
        trials.append(tr.to_dict())
        last_ok = tr.ok
        if tr.ok:
            good = tr
        else:
            bad = tr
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


def _feasibility(
    motion: RecordMotion,
    model: Model,
    limits: Limits,
    home: HomeChoice,
    sim_of: Callable[[float], Similitude],
    rate_hz: float | None,
    ramp: bool,
    ik_cond_max: float,
) -> Callable[[float], _Trial]:
    def f(s: float) -> _Trial:
        tg = to_platform(motion, sim_of(s), home, rate_hz=rate_hz, ramp=ramp)
        # Only the verdict is needed: stop the IK at the first failing chunk.
        qc = check(tg, model, limits, ik_cond_max=ik_cond_max, max_failures=0)
        v = qc.violations[0] if qc.violations else None
        key = (v.check.name, v.check.crank) if v else None
        return _Trial(s, qc.feasible, v.sentence if v else None, key, _margins(qc))

    return f


def max_length_scale(
    motion: RecordMotion,
    model: Model,
    limits: Limits,
    home: HomeChoice,
    *,
    time_scale: float | None = None,
    rate_hz: float | None = None,
    ramp: bool = True,
    tol: float = SCALE_TOL,
    scale_range: tuple[float, float] = L_RANGE,
    ik_cond_max: float = IK_COND_MAX,
) -> ScaleSearch:
    """The largest length scale at which the record is feasible.

    The time scale follows the user's rule: sqrt(L) (similitude keeping
    accelerations) when ``time_scale`` is None, else that fixed value. Scales
    ``scale_range[0] * 10^k`` are tried upwards until one is infeasible, then the
    bracket is bisected geometrically to a relative width ``tol``. The verdict is
    assumed monotone in L (larger motions are harder).

    Returns
    -------
    ScaleSearch; value None with the reason when even the smallest scale is infeasible.
    """
    rule = "time_scale = sqrt(length_scale)" if time_scale is None else f"time_scale = {time_scale:g} (fixed)"

    def sim_of(L: float) -> Similitude:
        return Similitude(length_scale=L, time_scale=time_scale)

    feas = _feasibility(motion, model, limits, home, sim_of, rate_hz, ramp, ik_cond_max)
    lo, hi = scale_range
    trials: list[dict] = []
    grid = lo * 10.0 ** np.arange(0, int(round(math.log10(hi / lo))) + 1)
    last_good: _Trial | None = None
    for L in grid:
        tr = feas(float(L))
        ok, worst = tr.ok, tr.worst
        trials.append(tr.to_dict())
        if not ok:
            if last_good is None:
                T = math.sqrt(L) if time_scale is None else time_scale
                # Would a slow motion (accelerations near zero) at this tiny L pass? Tells
                # inertial from static causes (e.g. the weight alone at home over the torque limit).
                slow = _feasibility(
                    motion, model, limits, home, lambda s, L0=float(L): Similitude(length_scale=L0, time_scale=s),
                    rate_hz, ramp, ik_cond_max,
                )(T_RANGE[1])  # fmt: skip
                trials.append({**slow.to_dict(), "scale": float(L), "time_scale": T_RANGE[1]})
                if not slow.ok:
                    why = (
                        f"infeasible at every length scale and time scale: even at L = {L:g} and a slow time scale "
                        f"{T_RANGE[1]:g} (accelerations near zero) {slow.worst}; the limits are not met at rest near "
                        "home (e.g. the weight alone); change the home pose or the limits"
                    )
                elif time_scale is None:
                    why = (
                        f"infeasible at every length scale: even at L = {L:g} (time scale {T:.3g}) {worst}. "
                        "Under similitude with time scale sqrt(L) the table's accelerations equal the record's at "
                        "every L, so the inertial torques do not shrink with L; only a slower time scale helps "
                        "(see min_time_scale)"
                    )
                else:
                    why = f"infeasible at every length scale: even at L = {L:g} (time scale {T:.3g}) {worst}"
                return ScaleSearch("length_scale", None, why, rule, tol, float(L), worst, trials)
            good, bad, binding = _bisect(feas, last_good, tr, tol, trials)
            return ScaleSearch("length_scale", good, None, rule, tol, bad, binding or worst, trials)
        last_good = tr
    return ScaleSearch(
        "length_scale", float(grid[-1]), f"feasible at every length scale tried, up to {grid[-1]:g}",
        rule, tol, None, None, trials,
    )  # fmt: skip


def min_time_scale(
    motion: RecordMotion,
    model: Model,
    limits: Limits,
    home: HomeChoice,
    *,
    length_scale: float,
    rate_hz: float | None = None,
    ramp: bool = True,
    tol: float = SCALE_TOL,
    scale_range: tuple[float, float] = T_RANGE,
    ik_cond_max: float = IK_COND_MAX,
) -> ScaleSearch:
    """The smallest (fastest) time scale at which the record stays feasible at length scale L.

    Time scales ``scale_range[1] / 10^k`` are tried downwards until one is
    infeasible, then the bracket is bisected geometrically to a relative width
    ``tol``. A larger time scale is slower: velocities shrink as 1/T and
    accelerations as 1/T^2, displacements do not change.

    Returns
    -------
    ScaleSearch; value None with the reason when even the slowest time scale is
    infeasible (the displacements alone exceed a limit).
    """
    rule = f"length_scale = {length_scale:g} (fixed)"

    def sim_of(T: float) -> Similitude:
        return Similitude(length_scale=length_scale, time_scale=T)

    feas = _feasibility(motion, model, limits, home, sim_of, rate_hz, ramp, ik_cond_max)
    lo, hi = scale_range
    trials: list[dict] = []
    grid = hi / 10.0 ** np.arange(0, int(round(math.log10(hi / lo))) + 1)
    last_good: _Trial | None = None
    for T in grid:
        tr = feas(float(T))
        ok, worst = tr.ok, tr.worst
        trials.append(tr.to_dict())
        if not ok:
            if last_good is None:
                why = (
                    f"infeasible at every time scale: even at T = {T:g} (slow motion, accelerations near zero) "
                    f"{worst}. The displacements at length scale {length_scale:g} alone exceed a limit; only a "
                    "smaller length scale helps"
                )
                return ScaleSearch("time_scale", None, why, rule, tol, float(T), worst, trials)
            good, bad, binding = _bisect(feas, last_good, tr, tol, trials, phi=lambda T: 1.0 / T**2)
            return ScaleSearch("time_scale", good, None, rule, tol, bad, binding or worst, trials)
        last_good = tr
    return ScaleSearch(
        "time_scale", float(grid[-1]), f"feasible at every time scale tried, down to {grid[-1]:g}",
        rule, tol, None, None, trials,
    )  # fmt: skip


