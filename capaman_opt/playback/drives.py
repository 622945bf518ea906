"""Settings of the per-crank drives and of the plant they drive (MODEL.md section 11).

``PlaybackSettings`` is what the ``[playback]`` and ``[drive]`` tables say, in SI:
PID gains or a bandwidth to derive them from, feed-forward on or off, servo period,
torque limit, encoder resolution, a one-period delay, joint friction and the plant's
mass errors. Dataclasses with a docstring per field and a validation step that names
the problem-file key.

Bandwidth-derived gains. For crank k with effective inertia J_k (the diagonal of the
plant's mass matrix at the table's first angles plus the reflected rotor inertia
n_k^2 J_rk), the continuous PID loop J s^3 + kd s^2 + kp s + ki = 0 of a pure inertia
gets all three poles at s = -w, w = 2 pi bandwidth_hz:

    kp = 3 J w^2,   ki = J w^3,   kd = 3 J w       (N m/rad, N m/(rad s), N m s/rad)

(critically damped, no overshoot from the integral). Gravity's negative stiffness
(about -1.1 N m/rad near alpha = 60 deg, against kp = 136 N m/rad at 10 Hz), the
coupling of the cranks through the platform and the discrete PID's lag move these
poles; ``linear.closed_loop`` computes where. Spectral radius of the linearised loop
at alpha = 60 deg (prototype), without / with the one-period delay:

    bandwidth   T_s = 1 ms        2 ms            4 ms            5 ms
    5 Hz        0.982 / 0.982     0.965 / 0.966   0.933 / 0.969   0.918 / 1.058
    10 Hz       0.964 / 0.965     0.932 / 0.970   0.903 / 1.295   1.041 / 1.437
    20 Hz       0.931 / 0.970     0.904 / 1.295   1.435 / 1.832   1.691 / 2.085

so the default, 10 Hz, is stable up to a 4 ms servo period (2 ms with the delay).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from capaman_opt.errors import InputError
from capaman_opt.model.params import Payload, Robot

Vec3 = tuple[float, float, float]
DEFAULT_BANDWIDTH_HZ = 10.0
DEFAULT_OMEGA_EPS = 0.01  # rad/s: Coulomb friction reaches 76 % of c_c at 0.57 deg/s


def _vec3(v: object, table: str, key: str, *, nonnegative: bool = False, positive: bool = False) -> Vec3:
    a = np.broadcast_to(np.asarray(v, dtype=float), (3,)) if np.ndim(v) == 0 else np.asarray(v, dtype=float)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise InputError(f"expected one or three finite numbers, got {v!r}", table=table, key=key)
    if positive and np.any(a <= 0):
        raise InputError(f"expected positive values, got {a.tolist()}", table=table, key=key)
    if nonnegative and np.any(a < 0):
        raise InputError(f"expected values >= 0, got {a.tolist()}", table=table, key=key)
    return (float(a[0]), float(a[1]), float(a[2]))


@dataclass(frozen=True)
class Friction:
    """Joint friction of the plant, per crank: tau_f = c_v alpha_dot + c_c tanh(alpha_dot / omega_eps).

    Attributes
    ----------
    coulomb_Nm : c_c, Coulomb friction torque per crank (N m), default 0.
    viscous_Nms : c_v, viscous coefficient per crank (N m s/rad), default 0.
    omega_eps_radps : regularisation speed of the Coulomb sign (rad/s), default 0.01: the
        smooth tanh keeps RK4 accurate; its slope c_c / omega_eps sets the substep count.
    """

    coulomb_Nm: Vec3 = (0.0, 0.0, 0.0)
    viscous_Nms: Vec3 = (0.0, 0.0, 0.0)
    omega_eps_radps: float = DEFAULT_OMEGA_EPS

    def __post_init__(self) -> None:
        for name in ("coulomb_Nm", "viscous_Nms"):
            object.__setattr__(self, name, _vec3(getattr(self, name), "playback.friction", name, nonnegative=True))
        if not (math.isfinite(self.omega_eps_radps) and self.omega_eps_radps > 0):
            raise InputError(
                f"expected a positive speed, got {self.omega_eps_radps}",
                table="playback.friction",
                key="omega_eps_radps",
            )

    @property
    def active(self) -> bool:
        """True when any coefficient is non-zero."""
        return any(self.coulomb_Nm) or any(self.viscous_Nms)

    @property
    def slope(self) -> np.ndarray:
        """(3,) d tau_f / d alpha_dot at rest (N m s/rad): c_v + c_c / omega_eps, the damping the linearised
        loop sees."""
        return np.asarray(self.viscous_Nms) + np.asarray(self.coulomb_Nm) / self.omega_eps_radps


@dataclass(frozen=True)
class Drive:
    """The drive train of each crank (the ``[drive]`` table).

    Attributes
    ----------
    gear_ratio : n, motor turns per crank turn, default 1.
    rotor_inertia_kgm2 : J_r, motor rotor inertia (kg m^2, motor side), default 0; the
        crank sees n^2 J_r added to its inertia.
    inertia_feedforward : the drive adds n^2 J_r alpha_ddot_ref to the table's torque when
        feed-forward is on (it knows its own rotor), default True.
    """

    gear_ratio: Vec3 = (1.0, 1.0, 1.0)
    rotor_inertia_kgm2: Vec3 = (0.0, 0.0, 0.0)
    inertia_feedforward: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "gear_ratio", _vec3(self.gear_ratio, "drive", "gear_ratio", positive=True))
        object.__setattr__(
            self, "rotor_inertia_kgm2", _vec3(self.rotor_inertia_kgm2, "drive", "rotor_inertia_kgm2", nonnegative=True)
        )

    @property
    def reflected_inertia(self) -> np.ndarray:
        """(3,) n^2 J_r, the rotor inertia seen at the crank (kg m^2)."""
        return np.asarray(self.gear_ratio) ** 2 * np.asarray(self.rotor_inertia_kgm2)


@dataclass(frozen=True)
class Gains:
    """PID gains per crank, SI: kp (N m/rad), ki (N m/(rad s)), kd (N m s/rad), each (3,)."""

    kp: np.ndarray
    ki: np.ndarray
    kd: np.ndarray

    def to_dict(self) -> dict:
        """JSON-friendly."""
        return {"kp": self.kp.tolist(), "ki": self.ki.tolist(), "kd": self.kd.tolist()}


def bandwidth_gains(inertia: np.ndarray, bandwidth_hz: float) -> Gains:
    """Gains placing the three poles of J s^3 + kd s^2 + kp s + ki at s = -2 pi bandwidth_hz.

    Parameters
    ----------
    inertia : (3,) effective crank inertias J_k (kg m^2).
    bandwidth_hz : closed-loop bandwidth (Hz).
    """
    j = np.asarray(inertia, float).reshape(3)
    w = 2.0 * math.pi * bandwidth_hz
    return Gains(kp=3.0 * j * w**2, ki=j * w**3, kd=3.0 * j * w)


@dataclass(frozen=True)
class PlaybackSettings:
    """How a crank table is played (the ``[playback]`` table; ``drive`` is ``[drive]``). SI.

    Attributes
    ----------
    kp, ki, kd : PID gains per crank (N m/rad, N m/(rad s), N m s/rad), or None for the
        bandwidth-derived value (see the module docstring); any subset may be given.
    bandwidth_hz : bandwidth the missing gains are derived from (Hz), default 10.
    feedforward : add the table's torque column to the PID output, default True.
    servo_period_s : T_s, period of the discrete PID and of the zero-order hold (s), default 0.001.
    torque_limit_Nm : saturation of each command (N m); None: ``[limits] torque_Nm``, and
        without that no saturation.
    encoder_counts : counts per crank revolution; the measured angle is rounded to 2 pi / counts.
        None: exact measurement.
    delay : the command computed at t_j is applied one servo period later, default False.
    friction : joint friction of the plant (not known to the feed-forward).
    mass_error : relative error of the platform's (and payload's) mass and inertia in the
        plant: 0.2 means the real moving platform is 20 % heavier than the model of the
        table's torques. Default 0 (> -1).
    payload_error_kg : an unmodelled point mass on the platform (kg), default 0.
    payload_error_com_m : where it sits, platform frame, from H (m), default (0, 0, 0).
    drive : gear and rotor (``[drive]``).
    substeps : RK4 steps per servo period, or None (default) for the least count with steps
        of at most 1 ms that is stable for the friction slope.
    max_error_deg : bound on the largest tracking error (deg); beyond it the verb exits 3.
    periods_s : (shortest, longest) response-spectrum periods in record time (s) for
        earthquake tables; None: those of ``quake fit``.
    """

    kp: Vec3 | None = None
    ki: Vec3 | None = None
    kd: Vec3 | None = None
    bandwidth_hz: float = DEFAULT_BANDWIDTH_HZ
    feedforward: bool = True
    servo_period_s: float = 0.001
    torque_limit_Nm: float | None = None
    encoder_counts: int | None = None
    delay: bool = False
    friction: Friction = field(default_factory=Friction)
    mass_error: float = 0.0
    payload_error_kg: float = 0.0
    payload_error_com_m: Vec3 = (0.0, 0.0, 0.0)
    drive: Drive = field(default_factory=Drive)
    substeps: int | None = None
    max_error_deg: float | None = None
    periods_s: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd"):
            v = getattr(self, name)
            if v is not None:
                object.__setattr__(self, name, _vec3(v, "playback", name, nonnegative=True))
        com = _vec3(self.payload_error_com_m, "playback", "payload_error_com_m")
        object.__setattr__(self, "payload_error_com_m", com)
        checks = (
            ("bandwidth_hz", self.bandwidth_hz > 0),
            ("servo_period_s", 0 < self.servo_period_s <= 0.1),
            ("torque_limit_Nm", self.torque_limit_Nm is None or self.torque_limit_Nm > 0),
            ("encoder_counts", self.encoder_counts is None or self.encoder_counts >= 4),
            ("mass_error", self.mass_error > -1),
            ("payload_error_kg", self.payload_error_kg >= 0),
            ("substeps", self.substeps is None or 1 <= self.substeps <= 1000),
            ("max_error_deg", self.max_error_deg is None or self.max_error_deg > 0),
        )
        for key, ok in checks:
            v = getattr(self, key)
            if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v) and ok):
                raise InputError(f"value {v!r} is out of range ({_RANGES[key]})", table="playback", key=key)
        if self.periods_s is not None and not (0 < self.periods_s[0] < self.periods_s[1]):
            why = f"expected [shortest, longest] with 0 < shortest < longest, got {list(self.periods_s)}"
            raise InputError(why, table="playback", key="periods_s")

    @property
    def encoder_step(self) -> float:
        """Quantisation step of the measured angle (rad), 0 for exact measurement."""
        return 0.0 if self.encoder_counts is None else 2.0 * math.pi / self.encoder_counts

    def gains(self, inertia: np.ndarray) -> Gains:
        """The gains in use: those given, the others derived from ``bandwidth_hz`` and ``inertia`` (3,)."""
        d = bandwidth_gains(inertia, self.bandwidth_hz)
        pick = {n: np.asarray(getattr(self, n) if getattr(self, n) is not None else getattr(d, n), float)
                for n in ("kp", "ki", "kd")}  # fmt: skip
        return Gains(**pick)

    @property
    def gains_given(self) -> bool:
        """True when kp, ki and kd are all given (the bandwidth is then unused)."""
        return self.kp is not None and self.ki is not None and self.kd is not None

    def to_dict(self) -> dict:
        """JSON-friendly dictionary of every field (SI, keyed as in the problem file)."""
        d = asdict(self)
        d["encoder_step_deg"] = math.degrees(self.encoder_step)
        d["drive"]["reflected_inertia_kgm2"] = self.drive.reflected_inertia.tolist()
        return d


_RANGES = {
    "bandwidth_hz": "expected a positive frequency in Hz",
    "servo_period_s": "expected 0 < servo_period_s <= 0.1 s",
    "torque_limit_Nm": "expected a positive torque",
    "encoder_counts": "expected a whole number of counts per revolution >= 4",
    "mass_error": "expected a relative error > -1 (0.2: the plant is 20 % heavier)",
    "payload_error_kg": "expected a mass >= 0 kg",
    "substeps": "expected a whole number from 1 to 1000",
    "max_error_deg": "expected a positive angle in deg",
}


def plant_parameters(robot: Robot, payload: Payload | None, st: PlaybackSettings) -> tuple[Robot, Payload | None]:
    """The plant's robot and payload: the model's, with the mass errors of ``st`` applied.

    Parameters
    ----------
    robot, payload : the parameters of the model that computed the table's torques.
    st : settings with ``mass_error`` (scales platform and payload mass and inertia) and
        ``payload_error_kg`` at ``payload_error_com_m`` (an added point mass).

    Returns
    -------
    (robot, payload) of the plant; the same objects when there is no mass error.
    """
    if st.mass_error == 0.0 and st.payload_error_kg == 0.0:
        return robot, payload
    f = 1.0 + st.mass_error
    plant_robot = replace(
        robot,
        platform_mass_kg=robot.platform_mass_kg * f,
        platform_inertia_kgm2=tuple(tuple(f * x for x in row) for row in robot.platform_inertia_kgm2),
    )
    plant_payload = None
    if payload is not None:
        plant_payload = replace(
            payload,
            mass_kg=payload.mass_kg * f,
            inertia_kgm2=tuple(tuple(f * x for x in row) for row in payload.inertia_kgm2),
        )
    if st.payload_error_kg > 0:
        plant_payload = _add_point_mass(plant_payload, st.payload_error_kg, np.asarray(st.payload_error_com_m))
    return plant_robot, plant_payload


def _add_point_mass(payload: Payload | None, mass: float, com: np.ndarray) -> Payload:
    """A payload plus a point mass, as one rigid body about the combined mass centre (parallel axes)."""
    if payload is None or payload.mass_kg == 0.0:
        inertia = np.zeros((3, 3)) if payload is None else np.asarray(payload.inertia_kgm2, float)
        return Payload(mass, tuple(float(x) for x in com), tuple(tuple(float(x) for x in r) for r in inertia))
    m1, c1 = payload.mass_kg, np.asarray(payload.com_m, float)
    total = m1 + mass
    c = (m1 * c1 + mass * com) / total

    def shift(m: float, d: np.ndarray) -> np.ndarray:
        return m * (d @ d * np.eye(3) - np.outer(d, d))

    inertia = np.asarray(payload.inertia_kgm2, float) + shift(m1, c1 - c) + shift(mass, com - c)
    return Payload(total, tuple(float(x) for x in c), tuple(tuple(float(x) for x in r) for r in inertia))
