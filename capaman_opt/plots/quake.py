"""Figures of earthquake reproductions (matplotlib, Agg backend, no display needed).

- :func:`tracking`: target vs reproduced displacement and acceleration of H per
  mapped axis, violation intervals shaded, unreachable spans shaded "out of reach";
- :func:`torque_speed` / :func:`torque_speed_ev`: crank torques, speeds and prismatic
  strokes against their limits, the worst sample of each marked;
- :func:`rotation` / :func:`rotation_ev`: the parasitic rotation (theta, phi, psi
  from home);
- :func:`spectra`: target vs reproduced 5 %-damped pseudo-acceleration spectra per axis.

Table time on the bottom axis, record time (table time / time scale) on the top
axis. Units on every axis. The crank panels scale their y axis to the bulk of the data
(:func:`_clip`: at most max(CLIP_FACTOR x the limit, the CLIP_PERCENTILE-th percentile
of |value|)), so that the limit lines stay visible next to a peak at the workspace's
edge, and say the clipped peak. Equal cranks (a vertical motion) stay visible: each has
its colour, dash style and a width narrower than the one below it, and the legend
says which coincide. Labels sit in the titles, clear of the data. Each function returns a
Figure (``matplotlib.figure.Figure``, no pyplot state); the caller saves it.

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
WIDTHS = (2.4, 1.5, 0.8)  # crank 1 widest, drawn first: each crank shows around the one above it
REACH = ("ik", "ik_cond")  # the checks of the unreachable spans' verdict
REACH_SHADE = dict(color="tab:purple", alpha=0.18, lw=0, hatch="//")
CLIP_FACTOR = 3.0
CLIP_PERCENTILE = 99.5
COINCIDE_REL = 1e-2  # curves closer than this fraction of the peak are less than a line width apart: they coincide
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


def _shade_reach(ax: Axes, t: np.ndarray, dt: float, spans: Sequence[tuple[int, int]]) -> None:
    """The unreachable spans (sample index pairs), hatched and labelled "out of reach"."""
    for j, (a, b) in enumerate(spans):
        ax.axvspan(t[a], t[b] if b > a else t[a] + dt, label="out of reach" if j == 0 else None, **REACH_SHADE)


def _shade(ax: Axes, target: PlatformTarget, violations: Sequence[Violation]) -> None:
    t = target.t
    first = True
    for v in violations:
        if v.check.name in REACH:
            _shade_reach(ax, t, target.dt, v.intervals)
            continue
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
                if np.isfinite(err).any():  # in the title: clear of the data
                    ax.set_title(f"max |reproduced - target| = {np.nanmax(np.abs(err)) * f:.2g} {unit}",
                                 fontsize=8, loc="right")  # fmt: skip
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
        fig.text(0.01, 0.01, f"not reproduced on {n_bad} samples: out of reach (hatched), or not attempted after "
                 "too many IK failures", color="r", fontsize=8)  # fmt: skip
    for ax in axs[-1]:
        ax.set_xlabel("table time t (s)")
    if title:
        fig.suptitle(title)
    return fig


def _worst_marker(ax: Axes, t: np.ndarray, y: np.ndarray, i: int, c: LimitCheck, unit: str) -> None:
    """The worst sample circled; its label in the axes' right title, so it never covers the data."""
    color = "k" if c.ok else "r"
    ax.plot(t[i], y[i], "o", ms=8, mfc="none", mec=color, mew=1.6, zorder=5)
    ax.set_title(
        f"o worst: {c.label}, {c.peak:.3g} {unit} at t = {c.t_s:.4g} s ({c.margin_rel * 100:.3g} % margin)",
        fontsize=8, loc="right", color=color,
    )  # fmt: skip


def coincident(arr: np.ndarray) -> list[list[int]]:
    """Groups (crank numbers, 1..3) of at least two cranks whose curves in ``arr`` (N, 3) are equal
    within COINCIDE_REL of the largest |value| (NaN samples ignored)."""
    ok = np.all(np.isfinite(arr), axis=1)
    if not ok.any():
        return []
    a = arr[ok]
    tol = COINCIDE_REL * max(float(np.max(np.abs(a))), 1e-300)
    groups: list[list[int]] = []
    for k in range(3):
        g = next((g for g in groups if np.max(np.abs(a[:, g[0] - 1] - a[:, k])) <= tol), None)
        if g is None:
            groups.append([k + 1])
        else:
            g.append(k + 1)
    return [g for g in groups if len(g) > 1]


def _coincide_note(arr: np.ndarray) -> str | None:
    """ "cranks 1-3 coincide", "cranks 1 and 2 coincide", or None."""
    groups = coincident(arr)
    if not groups:
        return None
    g = groups[0]
    return "cranks 1-3 coincide" if len(g) == 3 else f"cranks {g[0]} and {g[1]} coincide"


def _clip(ax: Axes, t: np.ndarray, arr: np.ndarray, bound: float | None, unit: str) -> float | None:
    """Scale the y axis to the bulk of ``arr`` (N, 3) and say the clipped peak; returns the cap (None: not
    clipped).

    The cap is max(CLIP_FACTOR x ``bound``, the CLIP_PERCENTILE-th percentile of |arr|): a few samples
    at the workspace's edge (rates growing like 1/sqrt of the distance to the fold) must not flatten
    the limit lines to zero.
    """
    v = np.abs(arr[np.isfinite(arr)])
    if not v.size:
        return None
    cap = max(CLIP_FACTOR * bound if bound is not None else 0.0, float(np.percentile(v, CLIP_PERCENTILE)))
    peak = float(v.max())
    if cap <= 0 or peak <= 1.1 * cap:
        return None
    lim = 1.1 * cap
    ax.set_ylim(-lim, lim)
    i, k = np.unravel_index(int(np.nanargmax(np.abs(arr))), arr.shape)
    up = arr[i, k] > 0
    edge = 0.96 * lim if up else -0.96 * lim
    n_off = int(np.count_nonzero(v > lim))
    # a marker at the edge, its words in the legend (clear of the data)
    ax.plot(
        t[i],
        edge,
        "^" if up else "v",
        color=COLORS[k],
        ms=7,
        zorder=6,
        ls="none",
        label=f"peak {peak:.4g} {unit} at t = {t[i]:.2f} s, off scale ({n_off} sample{'s' if n_off > 1 else ''})",
    )
    return cap


def _torque_speed(
    t: np.ndarray,
    tau: np.ndarray,
    speed_deg: np.ndarray,
    stroke_mm: np.ndarray,
    index: np.ndarray,
    checks: Sequence[LimitCheck],
    limits: Limits,
    target: PlatformTarget | None,
    title: str,
    spans: Sequence[tuple[int, int]] = (),
) -> Figure:
    """Torques (N m), speeds (deg/s) and strokes (mm) on grid ``t`` (NaN where not evaluated); ``index``
    maps a check's sample index to the grid; ``spans`` the unreachable spans (grid indices)."""
    fig, axs = _figure((12, 10.0), 3, 1, hspace_in=0.55)
    panels = (
        (axs[0, 0], "torque", tau, "N m", limits.torque, "tau", "crank torque (N m)",
         "(a) crank torques against the torque limit"),
        (axs[1, 0], "speed", speed_deg, "deg/s", None if limits.speed is None else limits.speed / DEG, "alphadot",
         "crank speed (deg/s)", "(b) crank speeds against the speed limit"),
        (axs[2, 0], "stroke", stroke_mm, "mm", None if limits.stroke is None else limits.stroke * 1e3, "s",
         "prismatic stroke (mm)", "(c) prismatic strokes against the stroke limit"),
    )  # fmt: skip
    dt = float(t[1] - t[0]) if len(t) > 1 else 0.0
    for ax, name, arr, unit, bound, sym, ylabel, head in panels:
        for k in range(3):
            ax.plot(t, arr[:, k], color=COLORS[k], ls=STYLES[k], lw=WIDTHS[k], zorder=2 + k, label=f"{sym}{k + 1}")
        if bound is not None:
            for sg in (1, -1):
                ax.axhline(sg * bound, color="r", ls="--", lw=1.0, label="limit" if sg > 0 else None)
        if spans:
            _shade_reach(ax, t, dt, spans)
        cs = [c for c in checks if c.name == name]
        if cs:
            w = min(cs, key=lambda c: c.margin_rel)
            # the stroke check is in m, the panel in mm
            _worst_marker(ax, t, arr[:, (w.crank or 1) - 1], int(index[w.index]), w, w.unit)
        elif np.isfinite(arr).any():  # no limit set: mark the largest value anyway
            i, k = np.unravel_index(int(np.nanargmax(np.abs(arr))), arr.shape)
            ax.plot(t[i], arr[i, k], "o", ms=8, mfc="none", mec="k", mew=1.6)
        _clip(ax, t, arr, bound, unit)
        ax.grid(True, alpha=0.3)
        ncol = len(ax.get_legend_handles_labels()[0])
        ax.legend(fontsize=8, ncol=ncol, loc="upper left", title=_coincide_note(arr), title_fontsize=8)
        ax.set_ylabel(ylabel)
        ax.set_title(head, fontsize=10, loc="left")
    axs[-1, 0].set_xlabel("table time t (s)")
    axs[-1, 0].set_xlim(t[0], t[-1])
    if target is not None:
        _record_axis(axs[0, 0], target)
    if title:
        fig.suptitle(title)
    return fig


def torque_speed_ev(
    ev: Evaluation, checks: Sequence[LimitCheck], limits: Limits, target: PlatformTarget | None, title: str = ""
) -> Figure:
    """Crank torques (N m), speeds (deg/s) and strokes (mm) of an evaluated motion against their limits,
    worst sample marked.

    Parameters
    ----------
    ev : evaluated motion.
    checks : its limit checks (the worst torque, speed and stroke checks are marked).
    limits : bounds drawn as lines.
    target : for the record-time axis (optional).
    """
    idx = np.arange(len(ev.t))
    return _torque_speed(ev.t, ev.tau, np.degrees(ev.traj.alpha_dot), ev.s * 1e3, idx, checks, limits, target, title)


def torque_speed(qc: QuakeCheck, title: str = "") -> Figure:
    """Torques, speeds and strokes of a feasibility check on the target's grid; gaps where the IK failed,
    the unreachable spans hatched."""
    if qc.evaluation is None:
        return _empty("no sample could be evaluated: the IK failed everywhere", title)
    ev, tg = qc.evaluation, qc.target
    idx = np.flatnonzero(qc.valid)
    tau, spd, st = (np.full((len(tg.t), 3), np.nan) for _ in range(3))
    tau[idx], spd[idx], st[idx] = ev.tau, np.degrees(ev.traj.alpha_dot), ev.s * 1e3
    checks = [c for c in qc.checks if c.name not in REACH]
    spans = [(sp.start, sp.end) for sp in qc.unreachable]
    return _torque_speed(tg.t, tau, spd, st, idx, checks, qc.limits, tg, title, spans)


def _rotation(
    t: np.ndarray, rot: np.ndarray, target: PlatformTarget, title: str, spans: Sequence[tuple[int, int]] = ()
) -> Figure:
    """theta, phi, psi (rad, (N, 3), NaN where not evaluated) minus home, in deg; ``spans`` the
    unreachable spans (grid indices), hatched."""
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
        if spans:
            _shade_reach(ax, t, target.dt, spans)
            if j == 0:
                ax.legend(fontsize=8, loc="upper left")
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
    return _rotation(qc.target.t, rot, qc.target, title, [(sp.start, sp.end) for sp in qc.unreachable])


def spectra(
    target: PlatformTarget, ev: Evaluation, periods: np.ndarray, title: str = "", damping: float = 0.05
) -> Figure:
    """Target vs reproduced pseudo-acceleration spectra Sa (m/s^2) per axis, periods in table time.

    The reproduced acceleration is interpolated onto the target's grid first, so
    both spectra are computed on the same samples. Record periods (table / T) on top.
    """
    m = len(target.axes)
    from capaman_opt.ground_motion.spectra import response_spectrum  # SciPy: only the fit draws spectra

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
