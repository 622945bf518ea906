"""Figures of a playback (matplotlib, Agg backend): what the drives did with a crank table.

``playback_figure(res)``: reference against played angles, tracking errors, commanded
torques with the limit lines and the saturated spans shaded (and, for an earthquake
table, the platform acceleration against its target). ``feedforward_figure(a, b)``:
the same table played with and without feed-forward, errors and torques side by side.
Each crank has its own colour and line style, so coincident cranks stay visible.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from capaman_opt.playback.run import PlaybackResult  # noqa: E402

COLORS = ("tab:blue", "tab:orange", "tab:green")
STYLES = ("-", "--", ":")


def _limits(ax: Axes, res: PlaybackResult) -> None:
    """Torque limit lines and the saturated spans."""
    if res.torque_limit is not None:
        for s in (1, -1):
            ax.axhline(s * res.torque_limit, color="r", lw=0.9, ls="-.", label="torque limit" if s > 0 else None)
    for i, (a, b) in enumerate(res.metrics["saturated_spans_s"]):
        ax.axvspan(a, b, color="r", alpha=0.15, lw=0, label="saturated" if i == 0 else None)


def _decorate(ax: Axes, title: str, ylabel: str, legend: bool = True) -> None:
    ax.set_title(title, fontsize=10)
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    if legend:
        ax.legend(fontsize=7, ncol=3, loc="best")


def playback_figure(res: PlaybackResult, title: str = "") -> Figure:
    """Reference vs played angles, tracking errors, commanded torques (with limit and saturation).

    Parameters
    ----------
    res : a playback result.
    title : figure title.

    Returns
    -------
    A matplotlib Figure (the caller saves and closes it).
    """
    quake = res.quake is not None and bool(res.quake.get("axes"))
    n = 4 if quake else 3
    fig, axs = plt.subplots(n, 1, figsize=(10, 2.6 * n + 0.6), sharex=True, constrained_layout=True)
    t = res.t
    for k in range(3):
        axs[0].plot(t, np.degrees(res.reference.alpha[:, k]), color="0.6", lw=2.4, ls=STYLES[k],
                    label=f"alpha{k + 1} reference")  # fmt: skip
        axs[0].plot(t, np.degrees(res.record.alpha[:, k]), color=COLORS[k], lw=1.0, ls=STYLES[k],
                    label=f"alpha{k + 1} played")  # fmt: skip
        axs[1].plot(t, np.degrees(res.error[:, k]), color=COLORS[k], lw=1.0, ls=STYLES[k], label=f"err{k + 1}")
        axs[2].plot(t, res.record.u[:, k], color=COLORS[k], lw=1.0, ls=STYLES[k], label=f"tau_cmd{k + 1}")
    _decorate(axs[0], "(a) crank angles: reference (grey) and played", "alpha (deg)")
    m = res.metrics
    _decorate(axs[1], f"(b) tracking error alpha_ref - alpha: peak {m['peak_error_deg']:.3g} deg, "
              f"RMS {m['rms_error_deg']:.3g} deg", "error (deg)")  # fmt: skip
    _limits(axs[2], res)
    _decorate(axs[2], f"(c) commanded torque (feed-forward {'on' if res.settings.feedforward else 'off'}); "
              f"saturated {m['saturated_s']:.3g} s", "tau_cmd (N m)")  # fmt: skip
    if quake:
        _accel_panel(axs[3], res)
    axs[-1].set_xlabel("t (s)")
    if title:
        fig.suptitle(title, fontsize=11)
    return fig


def _accel_panel(ax: Axes, res: PlaybackResult) -> None:
    for j, (axis, f) in enumerate(res.quake["axes"].items()):
        i = "xyz".index(axis)
        ax.plot(res.t, res.played.pose_ddot[:, i], color=COLORS[j], lw=0.8, ls=STYLES[j],
                label=f"{axis}_ddot played (PGA ratio {f['pga_ratio']:.3f}, corr. {f['correlation']:.4f})")  # fmt: skip
    _decorate(ax, "(d) platform acceleration of the played motion", "acceleration (m/s^2)")


def feedforward_figure(with_ff: PlaybackResult, without_ff: PlaybackResult, title: str = "") -> Figure:
    """The same table played with and without feed-forward: tracking errors and commanded torques.

    Parameters
    ----------
    with_ff, without_ff : the two playbacks (same table, same drives otherwise).
    title : figure title.

    Each column has its own error scale (the peaks are in the panel titles): with
    feed-forward the error is often a hundred times smaller.
    """
    fig, axs = plt.subplots(2, 2, figsize=(11, 5.6), sharex=True, constrained_layout=True)
    for col, res in enumerate((with_ff, without_ff)):
        m = res.metrics
        word = "with" if res.settings.feedforward else "without"
        for k in range(3):
            axs[0, col].plot(res.t, np.degrees(res.error[:, k]), color=COLORS[k], lw=0.8, ls=STYLES[k],
                             label=f"err{k + 1}")  # fmt: skip
            axs[1, col].plot(res.t, res.record.u[:, k], color=COLORS[k], lw=0.8, ls=STYLES[k],
                             label=f"tau_cmd{k + 1}")  # fmt: skip
        _decorate(axs[0, col], f"{word} feed-forward: peak error {m['peak_error_deg']:.3g} deg, "
                  f"RMS {m['rms_error_deg']:.3g} deg", "error (deg)")  # fmt: skip
        _limits(axs[1, col], res)
        _decorate(axs[1, col], f"{word} feed-forward: commanded torque", "tau_cmd (N m)")
        axs[1, col].set_xlabel("t (s)")
    if title:
        fig.suptitle(title, fontsize=11)
    return fig
