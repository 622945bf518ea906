"""Simulation of a given crank motion: sample the law, evaluate the model, check limits.

Pure core (no files, no printing): ``simulate(problem)`` returns a
``Simulation`` that the ``simulate`` verb writes out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from capaman_opt.errors import InputError
from capaman_opt.io.problem_file import Problem
from capaman_opt.limits import LimitCheck, Limits, check
from capaman_opt.model.model import Evaluation, Model
from capaman_opt.motion import MotionLaw, uniform_times


@dataclass
class Simulation:
    """Result of ``simulate``.

    Attributes
    ----------
    problem : the problem simulated.
    model : the model used.
    evaluation : the motion evaluated at the export rate.
    checks : limit checks (empty when the problem has no ``[limits]``).
    """

    problem: Problem
    model: Model
    evaluation: Evaluation
    checks: list[LimitCheck]


def check_reachable(model: Model, motion: MotionLaw, limits: Limits | None) -> None:
    """Refuse a motion whose key angles (waypoints, table rows) are outside the reachable set.

    Raises InputError naming the (1-based) waypoint or the time, its angles and the bound.
    """
    keys = motion.key_angles()
    labels = motion.key_labels()
    model.require_reachable(keys, labels)
    if limits is not None:
        _check_range(keys, limits, lambda i: f"[motion] {labels[i]}")


def _check_range(alpha: np.ndarray, limits: Limits, where) -> None:
    lo = -math.inf if limits.alpha_min is None else limits.alpha_min
    hi = math.inf if limits.alpha_max is None else limits.alpha_max
    tol = 1e-9
    out = np.argwhere((alpha < lo - tol) | (alpha > hi + tol))
    if out.size:
        i, k = out[0]
        raise InputError(
            f"{where(i)}: crank {k + 1} at {math.degrees(alpha[i, k]):.6g} deg is outside the crank range "
            f"[{math.degrees(lo):g}, {math.degrees(hi):g}] deg of [limits]"
        )


def simulate(problem: Problem, rate_hz: float | None = None, model: Model | None = None) -> Simulation:
    """Evaluate the problem's ``[motion]`` at the export rate.

    Parameters
    ----------
    problem : a parsed problem with a ``[motion]`` table.
    rate_hz : sampling rate (default: ``[export] rate_hz``).
    model : a model to reuse (default: built from the problem's parameters).

    Returns
    -------
    Simulation. Raises InputError when the motion is missing, leaves the DK's
    validity region or the crank range (naming the sample time).
    """
    if problem.motion is None:
        raise problem.source.error(None, None, "no [motion] table: nothing to simulate")
    if problem.motion_options.get("optimise_times"):
        raise problem.source.error(
            "motion", "times_s", '"optimise" asks for an optimisation: use `capaman-opt optimise`'
        )
    model = model or Model(problem.robot, problem.payload, problem.load)
    check_reachable(model, problem.motion, problem.limits)
    rate = rate_hz or problem.export.rate_hz
    t = uniform_times(problem.motion.duration, rate, t0=problem.motion.t_start)
    traj = problem.motion.sample(t)
    if problem.limits is not None:
        _check_range(traj.alpha, problem.limits, lambda i: f"t = {t[i]:.6g} s")
    ev = model.evaluate(traj)
    checks = check(ev, problem.limits) if problem.limits is not None else []
    return Simulation(problem, model, ev, checks)
