"""The limits a motion must respect (MODEL.md section 9): one meaning, one place.

- ``Limits`` holds the bounds in SI (each optional).
- ``KINDS`` says what each limit is: its words, unit, side (an upper or a lower bound),
  whether it is per crank, its problem-file key, and whether it is dynamic (torque,
  speed, ... : meaningless where the inverse kinematics failed) or kinematic.
- ``sample_margins(limits, t, **values)`` gives the per-sample margin of every limit
  whose bound is set and whose values are given (torque, speed, acceleration, motor
  line, torque rate, jerk, crank range, stroke, cone, platform rotation from home, RMS
  torque over a window, DK margin, force-system condition, IK residual and IK condition).
  Everything else is built on it: ``check`` (the worst sample of each limit and crank,
  as ``LimitCheck``), ``within`` (a per-sample verdict), the quake masks and spans, the
  timing checks.
- ``torque_bound`` is the torque a crank may give at a speed (torque limit and motor
  line), the one definition the phase-plane feasibility uses.
- ``sentence`` is the one sentence builder for a broken limit.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from capaman_opt.errors import InputError
from capaman_opt.model.model import Evaluation, pose_rotation, rotation_angle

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
    parasitic_rotation : bound on the platform's rotation from home (rad): the angle of
        R_home^T R (``model.rotation_angle``); home is the quake target's home pose, else the
        motion's first sample.
    continuous_torque : bound on the RMS torque of each crank (N m, a motor's continuous,
        thermal rating), over each window the check names (``rms_weights``): the whole
        motion, and for a record its D5-95 window too.
    dk_margin : least DK validity margin (dimensionless, > 0; default 1e-3).
    cond_max : bound on the condition number of the 6x6 force system (force-singularity guard).
    torque_rate : |d tau_k / dt| bound (N m/s).
    jerk : |d^3 alpha_k / dt^3| bound (rad/s^3).
    feedback_reserve : fraction (0 <= r < 1) of the torque and speed limits (and of the motor
        line's stall torque and no-load speed) that a planned table leaves free for the drives'
        feedback; ``planned`` gives the bounds a planner uses. Not a bound itself.
    defaulted : the fields whose value the package filled in (reported with
        ``"source": "default"``); the others were given (``"source": "problem"``).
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
    parasitic_rotation: float | None = None
    continuous_torque: float | None = None
    dk_margin: float | None = 1e-3
    cond_max: float | None = 1e4
    torque_rate: float | None = None
    jerk: float | None = None
    feedback_reserve: float = 0.0
    defaulted: frozenset = field(default=frozenset(), compare=False)

    def __post_init__(self) -> None:
        for name, v in self.bounds().items():
            if v is None:
                continue
            if not math.isfinite(v):
                raise InputError(f"expected a finite number, got {v}", table="limits", key=FILE_KEYS[name][0])
            if name not in ("alpha_min", "alpha_max") and v <= 0:
                raise InputError(
                    f"expected a positive bound, got {v * (1 / FILE_KEYS[name][1])}",
                    table="limits",
                    key=FILE_KEYS[name][0],
                )
        if not (math.isfinite(self.feedback_reserve) and 0.0 <= self.feedback_reserve < 1.0):
            raise InputError(
                f"expected a fraction of the torque and speed limits, 0 <= r < 1, got {self.feedback_reserve}",
                table="limits",
                key=RESERVE_KEY,
            )
        if (self.stall_torque is None) != (self.no_load_speed is None):
            raise InputError(
                "the torque-speed line needs both stall_torque_Nm and no_load_speed_degps",
                table="limits",
                key="stall_torque_Nm" if self.stall_torque is not None else "no_load_speed_degps",
            )
        if self.alpha_min is not None and self.alpha_max is not None and self.alpha_min >= self.alpha_max:
            raise InputError(
                f"{math.degrees(self.alpha_min):g} deg must be below "
                f"alpha_max_deg = {math.degrees(self.alpha_max):g} deg",
                table="limits",
                key="alpha_min_deg",
            )

    def bounds(self) -> dict[str, float | None]:
        """Every bound by field name (SI), None where not imposed."""
        return {name: getattr(self, name) for name in FILE_KEYS}

    def source(self, name: str) -> str:
        """"default" when the package filled the field ``name`` in, else "problem"."""
        return "default" if name in self.defaulted else "problem"

    @property
    def given(self) -> frozenset:
        """The fields set by a problem (not filled in by the package), the reserve among them when set."""
        bounds = frozenset(n for n, v in self.bounds().items() if v is not None) - self.defaulted
        return bounds | {"feedback_reserve"} if self.feedback_reserve else bounds

    @classmethod
    def resolved(cls, given: dict | Limits | None) -> Limits:
        """The one default-limits policy: what ``given`` sets stands, ``DEFAULTS`` for the rest.

        Parameters
        ----------
        given : a ``[limits]`` table as problem-file keys in user units (``{"torque_Nm": 1.2}``),
            or Limits whose fields not in ``defaulted`` count as given, or None (no table).

        Returns
        -------
        Limits with every ``DEFAULTS`` field the input leaves unset filled in, and marked as
        defaulted (reported with ``"source": "default"``).
        """
        reserve = 0.0
        if given is None:
            set_: dict[str, float] = {}
        elif isinstance(given, Limits):
            set_ = {n: getattr(given, n) for n in given.given if n != "feedback_reserve"}
            reserve = given.feedback_reserve
        else:
            by_key = {k: n for n, (k, _f) in FILE_KEYS.items()}
            parsed = cls.from_file_dict(given)
            set_ = {by_key[k]: getattr(parsed, by_key[k]) for k, v in given.items() if v is not None and k in by_key}
            reserve = parsed.feedback_reserve
        fill = {k: v for k, v in DEFAULTS.items() if k not in set_}
        # every field named: dk_margin and cond_max have dataclass defaults, DEFAULTS is their one source
        return cls(
            **{**dict.fromkeys(FILE_KEYS), **fill, **set_}, feedback_reserve=reserve, defaulted=frozenset(fill)
        )

    def planned(self) -> Limits:
        """The bounds a planner uses: torque, speed, stall torque and no-load speed times
        (1 - ``feedback_reserve``), the rest as they are; the reserve itself is spent (0).

        A table planned within these leaves the reserve of each limit to the drives' loop,
        which ``playback`` reports as used (``feedback_reserve`` of playback.json).
        """
        if self.feedback_reserve == 0.0:
            return self
        keep = 1.0 - self.feedback_reserve
        scaled = {n: getattr(self, n) * keep for n in RESERVED if getattr(self, n) is not None}
        return replace(self, **scaled, feedback_reserve=0.0)

    def reserve_record(self) -> dict:
        """``{"fraction", "planned"}``: the reserve and the bounds a planner used in its place (problem-file
        keys), for a result record; {} without a reserve."""
        if not self.feedback_reserve:
            return {}
        keys = {FILE_KEYS[n][0] for n in RESERVED}
        planned = {k: v for k, v in self.planned().to_file_dict().items() if k in keys}
        return {"fraction": self.feedback_reserve, "planned": planned}

    def to_file_dict(self, given_only: bool = False) -> dict:
        """The limits as problem-file keys (user units), omitting those not set (and, with
        ``given_only``, those the package filled in)."""
        out = {}
        for name, v in self.bounds().items():
            if v is not None and not (given_only and name in self.defaulted):
                key, factor = FILE_KEYS[name]
                out[key] = float(f"{v / factor:.15g}")  # 30 deg, not 29.999999999999996
        if self.feedback_reserve:
            out[RESERVE_KEY] = self.feedback_reserve
        return out

    def summary(self) -> str:
        """The bounds in force, for a screen summary: "torque_Nm 2 (default), stroke_m 0.04, ..."."""
        by_key = {k: n for n, (k, _f) in FILE_KEYS.items()}
        words = [f"{k} {v:g}" + (" (default)" if by_key.get(k) in self.defaulted else "")
                 for k, v in self.to_file_dict().items()]  # fmt: skip
        return ", ".join(words) or "nothing"

    @classmethod
    def from_file_dict(cls, d: dict) -> Limits:
        """Build from problem-file keys in user units (e.g. ``speed_degps``)."""
        kw = {}
        by_key = {k: (name, f) for name, (k, f) in FILE_KEYS.items()}
        for key, v in d.items():
            if key == RESERVE_KEY:
                kw["feedback_reserve"] = 0.0 if v is None else float(v)
                continue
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
    "parasitic_rotation": ("parasitic_rotation_deg", DEG),
    "continuous_torque": ("continuous_torque_Nm", 1.0),
    "dk_margin": ("dk_margin", 1.0),
    "cond_max": ("cond_max", 1.0),
    "torque_rate": ("torque_rate_Nmps", 1.0),
    "jerk": ("jerk_degps3", DEG),
}

#: The problem-file key of ``Limits.feedback_reserve``, and the fields it scales.
RESERVE_KEY = "feedback_reserve"
RESERVED = ("torque", "speed", "stall_torque", "no_load_speed")

#: The package's default limits (SI), the one policy of every verb: a problem's ``[limits]``
#: sets the keys it gives, these stand for the rest (reported with ``"source": "default"``;
#: ``Limits.resolved``). Crank range 45..135 deg and stroke 0.04 m are MODEL.md's stated
#: values (section 2). Torque 2 N m: about 2.5 times the paper's own example peak (0.81 N m,
#: MODEL.md section 8), a small geared motor's continuous rating. Speed 360 deg/s (60 rpm at
#: the crank), twice the example's peak crank rate (180 deg/s). Cone 30 deg: a common
#: ball-joint cone half angle. DK margin 1e-3 and force-system condition 1e4.
DEFAULTS: dict[str, float] = {
    "torque": 2.0, "speed": 360.0 * DEG, "alpha_min": 45.0 * DEG, "alpha_max": 135.0 * DEG, "stroke": 0.04,
    "cone": 30.0 * DEG, "dk_margin": 1e-3, "cond_max": 1e4,
}  # fmt: skip


TOL = 1e-3  # relative tolerance of every check: a limit is broken beyond 0.1 % of its bound
MAX, MIN = "max", "min"


@dataclass(frozen=True)
class LimitKind:
    """What one limit is.

    Attributes
    ----------
    name : its name in reports ("torque", "crank_range", "ik_cond", ...).
    words : words for the user ("torque", "angle"); per-crank limits add "of crank k".
    unit : the user's unit ("N m", "deg/s", "" for ratios).
    factor : SI value / user value (DEG for angles, 1 otherwise).
    per_crank : one check per crank (else one for the mechanism).
    dynamic : depends on the motion's derivatives and torques (meaningless where the IK fails).
    keys : the problem-file keys of its bounds, by side.
    """

    name: str
    words: str
    unit: str
    factor: float
    per_crank: bool
    dynamic: bool
    keys: dict


KINDS: dict[str, LimitKind] = {
    k.name: k
    for k in (
        LimitKind("torque", "torque", "N m", 1.0, True, True, {MAX: "torque_Nm"}),
        LimitKind("speed", "speed", "deg/s", DEG, True, True, {MAX: "speed_degps"}),
        LimitKind("accel", "acceleration", "deg/s^2", DEG, True, True, {MAX: "accel_degps2"}),
        LimitKind("torque_speed", "torque-speed line use", "", 1.0, True, True, {MAX: "stall_torque_Nm"}),
        LimitKind("stroke", "stroke", "m", 1.0, True, False, {MAX: "stroke_m"}),
        LimitKind("torque_rate", "torque rate", "N m/s", 1.0, True, True, {MAX: "torque_rate_Nmps"}),
        LimitKind("jerk", "jerk", "deg/s^3", DEG, True, True, {MAX: "jerk_degps3"}),
        LimitKind("crank_range", "angle", "deg", DEG, True, False, {MAX: "alpha_max_deg", MIN: "alpha_min_deg"}),
        LimitKind("cone", "spherical-joint cone angle", "deg", DEG, False, False, {MAX: "cone_deg"}),
        LimitKind("parasitic_rotation", "platform rotation from home", "deg", DEG, False, False,
                  {MAX: "parasitic_rotation_deg"}),  # fmt: skip
        LimitKind("continuous_torque", "RMS torque", "N m", 1.0, True, True, {MAX: "continuous_torque_Nm"}),
        LimitKind("dk_margin", "direct-kinematics validity margin", "", 1.0, False, False, {MIN: "dk_margin"}),
        LimitKind("cond", "condition number of the force system", "", 1.0, False, False, {MAX: "cond_max"}),
        LimitKind("ik", "inverse-kinematics residual", "m", 1.0, False, False, {MAX: "ik_residual_m"}),
        LimitKind("ik_cond", "condition number of the IK Jacobian", "", 1.0, False, False, {MAX: "ik_cond_max"}),
    )
}
DYNAMIC = frozenset(n for n, k in KINDS.items() if k.dynamic)
#: Limits of a figure over a window of samples (the RMS torque), not of each sample.
WINDOWED = frozenset({"continuous_torque"})
#: Short names for screen summaries.
SHORT = {
    "torque": "torque", "speed": "speed", "accel": "acceleration", "torque_speed": "motor line",
    "stroke": "stroke", "torque_rate": "torque rate", "jerk": "jerk", "crank_range": "crank range",
    "cone": "cone", "parasitic_rotation": "parasitic rotation", "continuous_torque": "RMS torque",
    "dk_margin": "DK margin", "cond": "force-system condition", "ik": "IK residual", "ik_cond": "IK condition",
}  # fmt: skip


@dataclass(frozen=True)
class LimitCheck:
    """One limit (for one crank, or for the platform) evaluated on a trajectory.

    Attributes
    ----------
    name : a key of ``KINDS``.
    crank : 1..3, or None for limits of the whole mechanism.
    peak : worst value over the samples, in ``unit``.
    limit : the bound, in ``unit``.
    margin : limit - peak for an upper bound, peak - limit for a lower one (>= 0 when
        respected), in ``unit``.
    margin_rel : margin / |limit| (fraction).
    t_s : time of the worst sample (s).
    unit : "N m", "deg/s", ...
    label : words for the user ("torque of crank 2", "angle of crank 1 (min)").
    index : index of the worst sample.
    side : "max" (an upper bound) or "min" (a lower bound).
    source : "problem" when the bound was given, "default" when the package filled it in.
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
    side: str = MAX
    source: str = "problem"

    @property
    def ok(self) -> bool:
        """True when respected within 0.1 % of the bound (the package's tolerance)."""
        return self.margin_rel >= -TOL

    @property
    def words(self) -> str:
        """The label without its side ("angle of crank 1")."""
        return _words(KINDS[self.name], self.crank) if self.name in KINDS else self.label

    @property
    def key(self) -> str | None:
        """The problem-file key of the bound."""
        kind = KINDS.get(self.name)
        return kind.keys.get(self.side) if kind else None

    def to_dict(self) -> dict:
        """JSON-friendly dictionary."""
        d = asdict(self)
        d["ok"] = self.ok
        return d


def limits_report(
    checks: Sequence[LimitCheck],
    t_record: Callable[[LimitCheck], float] | None = None,
    approach: Sequence[LimitCheck] = (),
) -> dict:
    """The one ``"limits"`` shape of every output: per limit name, the worst crank's entry and, for a limit
    checked per crank, ``per_crank`` (each entry: checked, peak, limit, margin, margin_rel, t_s, crank, unit,
    label, ok, source, side; ``t_record_s`` too when ``t_record`` gives the record time of a check's worst
    sample).

    ``approach`` : the same limits evaluated on the approach to an unreachable span only (a quake check's
    samples left out of the demand, ``quake.feasibility``); each entry whose limit has one gets
    ``approach_peak`` and ``approach_t_s`` (``approach_t_record_s``), the worst crank's entry the largest
    over the cranks (with ``approach_crank``).
    """
    by: dict[str, list[LimitCheck]] = {}
    for c in checks:
        by.setdefault(c.name, []).append(c)
    near = {(c.name, c.crank): c for c in approach}

    def rec(c: LimitCheck) -> float | None:
        tr = t_record(c) if t_record is not None else math.nan
        return tr if math.isfinite(tr) else None

    def entry(c: LimitCheck, a: LimitCheck | None) -> dict:
        e = {"checked": True, "peak": c.peak, "limit": c.limit, "margin": c.margin, "margin_rel": c.margin_rel,
             "t_s": c.t_s, "crank": c.crank, "unit": c.unit, "label": c.label, "ok": c.ok, "source": c.source,
             "side": c.side}  # fmt: skip
        if t_record is not None:
            e["t_record_s"] = rec(c)
        if a is not None:
            e.update(approach_peak=a.peak, approach_t_s=a.t_s)
            if t_record is not None:
                e["approach_t_record_s"] = rec(a)
        return e

    out: dict[str, dict] = {}
    for name, cs in by.items():
        ours = [a for a in approach if a.name == name]
        top = max(ours, key=lambda a: a.peak) if ours else None
        e = entry(min(cs, key=lambda c: c.margin_rel), top)
        if top is not None and top.crank is not None:
            e["approach_crank"] = top.crank
        if len(cs) > 1 or cs[0].crank is not None:
            e["per_crank"] = [entry(c, near.get((c.name, c.crank))) for c in cs]
        out[name] = e
    return out


def _words(kind: LimitKind, crank: int | None) -> str:
    return f"{kind.words} of crank {crank}" if crank is not None else kind.words


@dataclass(frozen=True)
class Margin:
    """One limit, for one crank and side, sample by sample (user units).

    Attributes
    ----------
    name, side, crank : which limit (a key of ``KINDS``), "max" or "min", 1..3 or None.
    value : (N,) the limited quantity at each sample (e.g. |tau_k| in N m).
    limit : the bound.
    t : (N,) sample times (s).
    """

    name: str
    side: str
    crank: int | None
    value: np.ndarray
    limit: float
    t: np.ndarray
    source: str = "problem"

    @property
    def kind(self) -> LimitKind:
        """What the limit is."""
        return KINDS[self.name]

    @property
    def rel(self) -> np.ndarray:
        """(N,) relative margin, >= 0 where respected (NaN values count as -inf)."""
        d = self.limit - self.value if self.side == MAX else self.value - self.limit
        r = d / max(abs(self.limit), 1e-300)
        return np.where(np.isnan(r), -np.inf, r)

    def exceeded(self, tol: float = TOL) -> np.ndarray:
        """(N,) samples where the limit is broken beyond ``tol`` (relative)."""
        return self.rel < -tol

    @property
    def label(self) -> str:
        """Words for the user; the crank range names its side."""
        w = _words(self.kind, self.crank)
        return f"{w} ({self.side})" if self.name == "crank_range" else w

    def worst(self) -> LimitCheck:
        """The worst sample as a ``LimitCheck``."""
        rel = self.rel
        i = int(np.argmin(rel))
        peak = float(self.value[i])
        margin = self.limit - peak if self.side == MAX else peak - self.limit
        return LimitCheck(
            self.name, self.crank, peak, self.limit, margin, float(rel[i]), float(self.t[i]),
            self.kind.unit, self.label, i, self.side, self.source,
        )  # fmt: skip


def sample_margins(
    limits: Limits,
    t: np.ndarray,
    *,
    alpha: np.ndarray | None = None,
    alpha_dot: np.ndarray | None = None,
    alpha_ddot: np.ndarray | None = None,
    tau: np.ndarray | None = None,
    s: np.ndarray | None = None,
    cone: np.ndarray | None = None,
    rotation: np.ndarray | None = None,
    dk_margin: np.ndarray | None = None,
    cond: np.ndarray | None = None,
    jerk: np.ndarray | None = None,
    torque_rate: np.ndarray | None = None,
    ik_residual: np.ndarray | None = None,
    ik_residual_max: float | None = None,
    ik_cond: np.ndarray | None = None,
    ik_cond_max: float | None = None,
    ik_source: str = "default",
    rms_weights: Sequence[np.ndarray] | None = None,
) -> list[Margin]:
    """Per-sample margins of every limit whose bound is set and whose values are given.

    Parameters
    ----------
    limits : the bounds (SI).
    t : (N,) sample times (s).
    alpha, alpha_dot, alpha_ddot, tau, s, jerk, torque_rate : (N, 3) crank angles (rad),
        speeds (rad/s), accelerations (rad/s^2), torques (N m), strokes (m), jerks
        (rad/s^3), torque rates (N m/s).
    cone : (N,) spherical-joint cone angle (rad); rotation : (N,) platform rotation from home
        (rad); dk_margin : (N,) or (N, k) DK validity margins (the least is used); cond : (N,)
        force-system condition number.
    ik_residual, ik_cond : (N,) IK residual (m) and Jacobian condition number, with their
        bounds ``ik_residual_max`` (m) and ``ik_cond_max`` (not part of ``Limits``: the
        IK is the quake check's own step); ``ik_source`` says whether those bounds were
        given ("problem") or the package's ("default").
    rms_weights : the windows of the RMS torque (continuous torque limit), each as (N,) weights of
        the samples (``trapezoid_weights``; 0 outside the window): one margin per window and crank,
        its value the window's RMS on the window's samples (0 elsewhere). Default: one window, every
        sample.

    Returns
    -------
    One ``Margin`` per limit, crank and side, in the order of ``KINDS``.
    """
    t = np.asarray(t, float)
    plain = {"tau": tau, "alpha_dot": alpha_dot, "alpha_ddot": alpha_ddot, "s": s, "cone": cone, "cond": cond,
             "torque_rate": torque_rate, "jerk": jerk, "rotation": rotation}  # fmt: skip
    per = [
        (name, side, np.abs(plain[arg]) if absolute else np.asarray(plain[arg]), getattr(limits, field))
        for name, side, arg, field, absolute in _PLAIN
        if plain[arg] is not None and getattr(limits, field) is not None
    ]
    if tau is not None and alpha_dot is not None and limits.stall_torque is not None:
        per.append(("torque_speed", MAX, motor_line_use(limits, tau, alpha_dot), 1.0))
    if tau is not None and limits.continuous_torque is not None:
        for w in rms_weights if rms_weights is not None else [trapezoid_weights(t)]:
            w = np.asarray(w, float)
            if np.sum(w) > 0:  # a window of one sample (or none) spans no time: no RMS
                per.append(("continuous_torque", MAX, np.where(w[:, None] > 0, weighted_rms(tau, w), 0.0),
                            limits.continuous_torque))  # fmt: skip
    if alpha is not None:
        per += [("crank_range", side, alpha, b) for side, b in ((MAX, limits.alpha_max), (MIN, limits.alpha_min))]
    if dk_margin is not None:
        m = np.asarray(dk_margin, float)
        per.append(("dk_margin", MIN, np.min(m, axis=1) if m.ndim == 2 else m, limits.dk_margin))
    if ik_residual is not None:  # a failed solve (NaN) misses by an unknown amount: inf
        per.append(("ik", MAX, np.where(np.isfinite(ik_residual), ik_residual, np.inf), ik_residual_max))
    if ik_cond is not None:
        per.append(("ik_cond", MAX, np.asarray(ik_cond), ik_cond_max))
    out = []
    for name, side, value, bound in per:
        if bound is None:
            continue
        kind = KINDS[name]
        v = np.asarray(value, float) / kind.factor
        lim = float(bound) / kind.factor
        key = kind.keys.get(side)
        src = limits.source(_FIELD_OF_KEY[key]) if key in _FIELD_OF_KEY else ik_source
        if kind.per_crank:
            out.extend(Margin(name, side, k + 1, v[:, k], lim, t, src) for k in range(3))
        else:
            out.append(Margin(name, side, None, v, lim, t, src))
    order = list(KINDS)
    return sorted(out, key=lambda m: order.index(m.name))  # stable: cranks and sides keep their order


_FIELD_OF_KEY = {key: name for name, (key, _f) in FILE_KEYS.items()}

# Limits of one value each: (name, side, argument of sample_margins, Limits field, compare |value|).
_PLAIN = (
    ("torque", MAX, "tau", "torque", True),
    ("speed", MAX, "alpha_dot", "speed", True),
    ("accel", MAX, "alpha_ddot", "accel", True),
    ("stroke", MAX, "s", "stroke", True),
    ("torque_rate", MAX, "torque_rate", "torque_rate", True),
    ("jerk", MAX, "jerk", "jerk", True),
    ("cone", MAX, "cone", "cone", False),
    ("parasitic_rotation", MAX, "rotation", "parasitic_rotation", False),
    ("cond", MAX, "cond", "cond_max", False),
)


def motor_line_use(limits: Limits, tau: np.ndarray, alpha_dot: np.ndarray) -> np.ndarray:
    """|tau| / stall_torque + |alpha_dot| / no_load_speed (<= 1 on the motor's torque-speed line)."""
    return np.abs(tau) / limits.stall_torque + np.abs(alpha_dot) / limits.no_load_speed


def trapezoid_weights(t: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """(N,) each sample's share of the time a window spans: the trapezoid rule over each contiguous
    run of the window's samples (``mask``; default every sample), so that sum(w x) is the integral
    of x over the window and sum(w) its duration; a gap (samples not in it) counts in neither."""
    t = np.asarray(t, float)
    m = np.ones(len(t), bool) if mask is None else np.asarray(mask, bool)
    cell = np.where(m[:-1] & m[1:], np.diff(t), 0.0) / 2.0  # half of each interval inside the window
    w = np.zeros(len(t))
    w[:-1] += cell
    w[1:] += cell
    return w


def weighted_rms(x: np.ndarray, w: np.ndarray) -> np.ndarray:
    """RMS of the columns of ``x`` (N, k) with sample weights ``w`` (N,): sqrt(sum w x^2 / sum w)."""
    w = np.asarray(w, float)
    x = np.where(w[:, None] > 0, np.asarray(x, float), 0.0)  # samples outside the window may be NaN
    return np.sqrt(np.einsum("n,nk->k", w, x * x) / np.sum(w))


def torque_bound(limits: Limits, speed: np.ndarray | float) -> np.ndarray:
    """The largest |tau| a crank may give at |alpha_dot| = ``speed`` (rad/s): the torque
    limit and the motor line, whichever is lower; inf when neither is set, negative where
    the speed alone leaves the motor line."""
    v = np.abs(np.asarray(speed, float))
    bound = np.full(v.shape, np.inf if limits.torque is None else limits.torque)
    if limits.stall_torque is not None and limits.no_load_speed is not None:
        bound = np.minimum(bound, limits.stall_torque * (1.0 - v / limits.no_load_speed))
    return bound


def evaluation_margins(
    ev: Evaluation,
    limits: Limits,
    *,
    jerk: np.ndarray | None = None,
    torque_rate: np.ndarray | None = None,
    home_pose: np.ndarray | None = None,
    rms_weights: Sequence[np.ndarray] | None = None,
) -> list[Margin]:
    """``sample_margins`` of an evaluated trajectory (jerk and torque rate by finite
    differences unless given, and only when limited; the platform rotation from ``home_pose``
    (6,), else from the first sample, only when limited; ``rms_weights`` the RMS torque's
    windows, see ``sample_margins``)."""
    t = ev.t
    if limits.torque_rate is not None and torque_rate is None:
        torque_rate = ddt(ev.tau, t)
    if limits.jerk is not None and jerk is None:
        jerk = ev.traj.alpha_dddot if getattr(ev.traj, "alpha_dddot", None) is not None else ddt(ev.traj.alpha_ddot, t)
    rotation = None
    if limits.parasitic_rotation is not None and len(t):
        rotation = rotation_angle(ev.R, ev.R[0] if home_pose is None else pose_rotation(home_pose))
    return sample_margins(
        limits, t, alpha=ev.traj.alpha, alpha_dot=ev.traj.alpha_dot, alpha_ddot=ev.traj.alpha_ddot, tau=ev.tau,
        s=ev.s, cone=ev.cone, rotation=rotation, dk_margin=ev.margin, cond=ev.cond, jerk=jerk,
        torque_rate=torque_rate, rms_weights=rms_weights,
    )  # fmt: skip


def worst(margins: list[Margin]) -> list[LimitCheck]:
    """The worst sample of each limit and crank; of the crank range, the side nearer its bound."""
    out: list[LimitCheck] = []
    where: dict[tuple[str, int | None], int] = {}
    for m in margins:
        c = m.worst()
        key = (c.name, c.crank)
        if key in where:  # the other side of the same range: keep the nearer one
            j = where[key]
            if c.margin_rel < out[j].margin_rel:
                out[j] = c
            continue
        where[key] = len(out)
        out.append(c)
    return out


def check(
    ev: Evaluation, limits: Limits, *, jerk: np.ndarray | None = None, torque_rate: np.ndarray | None = None
) -> list[LimitCheck]:
    """Every limit that is set, evaluated on every sample.

    Parameters
    ----------
    ev : the evaluated trajectory.
    limits : bounds (SI).
    jerk, torque_rate : (N, 3) optional derivatives when the limits include them
        (rad/s^3, N m/s); by default the trajectory's own third derivative, else
        finite differences.

    Returns
    -------
    One LimitCheck per limit and crank (crank-range per crank gives the side that
    is closest to its bound).
    """
    return worst(evaluation_margins(ev, limits, jerk=jerk, torque_rate=torque_rate))


def within(limits: Limits, t: np.ndarray, tol: float = 0.0, **values: Any) -> np.ndarray:
    """(N,) True at the samples where every limit given values (``sample_margins``) holds.

    ``tol`` is relative (0: exact, as feasibility searches need).
    """
    ok = np.ones(len(t), bool)
    for m in sample_margins(limits, t, **values):
        ok &= m.rel >= -tol
    return ok


def ddt(x: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Time derivative by finite differences along the samples (zeros when fewer than 3)."""
    if len(t) < 3:
        return np.zeros_like(x)
    return np.gradient(x, t, axis=0)


def violations(checks: list[LimitCheck]) -> list[LimitCheck]:
    """The checks beyond the 0.1 % tolerance, worst first."""
    return sorted((c for c in checks if not c.ok), key=lambda c: c.margin_rel)


def sentence(
    c: LimitCheck,
    when: str = "",
    *,
    against_key: bool = False,
    residual_m: float | None = None,
    axis: str | None = None,
) -> str:
    """The one sentence for a broken limit, in the user's terms.

    Parameters
    ----------
    c : the check.
    when : where or when, appended ("at t = 4.31 s", "from t = 4.31 s to 4.36 s (record
        time 19.3 s)", "at waypoint 2").
    against_key : name the problem-file key of the bound instead of the excess
        ("angle of crank 1 is 120 deg at waypoint 2, beyond alpha_max_deg = 110 deg"),
        for what no timing can change.
    residual_m : for the IK residual, the miss at the worst sample (m; inf: no solution).
    axis : for the IK's limits ("ik", "ik_cond"), the reach verdict of an unreachable span,
        naming the axis the target leaves the workspace on; ``residual_m`` is then the
        distance to the nearest reachable position: "target out of reach from t = 0.9 s to
        1 s (...), missed by 0.06 mm on axis x"; for "ik_cond", reached only beyond the
        condition bound.

    Examples
    --------
    "torque of crank 2 exceeds 2 N m by 18 % (peak 2.36 N m) at t = 4.31 s",
    "angle of crank 1 goes below 45 deg (to 44.2 deg) at t = 1.2 s",
    "direct-kinematics validity margin falls to 0.0004 (needs >= 0.001) at t = 3 s".
    """
    unit = f" {c.unit}" if c.unit else ""
    at = f" {when}" if when else ""
    if c.name == "ik" and axis is not None:
        res = c.peak if residual_m is None else residual_m
        miss = f"missed by {res * 1e3:.3g} mm on axis {axis}" if math.isfinite(res) else "no pose found near it"
        return f"target out of reach{at}, {miss}"
    if c.name == "ik_cond" and axis is not None:
        return (
            f"target out of reach{at}: reached only with the IK condition at {c.peak:.4g}, beyond "
            f"{c.key} = {c.limit:.4g} (too near the alpha = 90 deg singularity)"
        )
    if c.name == "continuous_torque":
        return (
            f"{c.words} is {c.peak:.4g}{unit}{at}, above the continuous rating {c.key} = {c.limit:.4g}{unit} "
            f"by {-c.margin_rel * 100:.3g} %"
        )
    if c.name == "ik":
        res = c.peak if residual_m is None else residual_m
        miss = f"misses by {res * 1e3:.3g} mm" if math.isfinite(res) else "has no solution"
        return f"inverse kinematics {miss}: no pose of the mechanism reaches the target{at}"
    if against_key:
        if c.side == MIN and c.name == "dk_margin":
            return f"{c.words} falls to {c.peak:.3g}{at}, below {c.key} = {c.limit:.3g}"
        return f"{c.words} is {c.peak:.4g}{unit}{at}, beyond {c.key} = {c.limit:.4g}{unit}"
    if c.name == "crank_range":
        verb = "goes below" if c.side == MIN else "goes above"
        return f"{c.words} {verb} {c.limit:.4g}{unit} (to {c.peak:.4g}{unit}){at}"
    if c.side == MIN:
        return f"{c.words} falls to {c.peak:.3g}{unit} (needs >= {c.limit:.3g}{unit}){at}"
    return f"{c.words} exceeds {c.limit:.4g}{unit} by {-c.margin_rel * 100:.3g} % (peak {c.peak:.4g}{unit}){at}"


def checked_summary(checks: list[LimitCheck]) -> str:
    """What was checked, for a screen summary: "torque, speed, cone (default), ... (* = broken)"."""
    seen: dict[tuple[str, str], bool] = {}
    for c in checks:
        key = (c.name, c.source)
        seen[key] = seen.get(key, True) and c.ok
    words = [
        f"{SHORT.get(name, name)}{' (default)' if src == 'default' else ''}{'' if ok else ' *'}"
        for (name, src), ok in seen.items()
    ]
    return (", ".join(words) + (" (* = broken)" if not all(seen.values()) else "")) if words else "nothing"


def describe_violation(c: LimitCheck) -> str:
    """``sentence`` at the worst sample's time, e.g.
    'torque of crank 2 exceeds 1.5 N m by 18 % (peak 1.77 N m) at t = 4.31 s'."""
    return sentence(c, f"at t = {c.t_s:.4g} s")
