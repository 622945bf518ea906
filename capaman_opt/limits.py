"""The limits a motion must respect (MODEL.md section 9), in one place.

``Limits`` holds the bounds in SI (each optional); ``check(evaluation, limits)``
evaluates every one of them on every sample of an ``Evaluation`` and returns a
``LimitCheck`` per limit and crank: its worst value, the bound, the margin and
the time of the worst sample, in the user's units (deg, deg/s, N m, m). The
same definitions feed the optimisers (``timing``, ``quake``), so a limit means
one thing everywhere.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from capaman_opt.errors import InputError
from capaman_opt.model.model import Evaluation

DEG = math.pi / 180.0


@dataclass(frozen=True)
class Limits:
    """Actuator and joint limits, SI. ``None`` means not imposed.

    Attributes
    ----------
    torque : |tau_k| bound (N m).
    speed : |alpha_dot_k| bound (rad/s).
    accel : |alpha_ddot_k| bound (rad/s^2).
    stall_torque, no_load_speed : motor torque-speed line
        |tau|/stall_torque + |alpha_dot|/no_load_speed <= 1 (N m, rad/s).
    alpha_min, alpha_max : crank range (rad).
    stroke : |s_k| bound (m).
    cone : spherical-joint cone half angle (rad): angle between rod and platform normal.
    dk_margin : least DK validity margin (dimensionless, > 0; default 1e-3).
    cond_max : bound on the condition number of the 6x6 force system (force-singularity guard).
    torque_rate : |d tau_k / dt| bound (N m/s).
    jerk : |d^3 alpha_k / dt^3| bound (rad/s^3).
    """

    torque: float | None = None
    speed: float | None = None
    accel: float | None = None
    stall_torque: float | None = None
    no_load_speed: float | None = None
    alpha_min: float | None = None
    alpha_max: float | None = None
    stroke: float | None = None
    cone: float | None = None
    dk_margin: float | None = 1e-3
    cond_max: float | None = 1e4
    torque_rate: float | None = None
    jerk: float | None = None

    def __post_init__(self) -> None:
        for name, v in asdict(self).items():
            if v is None:
                continue
            if not math.isfinite(v):
                raise InputError(f"[limits] {FILE_KEYS[name][0]}: expected a finite number, got {v}")
            if name not in ("alpha_min", "alpha_max") and v <= 0:
                raise InputError(
                    f"[limits] {FILE_KEYS[name][0]}: expected a positive bound, got {v * (1 / FILE_KEYS[name][1])}"
                )
        if (self.stall_torque is None) != (self.no_load_speed is None):
            raise InputError("[limits] stall_torque_Nm and no_load_speed_degps: the torque-speed line needs both")
        if self.alpha_min is not None and self.alpha_max is not None and self.alpha_min >= self.alpha_max:
            raise InputError(
                f"[limits] alpha_min_deg = {math.degrees(self.alpha_min):g} must be below "
                f"alpha_max_deg = {math.degrees(self.alpha_max):g}"
            )

    def to_file_dict(self) -> dict:
        """The limits as problem-file keys (user units), omitting those not set."""
        out = {}
        for name, v in asdict(self).items():
            if v is not None:
                key, factor = FILE_KEYS[name]
                out[key] = v / factor
        return out

    @classmethod
    def from_file_dict(cls, d: dict) -> Limits:
        """Build from problem-file keys in user units (e.g. ``speed_degps``)."""
        kw = {}
        by_key = {k: (name, f) for name, (k, f) in FILE_KEYS.items()}
        for key, v in d.items():
            name, factor = by_key[key]
            kw[name] = None if v is None else float(v) * factor
        return cls(**kw)


# field -> (problem-file key, factor from file units to SI)
FILE_KEYS: dict[str, tuple[str, float]] = {
    "torque": ("torque_Nm", 1.0),
    "speed": ("speed_degps", DEG),
    "accel": ("accel_degps2", DEG),
    "stall_torque": ("stall_torque_Nm", 1.0),
    "no_load_speed": ("no_load_speed_degps", DEG),
    "alpha_min": ("alpha_min_deg", DEG),
    "alpha_max": ("alpha_max_deg", DEG),
    "stroke": ("stroke_m", 1.0),
    "cone": ("cone_deg", DEG),
    "dk_margin": ("dk_margin", 1.0),
    "cond_max": ("cond_max", 1.0),
    "torque_rate": ("torque_rate_Nmps", 1.0),
    "jerk": ("jerk_degps3", DEG),
}


@dataclass(frozen=True)
class LimitCheck:
    """One limit (for one crank, or for the platform) evaluated on a trajectory.

    Attributes
    ----------
    name : "torque", "speed", "accel", "torque_speed", "crank_range", "stroke",
        "cone", "dk_margin", "cond", "torque_rate", "jerk".
    crank : 1..3, or None for limits of the whole mechanism.
    peak : worst value over the samples, in ``unit``.
    limit : the bound, in ``unit``.
    margin : limit - peak (>= 0 when respected), in ``unit``; for lower bounds
        (dk_margin, alpha_min side of crank_range) it is oriented the same way.
    margin_rel : margin / |limit| (fraction).
    t_s : time of the worst sample (s).
    unit : "N m", "deg/s", ...
    label : words for the user ("torque of crank 2").
    """

    name: str
    crank: int | None
    peak: float
    limit: float
    margin: float
    margin_rel: float
    t_s: float
    unit: str
    label: str
    index: int

    @property
    def ok(self) -> bool:
        """True when respected within 0.1 % of the bound (the package's tolerance)."""
        return self.margin_rel >= -1e-3

    def to_dict(self) -> dict:
        """JSON-friendly dictionary."""
        d = asdict(self)
        d["ok"] = self.ok
        return d


def _upper(
    name: str, label: str, unit: str, value: np.ndarray, bound: float, t: np.ndarray, crank: int | None
) -> LimitCheck:
    i = int(np.argmax(value))
    peak = float(value[i])
    return LimitCheck(name, crank, peak, bound, bound - peak, (bound - peak) / abs(bound), float(t[i]), unit, label, i)


def check(
    ev: Evaluation, limits: Limits, *, jerk: np.ndarray | None = None, torque_rate: np.ndarray | None = None
) -> list[LimitCheck]:
    """Every limit that is set, evaluated on every sample.

    Parameters
    ----------
    ev : the evaluated trajectory.
    limits : bounds (SI).
    jerk, torque_rate : (N, 3) optional derivatives when the limits include them
        (rad/s^3, N m/s); by default estimated by finite differences.

    Returns
    -------
    One LimitCheck per limit and crank (crank-range per crank gives the side that
    is closest to its bound).
    """
    t = ev.t
    out: list[LimitCheck] = []
    per_crank = []
    if limits.torque is not None:
        per_crank.append(("torque", "torque", "N m", np.abs(ev.tau), limits.torque, 1.0))
    if limits.speed is not None:
        per_crank.append(("speed", "speed", "deg/s", np.abs(ev.traj.alpha_dot), limits.speed, DEG))
    if limits.accel is not None:
        per_crank.append(("accel", "acceleration", "deg/s^2", np.abs(ev.traj.alpha_ddot), limits.accel, DEG))
    if limits.stall_torque is not None and limits.no_load_speed is not None:
        ratio = np.abs(ev.tau) / limits.stall_torque + np.abs(ev.traj.alpha_dot) / limits.no_load_speed
        per_crank.append(("torque_speed", "torque-speed line use", "", ratio, 1.0, 1.0))
    if limits.stroke is not None:
        per_crank.append(("stroke", "stroke", "m", np.abs(ev.s), limits.stroke, 1.0))
    if limits.torque_rate is not None:
        tr = torque_rate if torque_rate is not None else _ddt(ev.tau, t)
        per_crank.append(("torque_rate", "torque rate", "N m/s", np.abs(tr), limits.torque_rate, 1.0))
    if limits.jerk is not None:
        j = jerk if jerk is not None else _ddt(ev.traj.alpha_ddot, t)
        per_crank.append(("jerk", "jerk", "deg/s^3", np.abs(j), limits.jerk, DEG))
    for name, words, unit, value, bound, factor in per_crank:
        for k in range(3):
            out.append(_upper(name, f"{words} of crank {k + 1}", unit, value[:, k] / factor, bound / factor, t, k + 1))
    if limits.alpha_min is not None or limits.alpha_max is not None:
        a = ev.traj.alpha / DEG
        for k in range(3):
            cands = []
            if limits.alpha_max is not None:
                cands.append(
                    _upper(
                        "crank_range", f"angle of crank {k + 1} (max)", "deg", a[:, k], limits.alpha_max / DEG, t, k + 1
                    )
                )
            if limits.alpha_min is not None:
                lo = _upper(
                    "crank_range", f"angle of crank {k + 1} (min)", "deg", -a[:, k], -limits.alpha_min / DEG, t, k + 1
                )
                # Report the lower side in plain numbers: peak is the least angle.
                cands.append(
                    LimitCheck(
                        lo.name,
                        lo.crank,
                        -lo.peak,
                        -lo.limit,
                        lo.margin,
                        lo.margin / max(abs(lo.limit), 1e-12),
                        lo.t_s,
                        lo.unit,
                        lo.label,
                        lo.index,
                    )
                )
            out.append(min(cands, key=lambda c: c.margin_rel))
    if limits.cone is not None:
        out.append(_upper("cone", "spherical-joint cone angle", "deg", ev.cone / DEG, limits.cone / DEG, t, None))
    if limits.dk_margin is not None:
        m = np.min(ev.margin, axis=1)
        i = int(np.argmin(m))
        mm = float(m[i]) - limits.dk_margin
        out.append(
            LimitCheck(
                "dk_margin",
                None,
                float(m[i]),
                limits.dk_margin,
                mm,
                mm / limits.dk_margin,
                float(t[i]),
                "",
                "direct-kinematics validity margin",
                i,
            )
        )
    if limits.cond_max is not None:
        out.append(_upper("cond", "condition number of the force system", "", ev.cond, limits.cond_max, t, None))
    return out


def _ddt(x: np.ndarray, t: np.ndarray) -> np.ndarray:
    if len(t) < 3:
        return np.zeros_like(x)
    return np.gradient(x, t, axis=0)


def violations(checks: list[LimitCheck]) -> list[LimitCheck]:
    """The checks beyond the 0.1 % tolerance, worst first."""
    return sorted((c for c in checks if not c.ok), key=lambda c: c.margin_rel)


def describe_violation(c: LimitCheck, t: np.ndarray | None = None, value: np.ndarray | None = None) -> str:
    """One sentence in the user's terms, e.g. 'torque of crank 2 exceeds 1.5 N m by 18 % at t = 4.31 s'."""
    over = -c.margin_rel * 100
    unit = f" {c.unit}" if c.unit else ""
    if c.name == "dk_margin":
        return f"{c.label} falls to {c.peak:.3g} (needs >= {c.limit:.3g}) at t = {c.t_s:.4g} s"
    if c.name == "crank_range" and "(min)" in c.label:
        words = c.label.replace(" (min)", "")
        return f"{words} goes below {c.limit:.4g}{unit} (to {c.peak:.4g}{unit}) at t = {c.t_s:.4g} s"
    return f"{c.label} exceeds {c.limit:.4g}{unit} by {over:.3g} % (peak {c.peak:.4g}{unit}) at t = {c.t_s:.4g} s"
