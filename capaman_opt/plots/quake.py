"""Figures of earthquake reproductions (matplotlib, Agg backend, no display needed).

- :func:`tracking`: target vs reproduced displacement and acceleration of H per
  mapped axis, violation intervals shaded;
- :func:`torque_speed` / :func:`torque_speed_ev`: crank torques and speeds against
  their limits, the worst sample of each marked;
- :func:`rotation` / :func:`rotation_ev`: the parasitic rotation (theta, phi, psi
  from home);
- :func:`spectra`: target vs reproduced 5 %-damped pseudo-acceleration spectra per axis.

Table time on the bottom axis, record time (table time / time scale) on the top
axis. Units on every axis. Each function returns a Figure (``matplotlib.figure.Figure``,
no pyplot state); the caller saves it.

The margins are fixed in inches (``_figure``), not found by constrained layout: the
layout engine measured every tick label again and cost more than drawing the curves
(0.25-0.4 s of 0.4-0.55 s per figure).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.ticker import ScalarFormatter

from capaman_opt.limits import DEG, LimitCheck, Limits
from capaman_opt.model.model import Evaluation
from capaman_opt.quake.feasibility import QuakeCheck
from capaman_opt.quake.target import AXES, PlatformTarget
from capaman_opt.quake.verdict import Violation

COLORS = ("tab:blue", "tab:orange", "tab:green")
STYLES = ("-", "--", ":")  # so that equal cranks (a vertical motion) stay visible
TARGET = dict(color="0.55", lw=2.6, alpha=0.8)
REPRO = dict(color="tab:red", lw=0.9)


def _figure(
    size: tuple[float, float],
    rows: int,
    cols: int,
    *,
    top_in: float = 1.0,
    bottom_in: float = 0.55,
    left_in: float = 0.85,
    right_in: float = 0.25,
    hspace_in: float = 0.6,
    wspace_in: float = 0.9,
    sharex: bool = True,
) -> tuple[Figure, np.ndarray]:
    """A figure with a (rows, cols) grid of axes and margins fixed in inches (room for the
    suptitle and the record-time axis on top, tick labels and axis labels around)."""
    w, h = size
    fig = Figure(figsize=size)
    axs = fig.subplots(rows, cols, sharex=sharex, squeeze=False)
    ah = (h - top_in - bottom_in - hspace_in * (rows - 1)) / rows
    aw = (w - left_in - right_in - wspace_in * (cols - 1)) / cols
    fig.subplots_adjust(
        left=left_in / w, right=1 - right_in / w, bottom=bottom_in / h, top=1 - top_in / h,
        hspace=hspace_in / ah, wspace=wspace_in / aw,
    )  # fmt: skip
    return fig, axs


def _record_axis(ax: Axes, target: PlatformTarget) -> None:
    """Record time on the top axis (t0 + t / T)."""
    rec = np.isfinite(target.t_record)
    if not rec.any():
        return
    T = target.time_scale
    t0 = float(target.t_record[rec][0] - target.t[rec][0] / T)
    sec = ax.secondary_xaxis("top", functions=(lambda t: t0 + t / T, lambda r: (r - t0) * T))
    sec.set_xlabel("record time (s)", fontsize=8)
    sec.tick_params(labelsize=8)


def _shade(ax: Axes, target: PlatformTarget, violations: Sequence[Violation]) -> None:
    t = target.t
    first = True
    for v in violations:
        for a, b in v.intervals:
            ax.axvspan(t[a], t[b] if b > a else t[a] + target.dt, color="r", alpha=0.15, lw=0,
                       label="limit exceeded" if first else None)  # fmt: skip
            first = False
    ramp = ~np.isfinite(target.t_record)
    if ramp.any():
        i = int(np.flatnonzero(ramp)[0])
        ax.axvspan(t[i], t[-1], color="0.85", alpha=0.5, lw=0, label="return ramp")


def tracking(
    target: PlatformTarget,
    ev: Evaluation | None,
    valid: np.ndarray | None,
    violations: Sequence[Violation],
    title: str = "",
) -> Figure:
    """Target vs reproduced displacement (mm) and acceleration (m/s^2) of H per mapped axis.

    Parameters
    ----------
    target : the platform target.
    ev : evaluation of the reproduced motion (its own time grid), or None.
    valid : unused rows of the target are where the IK failed (only for the legend).
    violations : shaded where a limit is exceeded.
    """
    m = len(target.axes)
    fig, axs = _figure((12, 2.8 * m + 1.2), m, 2, hspace_in=0.45)
    for j, a in enumerate(target.axes):
        k = AXES.index(a)
        d_ax, a_ax = axs[j]
        d_ax.plot(target.t, target.disp[:, j] * 1e3, label="target", **TARGET)
        a_ax.plot(target.t, target.accel[:, j], label="target", **TARGET)
        if ev is not None:
            te, de, ae = ev.t, ev.pose[:, k] - target.home_pose[k], ev.pose_ddot[:, k]
            if valid is not None and len(te) == int(np.count_nonzero(valid)) < len(target.t):
                # gaps where the IK failed stay gaps (no line drawn across them)
                te = target.t
                de, ae = (np.full(len(te), np.nan) for _ in range(2))
                de[valid], ae[valid] = ev.pose[:, k] - target.home_pose[k], ev.pose_ddot[:, k]
            d_ax.plot(te, de * 1e3, label="reproduced", **REPRO)
            a_ax.plot(te, ae, label="reproduced", **REPRO)
            # the largest difference where the motion was reproduced (target samples)
            if len(te) == len(target.t):
                d_err, a_err = de - target.disp[:, j], ae - target.accel[:, j]
            else:  # another grid (a fit): interpolate the reproduction onto the target's samples
                d_err = np.interp(target.t, te, de) - target.disp[:, j]
                a_err = np.interp(target.t, te, ae) - target.accel[:, j]
            for ax, err, unit, f in ((d_ax, d_err, "mm", 1e3), (a_ax, a_err, "m/s$^2$", 1.0)):
                if np.isfinite(err).any():
                    ax.text(0.01, 0.97, f"max |reproduced - target| = {np.nanmax(np.abs(err)) * f:.2g} {unit}",
                            transform=ax.transAxes, fontsize=8, va="top")  # fmt: skip
        for ax in (d_ax, a_ax):
            _shade(ax, target, violations)
            ax.grid(True, alpha=0.3)
        d_ax.set_ylabel(f"{a} displacement from home (mm)")
        a_ax.set_ylabel(f"{a} acceleration (m/s$^2$)")
        d_ax.set_title(f"({chr(97 + 2 * j)}) {a}: displacement of H", fontsize=10, loc="left")
        a_ax.set_title(f"({chr(98 + 2 * j)}) {a}: acceleration of H", fontsize=10, loc="left")
        if j == 0:
            d_ax.legend(fontsize=8, loc="upper right")
            for ax in (d_ax, a_ax):
                _record_axis(ax, target)
    if valid is not None and not np.all(valid):
        n_bad = int(np.count_nonzero(~valid))
        axs[0, 0].text(0.01, 0.02, f"not reproduced on {n_bad} samples: the IK failed (or was not attempted after "
                       "too many failures)", transform=axs[0, 0].transAxes, color="r", fontsize=8)  # fmt: skip
    for ax in axs[-1]:
        ax.set_xlabel("table time t (s)")
    if title:
        fig.suptitle(title)
    return fig


def _worst_marker(ax: Axes, t: np.ndarray, y: np.ndarray, i: int, c: LimitCheck, unit: str) -> None:
    color = "k" if c.ok else "r"
    ax.plot(t[i], y[i], "o", ms=8, mfc="none", mec=color, mew=1.6, zorder=5)
    ax.text(
        0.01, 0.03, f"o worst: {c.label}, {c.peak:.3g} {unit} at t = {c.t_s:.4g} s ({c.margin_rel * 100:.3g} % margin)",
        transform=ax.transAxes, fontsize=8, va="bottom", color=color,
        bbox=dict(boxstyle="round", fc="w", ec=color, alpha=0.85),
    )  # fmt: skip


def _torque_speed(
    t: np.ndarray,
    tau: np.ndarray,
    speed_deg: np.ndarray,
    index: np.ndarray,
    checks: Sequence[LimitCheck],
    limits: Limits,
    target: PlatformTarget | None,
    title: str,
) -> Figure:
    """Torques (N m) and speeds (deg/s) on grid ``t`` (NaN where not evaluated); ``index`` maps
    a check's sample index to the grid."""
    fig, axs = _figure((12, 7.5), 2, 1)
    ta, sa = axs[:, 0]
    for k in range(3):
        ta.plot(t, tau[:, k], color=COLORS[k], ls=STYLES[k], lw=0.9, label=f"tau{k + 1}")
        sa.plot(t, speed_deg[:, k], color=COLORS[k], ls=STYLES[k], lw=0.9, label=f"alphadot{k + 1}")
    for ax, bound, unit in ((ta, limits.torque, 1.0), (sa, limits.speed, DEG)):
        if bound is not None:
            for sg in (1, -1):
                ax.axhline(sg * bound / unit, color="r", ls="--", lw=1.0, label="limit" if sg > 0 else None)
    for ax, name, arr, unit in ((ta, "torque", tau, "N m"), (sa, "speed", speed_deg, "deg/s")):
        cs = [c for c in checks if c.name == name]
        if cs:
            w = min(cs, key=lambda c: c.margin_rel)
            _worst_marker(ax, t, arr[:, (w.crank or 1) - 1], int(index[w.index]), w, unit)
        elif np.isfinite(arr).any():  # no limit set: mark the largest value anyway
            i, k = np.unravel_index(int(np.nanargmax(np.abs(arr))), arr.shape)
            ax.plot(t[i], arr[i, k], "o", ms=8, mfc="none", mec="k", mew=1.6)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, ncol=4, loc="upper right")
    ta.set_ylabel("crank torque (N m)")
    sa.set_ylabel("crank speed (deg/s)")
    ta.set_title("(a) crank torques against the torque limit", fontsize=10, loc="left")
    sa.set_title("(b) crank speeds against the speed limit", fontsize=10, loc="left")
    sa.set_xlabel("table time t (s)")
    sa.set_xlim(t[0], t[-1])
    if target is not None:
        _record_axis(ta, target)
    if title:
        fig.suptitle(title)
    return fig


def torque_speed_ev(
    ev: Evaluation, checks: Sequence[LimitCheck], limits: Limits, target: PlatformTarget | None, title: str = ""
) -> Figure:
    """Crank torques (N m) and speeds (deg/s) of an evaluated motion against their limits, worst sample marked.

    Parameters
    ----------
    ev : evaluated motion.
    checks : its limit checks (the worst torque and speed checks are marked).
    limits : bounds drawn as lines.
    target : for the record-time axis (optional).
    """
    idx = np.arange(len(ev.t))
    return _torque_speed(ev.t, ev.tau, np.degrees(ev.traj.alpha_dot), idx, checks, limits, target, title)


def torque_speed(qc: QuakeCheck, title: str = "") -> Figure:
    """Torques and speeds of a feasibility check on the target's grid; gaps where the IK failed."""
    if qc.evaluation is None:
        return _empty("no sample could be evaluated: the IK failed everywhere", title)
    ev, tg = qc.evaluation, qc.target
    idx = np.flatnonzero(qc.valid)
    tau = np.full((len(tg.t), 3), np.nan)
    spd = np.full((len(tg.t), 3), np.nan)
    tau[idx], spd[idx] = ev.tau, np.degrees(ev.traj.alpha_dot)
    checks = [c for c in qc.checks if c.name not in ("ik", "ik_cond")]
    return _torque_speed(tg.t, tau, spd, idx, checks, qc.limits, tg, title)


def _rotation(t: np.ndarray, rot: np.ndarray, target: PlatformTarget, title: str) -> Figure:
    """theta, phi, psi (rad, (N, 3), NaN where not evaluated) minus home, in deg."""
    fig, grid = _figure((12, 7.5), 3, 1, hspace_in=0.45)
    axs = grid[:, 0]
    for j, (ax, n) in enumerate(zip(axs, ("theta", "phi", "psi"), strict=True)):
        dev = np.degrees(rot[:, j] - target.home_pose[3 + j])
        ax.plot(t, dev, color="k", lw=0.9)
        i = int(np.nanargmax(np.abs(dev)))
        rms = math.sqrt(float(np.nanmean(dev**2)))
        ax.plot(t[i], dev[i], "o", ms=6, mfc="none", mec="r", mew=1.5)
        ax.set_title(
            f"({'abc'[j]}) {n} - home ({_deg(target.home_pose[3 + j]):.4g} deg): peak {abs(dev[i]):.3g} deg "
            f"at t = {t[i]:.4g} s, RMS {rms:.3g} deg",
            fontsize=10, loc="left",
        )  # fmt: skip
        ax.set_ylabel(f"{n} - home (deg)")
        ax.grid(True, alpha=0.3)
        if abs(dev[i]) < 1e-6:  # zero up to round-off (e.g. phi, psi of a vertical motion): do not zoom on noise
            ax.set_ylim(-0.01, 0.01)
    axs[-1].set_xlabel("table time t (s)")
    axs[-1].set_xlim(t[0], t[-1])
    _record_axis(axs[0], target)
    if title:
        fig.suptitle(title + " — parasitic rotation of the platform")
    return fig


def rotation_ev(ev: Evaluation, target: PlatformTarget, title: str = "") -> Figure:
    """The parasitic rotation: theta, phi, psi minus their home values (deg) against table time."""
    return _rotation(ev.t, ev.pose[:, 3:6], target, title)


def rotation(qc: QuakeCheck, title: str = "") -> Figure:
    """:func:`rotation_ev` of a feasibility check, on the target's grid (gaps where the IK failed)."""
    if qc.evaluation is None:
        return _empty("no sample could be evaluated: the IK failed everywhere", title)
    rot = np.full((len(qc.target.t), 3), np.nan)
    rot[qc.valid] = qc.evaluation.pose[:, 3:6]
    return _rotation(qc.target.t, rot, qc.target, title)


def spectra(
    target: PlatformTarget, ev: Evaluation, periods: np.ndarray, title: str = "", damping: float = 0.05
) -> Figure:
    """Target vs reproduced pseudo-acceleration spectra Sa (m/s^2) per axis, periods in table time.

    The reproduced acceleration is interpolated onto the target's grid first, so
    both spectra are computed on the same samples. Record periods (table / T) on top.
    """
    m = len(target.axes)
    from capaman_opt.quake.spectra import response_spectrum  # SciPy: only the fit draws spectra

    fig, axs = _figure((4.6 * m + 1, 4.4), 1, m, sharex=False, top_in=0.95, bottom_in=0.6, wspace_in=0.95)
    per = np.asarray(periods, float)
    T = target.time_scale
    for j, a in enumerate(target.axes):
        ax = axs[0, j]
        k = AXES.index(a)
        ach = np.interp(target.t, ev.t, ev.pose_ddot[:, k])
        sa_t = response_spectrum(target.accel[:, j], target.dt, per, damping)
        sa_a = response_spectrum(ach, target.dt, per, damping)
        ax.loglog(per, sa_t, label="target", **TARGET)
        ax.loglog(per, sa_a, label="reproduced", **REPRO)
        ratio = sa_a / sa_t
        ax.set_title(
            f"({'abc'[j]}) {a}: Sa ratio {ratio.min():.2f}..{ratio.max():.2f} (mean {ratio.mean():.2f})",
            fontsize=10, loc="left",
        )  # fmt: skip
        ax.set_xlabel("period in table time (s)")
        ax.set_ylabel(f"Sa, {damping * 100:g} % damping (m/s$^2$)")
        ax.grid(True, which="both", alpha=0.3)
        ax.yaxis.set_major_formatter(ScalarFormatter())
        ax.yaxis.set_minor_formatter(ScalarFormatter())
        ax.tick_params(axis="y", which="minor", labelsize=7)
        sec = ax.secondary_xaxis("top", functions=(lambda p: p / T, lambda r: r * T))
        sec.set_xlabel("period in record time (s)", fontsize=8)
        if j == 0:
            ax.legend(fontsize=8)
    if title:
        fig.suptitle(title)
    return fig


def _deg(rad: float) -> float:
    """Degrees, with round-off below 1e-9 deg shown as 0."""
    d = math.degrees(rad)
    return 0.0 if abs(d) < 1e-9 else d


def _empty(note: str, title: str) -> Figure:
    fig = Figure(figsize=(8, 3))
    ax = fig.subplots()
    ax.axis("off")
    ax.text(0.5, 0.5, note, ha="center", va="center")
    if title:
        fig.suptitle(title)
    return fig
