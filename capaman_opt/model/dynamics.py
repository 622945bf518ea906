"""Inverse dynamics by the paper's method (MODEL.md section 7), for one sample.

The platform's Newton-Euler equations give the six in-plane rod forces
F_ky, F_kz (a 6x6 linear system); each is carried to its crank by the
parallelogram's kinematics (tau_P); the parallelograms' own inertia and weight
add tau_M. ``model.Model`` turns these expressions into mapped Functions.

Extensions the paper does not have, both zero in the preset: a payload (the
platform plus specimen is handled as one body about its mass centre C) and a
rod mass (each rod translates with H_k; its inertia along X_k is pushed by the
platform, its in-plane inertia and weight by the coupler).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from capaman_opt.model.kinematics import leg_axes, motion_kinematics, skew
from capaman_opt.model.params import Load, Payload, Robot, composite_body


def inverse_dynamics(
    robot: Robot,
    alpha: ca.SX,
    ad: ca.SX,
    add: ca.SX,
    payload: Payload | None = None,
    load: Load | None = None,
) -> dict[str, ca.SX]:
    """Crank torques of one sample by the paper's superposition.

    Parameters
    ----------
    alpha, ad, add : (3,) crank angles (rad), rates (rad/s), accelerations (rad/s^2).
    payload : optional specimen on the platform.
    load : optional constant external wrench (base frame; force at H, torque about H).

    Returns
    -------
    The motion-kinematics dict plus ``tau``, ``tau_P``, ``tau_M`` (3,) in N m
    (positive about +X_k), ``F`` (6,) = (F_1y, F_1z, F_2y, F_2z, F_3y, F_3z) rod
    forces on the platform in their leg frames (N), and ``A`` (6, 6) the
    Newton-Euler matrix whose conditioning guards force singularities.
    """
    kin = motion_kinematics(robot, alpha, ad, add)
    body = composite_body(robot, payload)
    load = load or Load()
    g_vec = ca.DM([0.0, 0.0, -robot.gravity_mps2])
    f_ext, n_ext = ca.DM(load.force_N), ca.DM(load.torque_Nm)

    rot = kin["R"]
    hpos = kin["pose"][0:3]
    a_h = kin["pose_ddot"][0:3]
    w, wd = kin["omega"], kin["omega_dot"]
    r_c = rot @ ca.DM(body.com)  # H -> C, base frame
    c_pos = hpos + r_c
    a_c = a_h + ca.cross(wd, r_c) + ca.cross(w, ca.cross(w, r_c))
    i_c = rot @ ca.DM(body.inertia) @ rot.T

    # Known forces on the platform: weight, external load, and the rods' inertia
    # along X_k (the prismatic guide cannot carry it, so the platform pushes it).
    force_rhs = body.mass * (a_c - g_vec) - f_ext
    moment_rhs = i_c @ wd + ca.cross(w, i_c @ w) - n_ext - ca.cross(hpos - c_pos, f_ext)
    cols = []
    for k in range(3):
        xk, yk, zk = leg_axes(k)
        arm = kin["H"][:, k] - c_pos
        a_hk = kin["H_ddot"][:, k]
        m_r = robot.rod_mass_kg[k]
        if m_r:
            f_x = -m_r * ca.dot(a_hk, xk) * xk
            force_rhs -= f_x
            moment_rhs -= ca.cross(arm, f_x)
        for e in (yk, zk):
            cols.append(ca.vertcat(e, skew(arm) @ e))
    a_mat = ca.horzcat(*cols)
    forces = ca.solve(a_mat, ca.vertcat(force_rhs, moment_rhs))

    tau_p, tau_m = [], []
    j_k, g_k = robot.J, robot.G
    for k in range(3):
        xk, yk, zk = leg_axes(k)
        f_y, f_z = forces[2 * k], forces[2 * k + 1]
        m_r = robot.rod_mass_kg[k]
        if m_r:
            # The coupler pushes the rod, which pushes the platform.
            extra = m_r * (kin["H_ddot"][:, k] - g_vec)
            f_y = f_y + ca.dot(extra, yk)
            f_z = f_z + ca.dot(extra, zk)
        b = robot.crank_length_m[k]
        tau_p.append(b * (-f_y * ca.sin(alpha[k]) + f_z * ca.cos(alpha[k])))
        tau_m.append(float(j_k[k]) * add[k] + float(g_k[k]) * ca.cos(alpha[k]))
    tau_p_v, tau_m_v = ca.vertcat(*tau_p), ca.vertcat(*tau_m)
    return {
        **kin,
        "tau": tau_p_v + tau_m_v,
        "tau_P": tau_p_v,
        "tau_M": tau_m_v,
        "F": forces,
        "A": a_mat,
        "C": c_pos,
    }


SVD_RATIO = 300.0  # s1/s5 beyond which condition_numbers takes the SVD (eigenvalue error eps (s1/s5)^2)
SVD_COND = 1e5  # condition numbers beyond which it takes the SVD (det error eps cond)


def condition_numbers(a_flat: np.ndarray) -> np.ndarray:
    """2-norm condition numbers of a stack of 6x6 matrices.

    Parameters
    ----------
    a_flat : (N, 36) column-major flattened matrices (CasADi's ``vec`` order).

    Returns
    -------
    (N,) condition numbers (inf where singular).
    """
    a = np.asarray(a_flat, dtype=float).reshape(-1, 6, 6).transpose(0, 2, 1)
    # The five largest singular values from the eigenvalues of A^T A (one symmetric solve, cheaper than
    # an SVD), the smallest from |det A| / (s1 ... s5): it keeps its accuracy when small (relative error
    # ~ eps cond, where the eigenvalue alone loses eps cond^2). The rest of the error, ~ eps (s1/s5)^2,
    # stays below 1e-10 while s1/s5 <= SVD_RATIO; other matrices (and non-finite ones) take the SVD.
    out = np.full(len(a), np.inf)
    finite = np.isfinite(a).all(axis=(1, 2))
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        lam = np.linalg.eigvalsh(np.matmul(a[finite].transpose(0, 2, 1), a[finite]))  # ascending
        s15 = np.sqrt(np.maximum(lam[:, 1:], 0.0))
        cond = s15[:, -1] * np.prod(s15, axis=1) / np.abs(np.linalg.det(a[finite]))
        good = (s15[:, -1] <= SVD_RATIO * s15[:, 0]) & (cond <= SVD_COND)
    idx = np.flatnonzero(finite)
    out[idx[good]] = cond[good]
    hard = np.setdiff1d(np.arange(len(a)), idx[good])
    if hard.size:
        s = np.linalg.svd(a[hard], compute_uv=False)
        with np.errstate(divide="ignore"):
            out[hard] = s[:, 0] / s[:, -1]
    return out


# ---------------------------------------------------------------------- linear in the parameters
BODY_NAMES = ("m", "mc_x", "mc_y", "mc_z", "I_xx", "I_xy", "I_xz", "I_yy", "I_yz", "I_zz")


def inertia_from_vector(v: ca.SX) -> ca.SX:
    """The symmetric 3x3 matrix of (xx, xy, xz, yy, yz, zz)."""
    return ca.vertcat(ca.horzcat(v[0], v[1], v[2]), ca.horzcat(v[1], v[3], v[4]), ca.horzcat(v[2], v[4], v[5]))


def barycentric_vector(mass: float, com: np.ndarray, inertia_c: np.ndarray) -> np.ndarray:
    """(10,) body parameters of ``BODY_NAMES`` from mass, mass centre (from H) and inertia about it.

    Parameters
    ----------
    mass : kg. com : (3,) m, platform frame. inertia_c : (3, 3) about the mass centre, platform axes.

    Returns
    -------
    (m, m c, I_H) with I_H = I_C + m (|c|^2 1 - c c^T) (parallel axes), the inertia about H.
    """
    c = np.asarray(com, float)
    i_h = np.asarray(inertia_c, float) + mass * (c @ c * np.eye(3) - np.outer(c, c))
    return np.concatenate([[mass], mass * c, i_h[np.triu_indices(3)]])


def inverse_dynamics_linear(
    robot: Robot, alpha: ca.SX, ad: ca.SX, add: ca.SX, body: ca.SX, crank_j: ca.SX, load: Load | None = None
) -> ca.SX:
    """Crank torques written linear in the moving body's and the parallelograms' inertial parameters.

    The platform's equations are taken about H (a point of the body) instead of its mass
    centre, so that they hold the body only through m, the first moment m c and the inertia
    about H, I_H (all in platform axes): the torque is then linear in them (the form
    identification needs). The geometry, the rods' masses, G_k and the load are the robot's.

    Parameters
    ----------
    alpha, ad, add : (3,) crank angles (rad), rates (rad/s), accelerations (rad/s^2).
    body : (10,) ``BODY_NAMES``: m (kg), m c (kg m), I_H upper triangle (kg m^2).
    crank_j : (3,) J_k, parallelogram inertia reduced to the crank (kg m^2).
    load : optional constant external wrench (force at H, torque about H, base frame).

    Returns
    -------
    (3,) crank torques (N m); equal to ``inverse_dynamics``'s ``tau`` for the same body.
    """
    kin = motion_kinematics(robot, alpha, ad, add)
    load = load or Load()
    g_vec = ca.DM([0.0, 0.0, -robot.gravity_mps2])
    rot = kin["R"]
    a_h = kin["pose_ddot"][0:3]
    w, wd = kin["omega"], kin["omega_dot"]
    first = rot @ body[1:4]  # m (C - H), base frame
    i_h = rot @ inertia_from_vector(body[4:10]) @ rot.T
    lin = body[0] * (a_h - g_vec) + ca.cross(wd, first) + ca.cross(w, ca.cross(w, first)) - ca.DM(load.force_N)
    ang = i_h @ wd + ca.cross(w, i_h @ w) + ca.cross(first, a_h - g_vec) - ca.DM(load.torque_Nm)
    basis = []
    for k in range(3):
        xk, yk, zk = leg_axes(k)
        arm = kin["H"][:, k] - kin["pose"][0:3]
        # A rod's inertia along its guide X_k is pushed by the platform (see inverse_dynamics).
        push = robot.rod_mass_kg[k] * ca.dot(kin["H_ddot"][:, k], xk) * xk
        lin += push
        ang += ca.cross(arm, push)
        basis += [ca.vertcat(e, ca.cross(arm, e)) for e in (yk, zk)]
    forces = ca.solve(ca.horzcat(*basis), ca.vertcat(lin, ang))
    out = []
    for k in range(3):
        _, yk, zk = leg_axes(k)
        in_plane = robot.rod_mass_kg[k] * (kin["H_ddot"][:, k] - g_vec)
        f_y = forces[2 * k] + ca.dot(in_plane, yk)
        f_z = forces[2 * k + 1] + ca.dot(in_plane, zk)
        b, a = robot.crank_length_m[k], alpha[k]
        out.append(b * (f_z * ca.cos(a) - f_y * ca.sin(a)) + crank_j[k] * add[k] + float(robot.G[k]) * ca.cos(a))
    return ca.vertcat(*out)
