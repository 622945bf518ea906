"""Benchmark lines of the timing module (printed, never asserted), for ``capaman-opt bench``.

On the paper's path (60 -> 120 -> 60 deg, straight in crank space) under a torque and a
speed limit: for 50, 200 and 1000 grid intervals, the time to build the NLP (once per
structure; cached after), to compute the path data (the (a, b) coefficients, through
the model), and to solve, for ``min_time`` and for ``min_torque_squared`` in 1 s. Then
TOPP-RA (PyPI ``toppra``, if installed) on the same path, limits and inverse dynamics,
measured in the same run: its setup (constraints, path, algorithm object) and its solve
(parameterisation and trajectory), and how far its outputs go beyond the torque limit
on a dense resampling, next to ours.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from capaman_opt import timing as T
from capaman_opt.limits import Limits
from capaman_opt.model.model import Model

DEG = math.pi / 180
PATH = np.radians([[60, 60, 60], [120, 120, 120], [60, 60, 60]])
TORQUE, SPEED = 1.5, 300.0  # N m, deg/s


def _overshoot(model: Model, t: np.ndarray, alpha: np.ndarray, ad: np.ndarray, add: np.ndarray) -> tuple[float, float]:
    """Largest excess over the torque and speed limits, in % of the limits."""
    tau = model.torques(alpha, ad, add)
    return 100 * (np.max(np.abs(tau)) / TORQUE - 1), 100 * (np.max(np.abs(ad)) / (SPEED * DEG) - 1)


def run(print_line: Callable[[str], None] = print, quick: bool = False) -> None:
    """Print the timing benchmark lines (``quick``: 50 and 200 grid intervals only)."""
    model = Model()
    lim = Limits(torque=TORQUE, speed=SPEED * DEG)
    path = T.LinearPath(PATH)
    sizes = (50, 200) if quick else (50, 200, 1000)
    print_line(
        f"timing: paper's path 60-120-60 deg, |tau| <= {TORQUE} N m, |alpha_dot| <= {SPEED:g} deg/s; "
        "build = NLP construction (once per structure, then cached), data = path coefficients through the model"
    )
    print_line(
        f"timing: {'N':>5} | {'objective':<18} | {'build (s)':>9} | {'data (s)':>8} | {'solve (s)':>9} | "
        f"{'repeat (s)':>10} | {'iter':>4} | result"
    )
    for n in sizes:
        for kind, dur in (("min_time", None), ("min_torque_squared", (1.0, 1.0))):
            pb = T.TimingProblem(path, lim, T.Objective(kind), duration=None if dur is None else 1.0, model=model)
            method = T.PathMethod(pb, T.Transcription(grid_points=n))
            t0 = time.perf_counter()
            method.prepare()  # the grid and the path coefficients at its constraint points
            if kind == "min_torque_squared":
                method.energy_coefficients()
            data = time.perf_counter() - t0
            _, start = method.initial(1.0 if dur else 0.6)  # the paper's timing: the NLP's start and scale
            sol = method.solve(kind, dur, start, None, kind)
            again = method.solve(kind, dur, start, None, kind)  # cached solver, new call
            build = sol.build_s  # the solver's construction, when it was first built
            res = (
                f"T = {sol.schedule.duration:.6f} s" if kind == "min_time" else f"int tau^2 dt = {sol.f:.6f} N^2 m^2 s"
            )
            status = "" if sol.success else f" ({sol.return_status})"
            print_line(
                f"timing: {n:>5} | {kind:<18} | {build:>9.3f} | {data:>8.3f} | {sol.solve_s:>9.3f} | "
                f"{again.solve_s:>10.3f} | {sol.iterations:>4} | {res}{status}"
            )
    ours = T.solve(T.TimingProblem(path, lim, model=model), T.Transcription(grid_points=1000))
    tt = np.linspace(0.0, ours.duration, 50001)
    tr = ours.sample(tt)
    o_tau, o_v = _overshoot(model, tt, tr.alpha, tr.alpha_dot, tr.alpha_ddot)
    print_line(
        f"timing: capaman_opt min_time N = 1000: T = {ours.duration:.6f} s; dense resampling (50 per interval): "
        f"torque {o_tau:+.3f} %, speed {o_v:+.3f} % vs the limits"
    )
    _toppra(print_line, model, ours.duration)


def _toppra(print_line: Callable[[str], None], model: Model, ours: float) -> None:
    try:
        import toppra
        import toppra.algorithm as algo
        import toppra.constraint as constraint
    except ImportError:
        print_line("timing: TOPP-RA not installed (pip install toppra, in the test extra): comparison skipped")
        return
    toppra.setup_logging("WARNING")

    def inv_dyn(q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        return model.torques(q[None], qd[None], qdd[None])[0]

    for parametrizer in ("ParametrizeConstAccel", "ParametrizeSpline"):
        t0 = time.perf_counter()
        # Two straight segments with a stop between: one TOPP-RA problem per segment.
        halves = [toppra.SplineInterpolator([0.0, 1.0], PATH[j : j + 2]) for j in range(2)]
        vlim = np.array([[-SPEED * DEG, SPEED * DEG]] * 3)
        tlim = np.array([[-TORQUE, TORQUE]] * 3)
        insts = []
        for h in halves:
            cs = [
                constraint.JointVelocityConstraint(vlim),
                constraint.JointTorqueConstraint(
                    inv_dyn, tlim, np.zeros(3), discretization_scheme=constraint.DiscretizationType.Interpolation
                ),
            ]
            insts.append(algo.TOPPRA(cs, h, gridpoints=np.linspace(0, 1, 1001), parametrizer=parametrizer))
        setup = time.perf_counter() - t0
        t0 = time.perf_counter()
        trajs = [inst.compute_trajectory(0, 0) for inst in insts]
        solve = time.perf_counter() - t0
        if any(tr is None for tr in trajs):
            print_line(f"timing: TOPP-RA ({parametrizer}) found no parameterisation")
            continue
        total = sum(tr.duration for tr in trajs)
        worst_tau = worst_v = -math.inf
        for tr in trajs:
            tt = np.linspace(0.0, tr.duration, 25001)
            o = _overshoot(model, tt, tr(tt), tr(tt, 1), tr(tt, 2))
            worst_tau, worst_v = max(worst_tau, o[0]), max(worst_v, o[1])
        print_line(
            f"timing: TOPP-RA 1001 gridpoints, Interpolation, {parametrizer}: setup {setup:.3f} s, "
            f"solve {solve:.3f} s; T = {total:.6f} s ({100 * (total / ours - 1):+.3f} % vs capaman_opt); "
            f"dense resampling: torque {worst_tau:+.3f} %, speed {worst_v:+.3f} % vs the limits"
        )
