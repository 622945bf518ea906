"""Model benchmark: DK + inverse dynamics throughput, printed, never asserted.

``run_model`` measures the batched crank torques (DK + the paper's inverse dynamics) on
the model's default path (C compiled from the graph), on CasADi's virtual machine, and
with a plain NumPy implementation of the same formulas (the "twin"), side by side in the
same run: machines here are shared and noisy, so the ratios are what counts.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from capaman_opt.model import compiled
from capaman_opt.model.model import Model
from capaman_opt.model.params import Robot

PHI = np.array([0.0, 2 * math.pi / 3, 4 * math.pi / 3])


# ---------------------------------------------------------------- NumPy twin
def numpy_dk(robot: Robot, alpha: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """MODEL.md section 5 in plain NumPy. alpha (N, 3) rad -> H (N, 3) m, R (N, 3, 3)."""
    b = np.array(robot.crank_length_m)
    h = np.array(robot.rod_length_m)
    rp = robot.platform_radius_m
    cp, sp = np.cos(PHI), np.sin(PHI)
    yk = b * np.cos(alpha)
    zk = h + b * np.sin(alpha)
    z = zk.mean(1)
    n1 = 2 / (3 * rp) * (zk * cp).sum(1)
    n2 = 2 / (3 * rp) * (zk * sp).sum(1)
    n3 = np.sqrt(1 - n1**2 - n2**2)
    phi = -np.arcsin(n1)
    psi = np.arctan2(n2, n3)
    c1, s1, c2, s2 = np.cos(phi), np.sin(phi), np.cos(psi), np.sin(psi)
    n = len(z)
    r0 = np.empty((n, 3, 3))  # Ry(phi) Rx(psi)
    r0[:, 0] = np.stack([c1, s1 * s2, s1 * c2], 1)
    r0[:, 1] = np.stack([np.zeros(n), c2, -s2], 1)
    r0[:, 2] = np.stack([-s1, c1 * s2, c1 * c2], 1)
    p = rp * np.stack([cp, sp, np.zeros(3)], 1)  # (3 legs, 3)
    q = np.einsum("nij,kj->nki", r0, p)
    u = q[:, :, 1] * cp - q[:, :, 0] * sp
    v = q[:, :, 0] * cp + q[:, :, 1] * sp
    a_, b_, y_ = u.sum(1), v.sum(1), yk.sum(1)
    theta = np.arctan2(b_, a_) - np.arccos(y_ / np.hypot(a_, b_))
    ct, st = np.cos(theta), np.sin(theta)
    w = yk - u * ct[:, None] - v * st[:, None]
    x = -2 / 3 * (w * sp).sum(1)
    y = 2 / 3 * (w * cp).sum(1)
    rz = np.zeros((n, 3, 3))
    rz[:, 0, 0], rz[:, 0, 1], rz[:, 1, 0], rz[:, 1, 1], rz[:, 2, 2] = ct, -st, st, ct, 1
    return np.stack([x, y, z], 1), rz @ r0


def numpy_tau(robot: Robot, alpha: np.ndarray, ad: np.ndarray, add: np.ndarray, h: float = 1e-4) -> np.ndarray:
    """The paper's inverse dynamics in NumPy; velocities and accelerations by central
    differences of the DK along alpha(t +- h) (second-order Taylor), 6x6 solves batched.
    """
    steps = [alpha + s * h * ad + 0.5 * (s * h) ** 2 * add for s in (-1.0, 0.0, 1.0)]
    (hm, rm), (h0, r0), (hp, rpl) = (numpy_dk(robot, a) for a in steps)
    a_h = (hp - 2 * h0 + hm) / h**2
    rd = (rpl - rm) / (2 * h)
    rdd = (rpl - 2 * r0 + rm) / h**2
    wsk = rd @ r0.transpose(0, 2, 1)
    w = np.stack([wsk[:, 2, 1], wsk[:, 0, 2], wsk[:, 1, 0]], 1)
    # d/dt (Rdot R^T) = Rddot R^T + Rdot Rdot^T; the second term is symmetric.
    wdsk = rdd @ r0.transpose(0, 2, 1)
    wd = np.stack([wdsk[:, 2, 1] - wdsk[:, 1, 2], wdsk[:, 0, 2] - wdsk[:, 2, 0], wdsk[:, 1, 0] - wdsk[:, 0, 1]], 1) / 2
    m = robot.platform_mass_kg
    ic = r0 @ np.array(robot.platform_inertia_kgm2) @ r0.transpose(0, 2, 1)
    g = np.array([0, 0, -robot.gravity_mps2])
    iw = np.einsum("nij,nj->ni", ic, w)
    rhs = np.concatenate([m * (a_h - g), np.einsum("nij,nj->ni", ic, wd) + np.cross(w, iw)], 1)
    rp = robot.platform_radius_m
    p = rp * np.stack([np.cos(PHI), np.sin(PHI), np.zeros(3)], 1)
    arms = np.einsum("nij,kj->nki", r0, p)
    n = len(alpha)
    amat = np.empty((n, 6, 6))
    for k in range(3):
        ey = np.array([-np.sin(PHI[k]), np.cos(PHI[k]), 0.0])
        ez = np.array([0.0, 0.0, 1.0])
        for j, e in enumerate((ey, ez)):
            amat[:, :3, 2 * k + j] = e
            amat[:, 3:, 2 * k + j] = np.cross(arms[:, k], e)
    f = np.linalg.solve(amat, rhs[:, :, None])[:, :, 0]
    b = np.array(robot.crank_length_m)
    tau_p = b * (-f[:, 0::2] * np.sin(alpha) + f[:, 1::2] * np.cos(alpha))
    return tau_p + robot.J * add + robot.G * np.cos(alpha)


# ---------------------------------------------------------------- runners
def _time(fn: Callable[[], object], repeat: int = 3) -> float:
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def random_states(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """N random crank states inside the workspace: angles 55..125 deg, speeds, accelerations (SI)."""
    rng = np.random.default_rng(seed)
    return (
        np.radians(rng.uniform(55, 125, (n, 3))),
        rng.uniform(-2, 2, (n, 3)),
        rng.uniform(-20, 20, (n, 3)),
    )


def run_model(print_line: Callable[[str], None], sizes: tuple[int, ...] = (10**3, 10**5, 10**6)) -> None:
    """Throughput of batched DK + inverse dynamics (crank torques): the model's default
    (compiled) path, CasADi's virtual machine and the NumPy twin, side by side in one run."""
    robot = Robot()
    t0 = time.perf_counter()
    model = Model(robot)
    vm = Model(robot, compiled=False)
    build = time.perf_counter() - t0
    f = model.tau_fun
    print_line(
        f"model: Functions built in {build * 1e3:.0f} ms; torque graph (DK + inverse dynamics) = "
        f"{f.n_instructions()} SX instructions, full evaluation graph = {model.id.n_instructions()}"
    )
    t0 = time.perf_counter()
    model.numeric("tau_fun")
    load = time.perf_counter() - t0
    how = (
        f"compiled to C (loaded or built in {load:.2f} s; cache {compiled.cache_dir()})"
        if model.compiled
        else "CasADi's virtual machine (no C compiler, or CAPAMAN_OPT_JIT=0)"
    )
    print_line(f"model: default evaluation path: {how}")
    a, ad, add = random_states(1000)
    ref = model.torques(a, ad, add)
    err = np.abs(numpy_tau(robot, a, ad, add) - ref).max()
    err_vm = np.abs(vm.torques(a, ad, add) - ref).max()
    print_line(f"model: NumPy twin agrees to {err:.1e} N m (finite-difference derivatives), the VM to {err_vm:.1e} N m")
    print_line(
        f"{'samples':>9} | {'default':>12} | {'CasADi VM':>12} | {'NumPy twin':>12} | default vs NumPy | "
        f"VM vs NumPy | us/sample (default)"
    )
    for n in sizes:
        _model_row(print_line, robot, model, vm, n)


def _model_row(print_line: Callable[[str], None], robot: Robot, model: Model, vm: Model, n: int) -> None:
    a, ad, add = random_states(n)
    rep = 3 if n <= 10**5 else 1
    model.torques(a[:2], ad[:2], add[:2])
    t_def = _time(lambda: model.torques(a, ad, add), rep)
    t_vm = _time(lambda: vm.torques(a, ad, add), rep)
    t_np = _time(lambda: numpy_tau(robot, a, ad, add), rep)

    def rate(t: float) -> str:
        return f"{n / t:>9.3g}/s"

    print_line(
        f"{n:>9} | {rate(t_def):>12} | {rate(t_vm):>12} | {rate(t_np):>12} | {t_np / t_def:>15.2f}x | "
        f"{t_np / t_vm:>10.2f}x | {t_def / n * 1e6:>8.2f}"
    )


def run(print_line: Callable[[str], None] = print, quick: bool = False) -> None:
    """The model benchmark lines (``quick``: 10^3 and 10^4 samples only)."""
    run_model(print_line, (10**3, 10**4) if quick else (10**3, 10**5, 10**6))
