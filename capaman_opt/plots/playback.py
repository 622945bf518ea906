"""Figures of a playback (matplotlib, Agg backend): what the drives did with a crank table.

``playback_figure(res)``: reference against played angles, tracking errors, commanded
torques with the limit lines and the saturated spans shaded (and, for an earthquake
table, the platform acceleration against its target). ``feedforward_figure(a, b)``:
the same table played with and without feed-forward, errors and torques side by side.
``compensation_figure(comp)``: target against played platform acceleration before and after
compensation, and the fidelity per iteration.
Each crank has its own colour and line style, so coincident cranks stay visible.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from capaman_opt.playback.compensate import Compensation  # noqa: E402
from capaman_opt.playback.run import CrankTable, PlaybackResult  # noqa: E402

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
    tk, err, u, played, ref = _with_tail(res)
    for k in range(3):
        axs[0].plot(tk, np.degrees(ref[:, k]), color="0.6", lw=2.4, ls=STYLES[k], label=f"alpha{k + 1} reference")
        axs[0].plot(tk, np.degrees(played[:, k]), color=COLORS[k], lw=1.0, ls=STYLES[k], label=f"alpha{k + 1} played")
        axs[1].plot(tk, np.degrees(err[:, k]), color=COLORS[k], lw=1.0, ls=STYLES[k], label=f"err{k + 1}")
        axs[2].plot(tk, u[:, k], color=COLORS[k], lw=1.0, ls=STYLES[k], label=f"tau_cmd{k + 1}")
    for i, ax in enumerate(axs[:3]):
        _tail_span(ax, res, label=i == 1)
    _decorate(axs[0], "(a) crank angles: reference (grey) and played", "alpha (deg)")
    m = res.metrics
    _decorate(axs[1], f"(b) tracking error alpha_ref - alpha: peak {m['peak_error_deg']:.3g} deg, "
              f"RMS {m['rms_error_deg']:.3g} deg (over the table)", "error (deg)")  # fmt: skip
    _limits(axs[2], res)
    _decorate(axs[2], f"(c) commanded torque (feed-forward {'on' if res.settings.feedforward else 'off'}); "
              f"saturated {m['saturated_s']:.3g} s", "tau_cmd (N m)")  # fmt: skip
    if quake:
        _accel_panel(axs[3], res)
    axs[-1].set_xlabel("t (s)")
    if title:
        fig.suptitle(title, fontsize=11)
    return fig


def _with_tail(res: PlaybackResult) -> tuple[np.ndarray, ...]:
    """(t, error, command, played angle, reference) over the table and the settling tail past its end (the
    table's last angle held)."""
    tail = res.tail if res.tail is not None and res.tail.ticks else None
    if tail is None:
        return res.t, res.error, res.record.u, res.record.alpha, res.reference.alpha
    tt = res.t[-1] + res.settings.servo_period_s * np.arange(1, tail.ticks + 1)
    end = np.repeat(res.reference.alpha[-1:], tail.ticks, axis=0)
    return (np.concatenate([res.t, tt]), np.vstack([res.error, end - tail.alpha]), np.vstack([res.record.u, tail.u]),
            np.vstack([res.record.alpha, tail.alpha]), np.vstack([res.reference.alpha, end]))  # fmt: skip


def _tail_span(ax: Axes, res: PlaybackResult, label: bool) -> None:
    """Shade the settling time past the table's end."""
    if res.tail is not None and res.tail.ticks:
        t0 = res.t[-1]
        ax.axvspan(t0, t0 + res.tail.ticks * res.settings.servo_period_s, color="0.85", alpha=0.5, lw=0,
                   label=f"past the table's end ({res.settling['time_s']:.3g} s to settle)" if label else None)


def _accel_panel(ax: Axes, res: PlaybackResult) -> None:
    ev = res.fine if res.fine is not None else res.played
    for j, (axis, f) in enumerate(res.quake["axes"].items()):
        i = "xyz".index(axis)
        ax.plot(ev.t, ev.pose_ddot[:, i], color=COLORS[j], lw=0.8, ls=STYLES[j],
                label=f"{axis}_ddot played (PGA ratio {f['pga_ratio']:.3f}, corr. {f['correlation']:.4f})")  # fmt: skip
    _decorate(ax, "(d) platform acceleration of the played motion, at every substep", "acceleration (m/s^2)")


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
        tk, err, u, _, _ = _with_tail(res)
        for k in range(3):
            axs[0, col].plot(tk, np.degrees(err[:, k]), color=COLORS[k], lw=0.8, ls=STYLES[k], label=f"err{k + 1}")
            axs[1, col].plot(tk, u[:, k], color=COLORS[k], lw=0.8, ls=STYLES[k], label=f"tau_cmd{k + 1}")
        for i in range(2):
            _tail_span(axs[i, col], res, label=i == 0)
        _decorate(axs[0, col], f"{word} feed-forward: peak error {m['peak_error_deg']:.3g} deg, "
                  f"RMS {m['rms_error_deg']:.3g} deg", "error (deg)")  # fmt: skip
        _limits(axs[1, col], res)
        _decorate(axs[1, col], f"{word} feed-forward: commanded torque", "tau_cmd (N m)")
        axs[1, col].set_xlabel("t (s)")
    if title:
        fig.suptitle(title, fontsize=11)
    return fig


def compensation_figure(comp: Compensation, title: str = "") -> Figure:
    """Target against played platform acceleration (every substep) before and after compensation, and the
    iteration figures.

    Parameters
    ----------
    comp : a compensation (its first and last plays; with a measured run, only the last).
    title : figure title.
    """
    last = comp.last
    axes = list((last.quake or {}).get("axes", {}))
    fig, axs = plt.subplots(len(axes) + 1, 1, figsize=(10, 2.8 * (len(axes) + 1) + 0.6), constrained_layout=True)
    axs = np.atleast_1d(axs)
    t_all = last.fine.t
    target = _target(comp.table, t_all)
    for j, axis in enumerate(axes):
        i = "xyz".index(axis)
        ax = axs[j]
        win = _window(t_all, target[i])  # around the target's peak: the whole record is too dense to read
        ax.plot(t_all[win], target[i][win], color="0.55", lw=2.0, label=f"{axis}_ddot target")
        for res, word, color in ((comp.first, "uncompensated", "tab:red"), (last, "compensated", "tab:blue")):
            if res is None:
                continue
            f = res.quake["axes"][axis]
            w = (res.fine.t >= t_all[win][0]) & (res.fine.t <= t_all[win][-1])
            ax.plot(res.fine.t[w], res.fine.pose_ddot[w, i], color=color, lw=0.7,
                    label=f"{word}: PGA ratio {f['pga_ratio']:.3f}, corr. {f['correlation']:.3f}, "
                          f"{100 * f['sa_within_10pct']:.0f} % of Sa within 10 %")  # fmt: skip
        _decorate(ax, f"({'abcd'[j]}) platform {axis} acceleration at every substep, around its peak",
                  "acceleration (m/s^2)", legend=False)  # fmt: skip
        ax.legend(fontsize=7, ncol=1, loc="lower right")
        ax.set_xlabel("t (s)")
    ax = axs[-1]
    its = [e for e in comp.iterations if "pga_ratio" in e]
    x = [e["iteration"] for e in its]
    for key, style in (("pga_ratio", "o-"), ("correlation", "s--"), ("sa_within_10pct", "^:"),
                       ("rms_error_rel", "d-.")):  # fmt: skip
        ax.plot(x, [e[key] for e in its], style, label=key)
    ax.axhspan(0.95, 1.05, color="g", alpha=0.12, lw=0, label="PGA ratio within 5 %")
    ax.set_xticks(x)
    ax.set_xlabel("iteration (0: the table as given" + (", measured)" if comp.first is None else ")"))
    _decorate(ax, f"({'abcd'[len(axes)]}) fidelity per iteration (worst axis)", "figure")
    if title:
        fig.suptitle(title, fontsize=11)
    return fig


def _target(table: CrankTable, t: np.ndarray) -> list[np.ndarray]:
    out = []
    for a in "xyz":
        col = table.columns.get(f"{a}ddot_mps2")
        fin = np.isfinite(col) if col is not None else None
        out.append(np.interp(t, table.t[fin], col[fin]) if col is not None else np.zeros_like(t))
    return out


def _window(t: np.ndarray, target: np.ndarray, half_s: float = 0.6) -> np.ndarray:
    """The samples within ``half_s`` of the target's peak."""
    tp = float(t[int(np.argmax(np.abs(target)))])
    return (t >= tp - half_s) & (t <= tp + half_s)
