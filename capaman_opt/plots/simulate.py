"""Figures of evaluated motions (matplotlib, Agg backend, no display needed).

``fig4(ev)`` lays an evaluation out like the paper's Fig. 4: (a) crank angles,
(b) theta, (c) z, (d) z_dot, (e) z_ddot, (f) theta_dot, (g) theta_ddot and
(h) tau, tau_P, tau_M. Units on every axis.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from capaman_opt.limits import Limits  # noqa: E402
from capaman_opt.model.model import Evaluation  # noqa: E402

COLORS = ("tab:blue", "tab:orange", "tab:green")


def fig4(ev: Evaluation, title: str = "", limits: Limits | None = None) -> Figure:
    """The paper's Fig. 4 layout for any evaluated motion.

    Parameters
    ----------
    ev : evaluated trajectory.
    title : figure title.
    limits : if given, the torque limit is drawn on panel (h).

    Returns
    -------
    A matplotlib Figure (the caller saves and closes it).
    """
    t = ev.t
    deg = np.degrees
    fig, axs = plt.subplots(4, 2, figsize=(11, 11), sharex=True, constrained_layout=True)
    ax = axs.ravel()
    for k in range(3):
        ax[0].plot(t, deg(ev.traj.alpha[:, k]), color=COLORS[k], label=f"alpha{k + 1}")
    _panel(ax[0], "(a) crank angles", "alpha (deg)", legend=True)
    panels = [
        (ax[1], deg(ev.pose[:, 3]), "(b) rotation theta", "theta (deg)"),
        (ax[2], ev.pose[:, 2] * 1e3, "(c) height z of H", "z (mm)"),
        (ax[3], ev.pose_dot[:, 2] * 1e3, "(d) z velocity", "z_dot (mm/s)"),
        (ax[4], ev.pose_ddot[:, 2], "(e) z acceleration", "z_ddot (m/s^2)"),
        (ax[5], deg(ev.pose_dot[:, 3]), "(f) theta rate", "theta_dot (deg/s)"),
        (ax[6], deg(ev.pose_ddot[:, 3]), "(g) theta acceleration", "theta_ddot (deg/s^2)"),
    ]
    for a, y, name, lab in panels:
        a.plot(t, y, color="k")
        _panel(a, name, lab)
    h = ax[7]
    for k in range(3):
        h.plot(t, ev.tau[:, k], color=COLORS[k], lw=1.8, label=f"tau{k + 1}")
        h.plot(t, ev.tau_P[:, k], color=COLORS[k], ls="--", lw=1.0, label=f"tauP{k + 1}")
        h.plot(t, ev.tau_M[:, k], color=COLORS[k], ls=":", lw=1.0, label=f"tauM{k + 1}")
    if limits is not None and limits.torque is not None:
        for s in (1, -1):
            h.axhline(s * limits.torque, color="r", lw=0.8, ls="-.", label="torque limit" if s > 0 else None)
    _panel(h, "(h) crank torques: total, platform (P), parallelograms (M)", "torque (N m)", legend=True, ncol=3)
    for a in axs[-1]:
        a.set_xlabel("t (s)")
    if title:
        fig.suptitle(title)
    return fig


def _panel(a: plt.Axes, title: str, ylabel: str, legend: bool = False, ncol: int = 1) -> None:
    a.set_title(title, fontsize=10, loc="left")
    a.set_ylabel(ylabel)
    a.grid(True, alpha=0.3)
    if legend:
        a.legend(fontsize=7, ncol=ncol, loc="best")
