"""Kinematics of CaPaMan as CasADi graphs (MODEL.md sections 3-6).

Everything here builds symbolic expressions for ONE sample; ``model.Model``
wraps them in Functions once per parameter set and maps them over trajectories.
Conventions: base frame Z up, leg k at phi_k = (k-1) 120 deg, crank angle
alpha_k from +Y_k towards +Z_k, orientation R = Rz(theta) Ry(phi) Rx(psi).
"""

from __future__ import annotations

import math

import casadi as ca

from capaman_opt.model.params import Robot

PHI_LEGS = tuple(k * 2.0 * math.pi / 3.0 for k in range(3))  # rad
POSE_NAMES = ("x", "y", "z", "theta", "phi", "psi")


def leg_axes(k: int) -> tuple[ca.DM, ca.DM, ca.DM]:
    """Unit vectors (X_k, Y_k, Z_k) of leg frame k (0-based) in the base frame."""
    c, s = math.cos(PHI_LEGS[k]), math.sin(PHI_LEGS[k])
    return ca.DM([c, s, 0.0]), ca.DM([-s, c, 0.0]), ca.DM([0.0, 0.0, 1.0])


def rot_x(a: ca.SX) -> ca.SX:
    """Rotation matrix about X by angle a (rad)."""
    c, s = ca.cos(a), ca.sin(a)
    return ca.vertcat(ca.horzcat(1, 0, 0), ca.horzcat(0, c, -s), ca.horzcat(0, s, c))


def rot_y(a: ca.SX) -> ca.SX:
    """Rotation matrix about Y by angle a (rad)."""
    c, s = ca.cos(a), ca.sin(a)
    return ca.vertcat(ca.horzcat(c, 0, s), ca.horzcat(0, 1, 0), ca.horzcat(-s, 0, c))


def rot_z(a: ca.SX) -> ca.SX:
    """Rotation matrix about Z by angle a (rad)."""
    c, s = ca.cos(a), ca.sin(a)
    return ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))


def rotation(theta: ca.SX, phi: ca.SX, psi: ca.SX) -> ca.SX:
    """Platform-to-base rotation R = Rz(theta) Ry(phi) Rx(psi)."""
    return rot_z(theta) @ rot_y(phi) @ rot_x(psi)


def platform_joints(robot: Robot) -> list[ca.DM]:
    """Joint positions p_k in the platform frame (m)."""
    rp = robot.platform_radius_m
    return [ca.DM([rp * math.cos(p), rp * math.sin(p), 0.0]) for p in PHI_LEGS]


def direct_kinematics(robot: Robot, alpha: ca.SX) -> dict[str, ca.SX]:
    """Closed-form direct kinematics, MODEL.md section 5.

    Parameters
    ----------
    robot : parameters.
    alpha : (3,) crank angles (rad).

    Returns
    -------
    dict with ``pose`` (6,) = (x, y, z, theta, phi, psi) of H (m, rad),
    ``s`` (3,) prismatic strokes (m), ``H`` (3, 3) joint points H_k as columns
    (base frame, m), ``R`` (3, 3), and ``margin`` (2,): 1 - (n1^2 + n2^2) and
    1 - |Y|/rho, both > 0 exactly where the pose is real.
    """
    b, h = robot.crank_length_m, robot.rod_length_m
    rp, rb = robot.platform_radius_m, robot.base_radius_m
    cp = [math.cos(p) for p in PHI_LEGS]
    sp = [math.sin(p) for p in PHI_LEGS]
    yk = [b[k] * ca.cos(alpha[k]) for k in range(3)]
    zk = [h[k] + b[k] * ca.sin(alpha[k]) for k in range(3)]

    z = (zk[0] + zk[1] + zk[2]) / 3.0
    n1 = 2.0 / (3.0 * rp) * sum(zk[k] * cp[k] for k in range(3))
    n2 = 2.0 / (3.0 * rp) * sum(zk[k] * sp[k] for k in range(3))
    nn = n1**2 + n2**2
    n3 = ca.sqrt(1.0 - nn)
    phi = -ca.asin(n1)
    psi = ca.atan2(n2, n3)

    r0 = rot_y(phi) @ rot_x(psi)
    pk = platform_joints(robot)
    u, v = [], []
    for k in range(3):
        q = r0 @ pk[k]
        u.append(q[1] * cp[k] - q[0] * sp[k])
        v.append(q[0] * cp[k] + q[1] * sp[k])
    a_sum, b_sum, y_sum = u[0] + u[1] + u[2], v[0] + v[1] + v[2], yk[0] + yk[1] + yk[2]
    rho = ca.sqrt(a_sum**2 + b_sum**2)
    delta = ca.atan2(b_sum, a_sum)
    # The branch through theta = 0 at alpha = 90 deg (MODEL.md section 5, step 3).
    theta = delta - ca.acos(y_sum / rho)

    w = [yk[k] - u[k] * ca.cos(theta) - v[k] * ca.sin(theta) for k in range(3)]
    x = -2.0 / 3.0 * sum(w[k] * sp[k] for k in range(3))
    y = 2.0 / 3.0 * sum(w[k] * cp[k] for k in range(3))

    hvec = ca.vertcat(x, y, z)
    rot = rot_z(theta) @ r0
    pts, strokes = [], []
    for k in range(3):
        hk = hvec + rot @ pk[k]
        pts.append(hk)
        er = ca.DM([cp[k], sp[k], 0.0])
        strokes.append(ca.dot(er, hk) - rb)
    margin = ca.vertcat(1.0 - nn, 1.0 - ca.fabs(y_sum) / rho)
    return {
        "pose": ca.vertcat(x, y, z, theta, phi, psi),
        "s": ca.vertcat(*strokes),
        "H": ca.horzcat(*pts),
        "R": rot,
        "margin": margin,
    }


def vee(w: ca.SX) -> ca.SX:
    """Vector of a skew-symmetric 3x3 matrix."""
    return ca.vertcat(w[2, 1], w[0, 2], w[1, 0])


def skew(v: ca.SX) -> ca.SX:
    """Skew-symmetric matrix of a 3-vector: skew(a) b = a x b."""
    return ca.vertcat(ca.horzcat(0, -v[2], v[1]), ca.horzcat(v[2], 0, -v[0]), ca.horzcat(-v[1], v[0], 0))


def time_derivative(expr: ca.SX, q: ca.SX, qd: ca.SX) -> ca.SX:
    """d/dt of expr(q) along q' = qd, by forward-mode AD (a Jacobian-vector product)."""
    return ca.jtimes(expr, q, qd)


def motion_kinematics(robot: Robot, alpha: ca.SX, ad: ca.SX, add: ca.SX) -> dict[str, ca.SX]:
    """Velocities and accelerations of the platform and joints, by AD of the DK.

    Parameters
    ----------
    alpha, ad, add : (3,) crank angles (rad), rates (rad/s), accelerations (rad/s^2).

    Returns
    -------
    The direct-kinematics dict plus ``pose_dot``, ``pose_ddot`` (6,), ``omega``,
    ``omega_dot`` (3,) angular velocity / acceleration of the platform in the base
    frame, ``s_dot`` (3,), ``H_dot``, ``H_ddot`` (3, 3) joint-point velocities and
    accelerations as columns.
    """
    dk = direct_kinematics(robot, alpha)
    q = ca.vertcat(alpha, ad)
    qd = ca.vertcat(ad, add)

    def d1(e: ca.SX) -> ca.SX:
        return time_derivative(e, alpha, ad)

    def d2(e1: ca.SX) -> ca.SX:
        return time_derivative(e1, q, qd)

    pose_dot = d1(dk["pose"])
    rot = dk["R"]
    rot_dot = ca.reshape(d1(ca.vec(rot)), 3, 3)
    omega = vee(rot_dot @ rot.T)
    hv = ca.vec(dk["H"])
    h_dot = d1(hv)
    return {
        **dk,
        "pose_dot": pose_dot,
        "pose_ddot": d2(pose_dot),
        "omega": omega,
        "omega_dot": d2(omega),
        "s_dot": d1(dk["s"]),
        "H_dot": ca.reshape(h_dot, 3, 3),
        "H_ddot": ca.reshape(d2(h_dot), 3, 3),
    }


def ik_orientation_height(robot: Robot, zpp: ca.SX, branch: ca.SX) -> ca.SX:
    """Closed-form IK from (z, phi, psi), MODEL.md section 6.

    Parameters
    ----------
    zpp : (3,) z (m), phi, psi (rad).
    branch : (3,) +1 for the crank below the horizontal-through-pivot side
        (alpha <= 90 deg), -1 for alpha >= 90 deg, per leg.

    Returns
    -------
    (3,) crank angles (rad); NaN where |(z_k - h_k)/b_k| > 1 (callers check
    ``ik_height_margin`` first).
    """
    z, phi, psi = zpp[0], zpp[1], zpp[2]
    r0 = rot_y(phi) @ rot_x(psi)
    out = []
    for k, p in enumerate(platform_joints(robot)):
        zk = z + (r0 @ p)[2]
        a = ca.asin((zk - robot.rod_length_m[k]) / robot.crank_length_m[k])
        # alpha = asin(.) on the low side, pi - asin(.) on the high side.
        out.append(ca.if_else(branch[k] >= 0, a, math.pi - a))
    return ca.vertcat(*out)


def ik_height_margin(robot: Robot, zpp: ca.SX) -> ca.SX:
    """1 - |(z_k - h_k)/b_k| per leg: > 0 where the closed-form IK is real."""
    z, phi, psi = zpp[0], zpp[1], zpp[2]
    r0 = rot_y(phi) @ rot_x(psi)
    out = []
    for k, p in enumerate(platform_joints(robot)):
        zk = z + (r0 @ p)[2]
        out.append(1.0 - ca.fabs((zk - robot.rod_length_m[k]) / robot.crank_length_m[k]))
    return ca.vertcat(*out)
