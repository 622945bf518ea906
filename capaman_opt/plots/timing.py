"""Figures of a timing result: the optimal timing against the initial one (matplotlib, Agg).

``timing_figure(result, limits)``: crank angles, speeds and torques against time, the
optimal timing solid and the initial (the paper's cubic timing, or the given motion)
dashed, with the limit lines. ``phase_figure(result)``: the phase plane b(sigma) =
sigma_dot^2 of both timings with the maximum velocity curve (the largest b at which the
limits can be met at each sigma). Units on every axis.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from capaman_opt.limits import Limits
from capaman_opt.timing import TimingResult

if TYPE_CHECKING:  # matplotlib is imported when a figure is made (it takes a third of a second)
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

COLORS = ("tab:blue", "tab:orange", "tab:green")
DPI = 110


def _figure(**kw) -> Figure:
    from matplotlib.figure import Figure

    return Figure(**kw)  # no pyplot: nothing to register or close, and a lighter import


def timing_figure(result: TimingResult, limits: Limits | None = None, title: str = "") -> Figure:
    """Crank angles, speeds and torques of the optimal and the initial timing.

    Parameters
    ----------
    result : a timing result with a motion (``result.evaluation`` not None).
    limits : the limits to draw (torque, speed; the torque-speed line's stall torque).
    title : figure title.

    Returns
    -------
    A matplotlib Figure (the caller saves and closes it).
    """
    if result.evaluation is None:
        raise ValueError("timing_figure: the result has no motion to plot")
    ev = result.evaluation
    ini = result.initial.evaluation if result.initial is not None else None
    fig = _figure(figsize=(10, 10.5))
    axs = fig.subplots(3, 1, sharex=True)
    # Fixed margins and legend places: the automatic ones re-measure every text and line (most of the render).
    fig.subplots_adjust(left=0.08, right=0.98, top=0.93, bottom=0.11, hspace=0.18)
    series = (
        ("(a) crank angles", "alpha (deg)", lambda e: np.degrees(e.traj.alpha)),
        ("(b) crank speeds", "alpha_dot (deg/s)", lambda e: np.degrees(e.traj.alpha_dot)),
        ("(c) crank torques", "tau (N m)", lambda e: e.tau),
    )
    for a, (name, ylabel, get) in zip(axs, series, strict=True):
        y = get(ev)
        for k in range(3):
            a.plot(ev.t, y[:, k], color=COLORS[k], lw=1.6, label=f"crank {k + 1}, optimal")
            if ini is not None:
                a.plot(ini.t, get(ini)[:, k], color=COLORS[k], lw=1.0, ls="--", label=f"crank {k + 1}, initial")
        a.set_title(name, fontsize=10, loc="left")
        a.set_ylabel(ylabel)
        a.grid(True, alpha=0.3)
    if limits is not None:
        _limit_lines(axs[1], None if limits.speed is None else np.degrees(limits.speed), "speed limit")
        _limit_lines(axs[2], limits.torque, "torque limit")
        if limits.stall_torque is not None and limits.stall_torque != limits.torque:
            _limit_lines(axs[2], limits.stall_torque, "stall torque", ls=":")
    entries: dict[str, object] = {}
    for a in (axs[2], axs[1]):  # crank lines and torque limits, then the speed limit
        for h, lab in zip(*a.get_legend_handles_labels(), strict=True):
            entries.setdefault(lab, h)
    fig.legend(list(entries.values()), list(entries), fontsize=7, ncol=5, loc="lower center", frameon=False)
    axs[-1].set_xlabel("t (s)", labelpad=1)
    label = result.initial.label if result.initial is not None else ""
    sub = (
        f"optimal ({result.objective}, {result.duration:.4g} s, solid) vs initial ({label}, "
        f"{result.initial.schedule.duration:.4g} s, dashed)"
        if result.initial is not None and result.duration is not None
        else ""
    )
    fig.suptitle(f"{title}\n{sub}" if title else sub, fontsize=10)
    return fig


def _limit_lines(a: Axes, value: float | None, label: str, ls: str = "-.") -> None:
    if value is None:
        return
    for s in (1, -1):
        a.axhline(s * value, color="r", lw=0.9, ls=ls, label=label if s > 0 else None)


def phase_figure(result: TimingResult, title: str = "") -> Figure:
    """The phase plane b(sigma) = sigma_dot^2 of the optimal and the initial timing, with its bound.

    Parameters
    ----------
    result : a timing result with ``result.phase`` (path retiming, or shared cubic times).
    title : figure title.

    Returns
    -------
    A matplotlib Figure; when the result has no phase plane (per-crank times, whose
    crank-space path depends on the timing), a figure saying so.
    """
    fig = _figure(figsize=(10, 5.5))
    a = fig.subplots()
    fig.subplots_adjust(left=0.08, right=0.98, top=0.88, bottom=0.1)
    ph = result.phase
    if ph is None:
        a.text(0.5, 0.5, "no phase plane: with per-crank segment times the path itself depends on the timing",
               ha="center", va="center", transform=a.transAxes)  # fmt: skip
        a.set_axis_off()
        return fig
    shown = np.concatenate([ph.b[np.isfinite(ph.b)], ph.b_initial[np.isfinite(ph.b_initial)]])
    top = 1.6 * float(np.max(shown)) if shown.size and np.max(shown) > 0 else 1.0
    bounded = np.isfinite(ph.b_max) & (ph.b_max < 10 * top)
    if bounded.any():
        bmax = np.where(ph.b_max < 0, 0.0, np.minimum(ph.b_max, 10 * top))
        a.fill_between(ph.sigma, bmax, 10 * top, color="0.85", label="above the maximum velocity curve (infeasible)")
        a.plot(ph.sigma, bmax, color="r", lw=1.0, label="maximum velocity curve b_max(sigma)")
    else:
        title = (title or "phase plane") + " (no torque, speed or acceleration limit bounds b here)"
    if np.any(np.isfinite(ph.b_initial)):
        a.plot(ph.sigma, ph.b_initial, color="k", ls="--", lw=1.0, label="initial timing")
    a.plot(ph.sigma, ph.b, color="tab:blue", lw=1.8, label=f"optimal ({result.objective})")
    last = len(ph.waypoint_sigma) - 1
    for j, s in enumerate(ph.waypoint_sigma):
        a.axvline(s, color="0.5", lw=0.6, ls=":")
        ha = "left" if j == 0 else ("right" if j == last else "center")
        a.annotate(f" waypoint {j + 1} ", (s, top * 0.02), fontsize=7, ha=ha, va="bottom", color="0.35")
    a.set_ylim(0, top)
    a.set_xlim(0, 1)
    a.set_xlabel("path parameter sigma (1)")
    a.set_ylabel("b = sigma_dot^2 (1/s^2)")
    a.grid(True, alpha=0.3)
    a.legend(fontsize=8, loc="upper right")
    a.set_title((title or "phase plane") + (f"\n{ph.note}" if ph.note else ""), fontsize=9, loc="left")
    return fig
