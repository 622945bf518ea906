"""Robot parameters, payload and external load (MODEL.md section 2).

Frozen dataclasses in SI units. Per-leg values are tuples of three floats
(legs k = 1, 2, 3); a scalar given by the user applies to all three legs.
The default ``Robot()`` is the built prototype of the paper (section 4), plus
the assumptions MODEL.md declares (platform inertia of a thin triangular
plate, massless rods).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields

import numpy as np

from capaman_opt.errors import InputError

Vec3 = tuple[float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]

_RP = 0.1095  # m, prototype joint radius
_M = 2.912  # kg, prototype platform mass
_SIDE = math.sqrt(3.0) * _RP  # side of the joint triangle
# Thin uniform equilateral plate with its vertices at the joints (MODEL.md section 2).
_IC = (
    (_M * _SIDE**2 / 24.0, 0.0, 0.0),
    (0.0, _M * _SIDE**2 / 24.0, 0.0),
    (0.0, 0.0, _M * _SIDE**2 / 12.0),
)


def _three(v: float) -> Vec3:
    return (float(v), float(v), float(v))


@dataclass(frozen=True)
class Robot:
    """Geometry and mass properties of CaPaMan, SI units.

    Attributes
    ----------
    crank_length_m : b_k, crank and follower length (m).
    rod_length_m : h_k, rod CB length from coupler centre to H_k (m).
    coupler_length_m : c_k, coupler and frame-link length (m).
    platform_radius_m : r_p, radius of the platform joints (m).
    base_radius_m : r_b, radius of the leg-plane circle on the base (m).
    platform_mass_kg : m, platform mass (kg), mass centre at H.
    platform_inertia_kgm2 : I_c about H in platform axes (kg m^2), 3x3.
    crank_mass_kg, follower_mass_kg, coupler_mass_kg : m_bk, m_dk, m_ck (kg).
    crank_inertia_kgm2, follower_inertia_kgm2 : I_Gbk, I_Gdk about the pivot-axis
        direction, centroidal (kg m^2).
    coupler_inertia_kgm2 : I_Gck (kg m^2); no effect, the coupler only translates.
    rod_mass_kg : mass of each rod CB (kg), moving with H_k; 0 in the preset.
    gravity_mps2 : g (m/s^2), along -Z.
    """

    crank_length_m: Vec3 = _three(0.080)
    rod_length_m: Vec3 = _three(0.116)
    coupler_length_m: Vec3 = _three(0.200)
    platform_radius_m: float = _RP
    base_radius_m: float = _RP
    platform_mass_kg: float = _M
    platform_inertia_kgm2: Mat3 = _IC
    crank_mass_kg: Vec3 = _three(0.103)
    follower_mass_kg: Vec3 = _three(0.103)
    coupler_mass_kg: Vec3 = _three(0.547)
    crank_inertia_kgm2: Vec3 = _three(0.00013)
    follower_inertia_kgm2: Vec3 = _three(0.00013)
    coupler_inertia_kgm2: Vec3 = _three(0.0027)
    rod_mass_kg: Vec3 = _three(0.0)
    gravity_mps2: float = 9.81

    def __post_init__(self) -> None:
        validate_robot(self)

    @property
    def J(self) -> np.ndarray:
        """Inertia of each parallelogram reduced to its crank shaft (kg m^2), shape (3,)."""
        b = np.array(self.crank_length_m)
        return (
            np.array(self.crank_inertia_kgm2)
            + np.array(self.follower_inertia_kgm2)
            + (np.array(self.crank_mass_kg) + np.array(self.follower_mass_kg)) * (b / 2) ** 2
            + np.array(self.coupler_mass_kg) * b**2
        )

    @property
    def G(self) -> np.ndarray:
        """Gravity coefficient of each parallelogram (N m), tau_Mk = ... + G_k cos(alpha_k)."""
        b = np.array(self.crank_length_m)
        m_bd = np.array(self.crank_mass_kg) + np.array(self.follower_mass_kg)
        return self.gravity_mps2 * b * (m_bd / 2 + np.array(self.coupler_mass_kg))

    def to_dict(self) -> dict:
        """JSON-friendly dictionary of every field, keyed as in problem files."""
        return _jsonable(asdict(self))


@dataclass(frozen=True)
class Payload:
    """A rigid specimen fixed to the platform.

    Attributes
    ----------
    mass_kg : mass (kg); 0 means no payload.
    com_m : its mass centre in the platform frame, from H (m).
    inertia_kgm2 : its inertia about its own mass centre, platform axes (kg m^2), 3x3.
    """

    mass_kg: float = 0.0
    com_m: Vec3 = (0.0, 0.0, 0.0)
    inertia_kgm2: Mat3 = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))

    def __post_init__(self) -> None:
        if not math.isfinite(self.mass_kg) or self.mass_kg < 0:
            raise InputError(f"expected a mass >= 0 kg, got {self.mass_kg}", table="payload", key="mass_kg")
        _check_finite("payload", "com_m", self.com_m)
        _check_inertia("payload", "inertia_kgm2", self.inertia_kgm2, allow_zero=True)

    def to_dict(self) -> dict:
        """JSON-friendly dictionary of every field."""
        return _jsonable(asdict(self))


@dataclass(frozen=True)
class Load:
    """Constant external wrench on the platform, base frame (the paper's F_ext, N_ext).

    Attributes
    ----------
    force_N : force applied at H (N).
    torque_Nm : torque about H (N m).
    """

    force_N: Vec3 = (0.0, 0.0, 0.0)
    torque_Nm: Vec3 = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        _check_finite("load", "force_N", self.force_N)
        _check_finite("load", "torque_Nm", self.torque_Nm)

    def to_dict(self) -> dict:
        """JSON-friendly dictionary of every field."""
        return _jsonable(asdict(self))


@dataclass(frozen=True)
class RigidBody:
    """Composite of platform and payload, about its own mass centre C (platform axes)."""

    mass: float
    com: np.ndarray = field(repr=False)  # (3,), from H, platform frame (m)
    inertia: np.ndarray = field(repr=False)  # (3, 3) about C, platform axes (kg m^2)


def composite_body(robot: Robot, payload: Payload | None) -> RigidBody:
    """Platform plus payload as one rigid body (parallel-axis theorem).

    Parameters
    ----------
    robot : the robot, whose platform has its mass centre at H.
    payload : an optional specimen.

    Returns
    -------
    RigidBody with total mass, mass centre C (from H, platform frame) and the
    inertia about C in platform axes.
    """
    m0 = robot.platform_mass_kg
    i0 = np.array(robot.platform_inertia_kgm2, dtype=float)
    if payload is None or payload.mass_kg == 0.0:
        ip = np.zeros((3, 3)) if payload is None else np.array(payload.inertia_kgm2, dtype=float)
        return RigidBody(m0, np.zeros(3), i0 + ip)
    mp = payload.mass_kg
    cp = np.array(payload.com_m, dtype=float)
    mass = m0 + mp
    c = mp * cp / mass

    def shift(m: float, d: np.ndarray) -> np.ndarray:
        return m * (d @ d * np.eye(3) - np.outer(d, d))

    inertia = i0 + shift(m0, -c) + np.array(payload.inertia_kgm2, dtype=float) + shift(mp, cp - c)
    return RigidBody(mass, c, inertia)


# ---------------------------------------------------------------------- validation
_POSITIVE = (
    "crank_length_m",
    "rod_length_m",
    "coupler_length_m",
    "platform_radius_m",
    "base_radius_m",
    "platform_mass_kg",
    "gravity_mps2",
)
_NONNEGATIVE = (
    "crank_mass_kg",
    "follower_mass_kg",
    "coupler_mass_kg",
    "crank_inertia_kgm2",
    "follower_inertia_kgm2",
    "coupler_inertia_kgm2",
    "rod_mass_kg",
)


def validate_robot(robot: Robot) -> None:
    """Raise InputError naming the first ``[robot]`` key whose value is not physical."""
    for f in fields(robot):
        v = getattr(robot, f.name)
        vals = np.ravel(np.array(v, dtype=float))
        if not np.all(np.isfinite(vals)):
            raise InputError(f"expected finite numbers, got {v}", table="robot", key=f.name)
        if f.name in _POSITIVE and np.any(vals <= 0):
            raise InputError(f"expected a positive value, got {v}", table="robot", key=f.name)
        if f.name in _NONNEGATIVE and np.any(vals < 0):
            raise InputError(f"expected a value >= 0, got {v}", table="robot", key=f.name)
    _check_inertia("robot", "platform_inertia_kgm2", robot.platform_inertia_kgm2)


def _check_finite(table: str, key: str, v: Vec3) -> None:
    a = np.array(v, dtype=float)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise InputError(f"expected three finite numbers, got {v}", table=table, key=key)


def _check_inertia(table: str, key: str, m: Mat3, allow_zero: bool = False) -> None:
    a = np.array(m, dtype=float)
    if a.shape != (3, 3) or not np.all(np.isfinite(a)):
        raise InputError(f"expected a 3x3 matrix (or 3 principal values), got {m}", table=table, key=key)
    if not np.allclose(a, a.T, rtol=1e-9, atol=1e-12):
        raise InputError(f"the inertia matrix must be symmetric, got {m}", table=table, key=key)
    if allow_zero and not np.any(a):
        return
    eig = np.linalg.eigvalsh(a)
    if eig[0] <= 0:
        raise InputError(
            f"the inertia must be positive definite, its smallest eigenvalue is {eig[0]:.3g} kg m^2",
            table=table,
            key=key,
        )
    # A rigid body's principal moments obey the triangle inequality.
    if eig[2] > eig[0] + eig[1] + 1e-12 * eig[2]:
        raise InputError(
            f"principal moments {eig.round(9).tolist()} violate the triangle inequality (no rigid body has them)",
            table=table,
            key=key,
        )


def _jsonable(d: dict) -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, tuple):
            out[k] = [list(x) if isinstance(x, tuple) else x for x in v]
        else:
            out[k] = v
    return out
