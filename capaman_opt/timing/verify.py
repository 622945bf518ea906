"""Checks before and after a timing solve: what no timing can change (reachability, the
geometric limits, the static torque at the ends, points where no (a, b) meets the limits),
and the dense check of a solved timing against every limit."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from capaman_opt.limits import LimitCheck, Limits, check, sentence, violations
from capaman_opt.model.model import Evaluation, Model
from capaman_opt.motion import Trajectory
from capaman_opt.timing.coefficients import feasible, jerk_and_torque_rate, max_feasible_b
from capaman_opt.timing.paths import CrankPath
from capaman_opt.timing.schedules import PathSchedule, Schedule

GEOMETRIC = ("crank_range", "stroke", "cone", "parasitic_rotation", "dk_margin", "cond")


def _static_evaluation(model: Model, alpha: np.ndarray, t: np.ndarray) -> Evaluation:
    z = np.zeros_like(alpha)
    return model.evaluate(Trajectory(t, alpha, z, z.copy()))


class _Where(Sequence):
    """Words for the samples of a path, made only for the one a message names."""

    def __init__(self, path: CrankPath, sigma: np.ndarray, waypoints: bool) -> None:
        self.path, self.sigma, self.waypoints = path, sigma, waypoints

    def __len__(self) -> int:
        return len(self.sigma)

    def __getitem__(self, i: int | slice) -> str | list[str]:
        if isinstance(i, slice):
            return [self[j] for j in range(*i.indices(len(self)))]
        w = self.path.where(float(self.sigma[i]))
        return w.removeprefix("at ") if self.waypoints else f"the path {w}"


def check_geometry(model: Model, path: CrankPath, limits: Limits, n: int = 2000) -> list[str]:
    """Check what no timing can change: reachability and the geometric limits along the path.

    Raises InputError naming the (1-based) waypoint, or the place between waypoints, where
    the crank angles have no real pose.

    Returns
    -------
    Sentences naming each geometric limit that the path breaks, and where
    ("angle of crank 1 is 120 deg at waypoint 2, beyond alpha_max_deg = 110 deg").
    """
    table = f"[{path.table}]"
    for label, sigma in (("waypoints", path.waypoint_sigma), ("path", np.linspace(0.0, 1.0, n))):
        alpha = path.derivs(sigma)[0]
        model.require_reachable(alpha, _Where(path, sigma, label == "waypoints"), table)
    sigma = np.union1d(np.linspace(0.0, 1.0, n), path.waypoint_sigma)
    ev = _static_evaluation(model, path.derivs(sigma)[0], sigma)
    broken = violations([c for c in check(ev, limits) if c.name in GEOMETRIC])
    return [sentence(c, path.where(float(sigma[c.index])), against_key=True) for c in broken]


def static_words(model: Model, path: CrankPath, limits: Limits) -> list[str]:
    """Static torque above the torque limits where the motion starts and ends at rest.

    (At an interior waypoint the cranks pass through rest while accelerating, so the
    static torque bounds nothing there; the maximum velocity curve check covers it.)
    """
    alpha = path.derivs(np.array([0.0, 1.0]))[0]
    z = np.zeros_like(alpha)
    g = np.abs(model.torques(alpha, z, z))
    out = []
    for key, bound in (("torque_Nm", limits.torque), ("stall_torque_Nm", limits.stall_torque)):
        if bound is None:
            continue
        for i, sigma in enumerate((0.0, 1.0)):
            cranks = [k + 1 for k in range(3) if g[i, k] > bound]
            if cranks:
                who = f"crank {cranks[0]}" if len(cranks) == 1 else "cranks " + ", ".join(map(str, cranks))
                worst = float(g[i, [k - 1 for k in cranks]].max())
                out.append(
                    f"limit {key} = {bound:.4g} N m is below the static torque {worst:.4g} N m of {who} "
                    + path.where(sigma)
                )
    return out


def mvc_words(path: CrankPath, coef: dict, sig: np.ndarray, limits: Limits, at_stop: np.ndarray) -> list[str]:
    """Points where no (a, b) meets the limits (b = 0 where the grid stops the path)."""
    bmax = max_feasible_b(coef, limits, iters=0)  # only whether some b is feasible: no bisection
    bad = np.flatnonzero((bmax < 0) | (at_stop & ~feasible(coef, limits, np.zeros(len(sig)))))
    if bad.size == 0:
        return []
    p = int(bad[0])
    g = coef["g"][p]
    k = int(np.argmax(np.abs(g)))
    return [
        f"no speed or acceleration keeps every torque within the limits {path.where(float(sig[p]))} "
        f"(static torque of crank {k + 1} is {abs(g[k]):.4g} N m there)"
    ]


def dense(model: Model, sched: Schedule, limits: Limits, per_interval: int) -> tuple[Evaluation, list[LimitCheck]]:
    """Evaluate a timing on its dense check grid and check every limit there (jerk and torque
    rate of a path timing exactly, from the path coefficients)."""
    t, side = sched.dense_times(per_interval)
    ev = model.evaluate(sched.sample_sided(t, side))
    kw = {}
    if (limits.jerk is not None or limits.torque_rate is not None) and isinstance(sched, PathSchedule):
        jerk, rate = jerk_and_torque_rate(model, sched.path, sched, t, side)
        kw = {"jerk": jerk, "torque_rate": rate}
    return ev, check(ev, limits, **kw)
