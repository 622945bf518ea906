"""Simulation of a given crank motion: sample the law, evaluate the model, check limits.

Pure core (no files, no printing): ``simulate(motion, model, limits)`` returns a
``Simulation`` that the ``simulate`` verb writes out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from capaman_opt.errors import InputError
from capaman_opt.limits import LimitCheck, Limits, check, limits_report
from capaman_opt.model.model import Evaluation, Model
from capaman_opt.motion import MotionLaw, uniform_times


@dataclass
class Simulation:
    """Result of ``simulate``.

    Attributes
    ----------
    motion : the motion simulated.
    model : the model used.
    evaluation : the motion evaluated at the export rate.
    checks : limit checks (empty when no limits are given).
    """

    motion: MotionLaw
    model: Model
    evaluation: Evaluation
    checks: list[LimitCheck]

    def to_dict(self, problem: dict, rate_hz: float, peaks: dict) -> dict:
        """The record of summary.json (versions added by the writer); ``peaks`` of every exported column."""
        ev = self.evaluation
        return {"problem": problem, "samples": ev.traj.n, "rate_hz": rate_hz, "duration_s": ev.traj.duration,
                "peaks": peaks, "limits": limits_report(self.checks),
                "within_limits": all(c.ok for c in self.checks)}  # fmt: skip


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


def simulate(motion: MotionLaw, model: Model, limits: Limits | None = None, rate_hz: float = 1000.0) -> Simulation:
    """Evaluate a crank motion at ``rate_hz`` and check it against the limits.

    Parameters
    ----------
    motion : the crank motion (any motion law).
    model : the model (parameters, payload, load).
    limits : the limits to check (None: none checked).
    rate_hz : sampling rate (Hz).

    Returns
    -------
    Simulation. Raises InputError when the motion leaves the DK's validity region or the
    crank range (naming the waypoint or the sample time).
    """
    check_reachable(model, motion, limits)
    t = uniform_times(motion.duration, rate_hz, t0=motion.t_start)
    traj = motion.sample(t)
    if limits is not None:
        _check_range(traj.alpha, limits, lambda i: f"t = {t[i]:.6g} s")
    ev = model.evaluate(traj)
    checks = check(ev, limits) if limits is not None else []
    return Simulation(motion, model, ev, checks)
