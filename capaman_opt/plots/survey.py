"""Figures of a catalogue survey (matplotlib, Agg backend), from its rows and motor sizing.

- :func:`scale_vs_peaks`: max_length_scale against PGA and against PGV, coloured by the
  limit that binds it;
- :func:`demands`: each set's peak crank torque and speed at the given scales against the
  motor's limits (torque, speed, torque-speed line);
- :func:`share_vs_torque`: the share of the checked sets feasible against the motor torque
  limit (speed and every other limit as set), with the 50 %, 90 % and 100 % answers.

Each function returns a Figure; the caller saves and closes it (``export.save_figure``).
"""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.ticker import NullFormatter  # noqa: E402

from capaman_opt.limits import DEG, Limits  # noqa: E402
from capaman_opt.survey.sizing import share_feasible  # noqa: E402


def _colours(names: Sequence[str]) -> dict[str, str]:
    cycle = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    return {n: cycle[i % len(cycle)] for i, n in enumerate(sorted(set(names)))}


def _log_if_wide(ax: Axes, values: Sequence[float], axis: str) -> None:
    """Log scale when the values span more than a factor 20 (a narrow range reads better linear)."""
    v = [x for x in values if x and x > 0]
    if v and max(v) / min(v) > 20:
        (ax.set_xscale if axis == "x" else ax.set_yscale)("log")
        (ax.xaxis if axis == "x" else ax.yaxis).set_minor_formatter(NullFormatter())


def scale_vs_peaks(rows: Sequence[dict], title: str = "") -> Figure:
    """max_length_scale against PGA and PGV (processed, largest component), coloured by the binding limit."""
    fig, axs = plt.subplots(1, 2, figsize=(11, 4.6), sharey=True)
    pts = [r for r in rows if r.get("max_length_scale") is not None and r.get("pga_mps2")]
    binding = [r.get("binding_limit") or "none found" for r in pts]
    col = _colours(binding)
    for ax, key, label in ((axs[0], "pga_mps2", "PGA (m/s$^2$)"), (axs[1], "pgv_mps", "PGV (m/s)")):
        for name in sorted(col):
            sel = [r for r, b in zip(pts, binding, strict=True) if b == name]
            ax.scatter([r[key] for r in sel], [r["max_length_scale"] for r in sel], color=col[name], label=name,
                       s=36, edgecolors="k", linewidths=0.4)  # fmt: skip
            for r in sel:
                ax.annotate(r["set"], (r[key], r["max_length_scale"]), fontsize=7, xytext=(3, 3),
                            textcoords="offset points")  # fmt: skip
        L = next((r.get("length_scale") for r in rows if r.get("length_scale")), None)
        if L is not None:
            ax.axhline(L, color="0.4", ls="--", lw=0.8, label=f"L of the check = {L:.3g}")
        ax.set_xlabel(label)
        _log_if_wide(ax, [r[key] for r in pts], "x")
        ax.grid(True, which="both", alpha=0.3)
    _log_if_wide(axs[0], [r["max_length_scale"] for r in pts], "y")
    axs[0].set_ylabel("max_length_scale (table / ground)")
    if pts:
        axs[1].legend(title="binding limit", fontsize=8)
    else:
        axs[0].text(0.5, 0.5, "no set has a max_length_scale", transform=axs[0].transAxes, ha="center")
    missing = len(rows) - len(pts)
    fig.suptitle(f"{title}" + (f" ({missing} set(s) without a max_length_scale not shown)" if missing else ""))
    fig.tight_layout()
    return fig


def demands(rows: Sequence[dict], limits: Limits, title: str = "") -> Figure:
    """Peak |torque| against peak |speed| of each set at the given scales, with the motor's limits."""
    fig, ax = plt.subplots(figsize=(7.5, 5.2))
    pts = [r for r in rows if r.get("peak_torque_Nm") is not None]
    groups = (
        ("feasible", lambda r: r.get("feasible") is True, "tab:green"),
        ("motor limits only", lambda r: r.get("feasible") is not True and r.get("feasible_any_motor") is True,
         "tab:orange"),
        ("other limits too", lambda r: r.get("feasible_any_motor") is not True, "tab:red"),
    )  # fmt: skip
    for label, pick, c in groups:
        sel = [r for r in pts if pick(r)]
        if sel:
            ax.scatter([r["peak_speed_degps"] for r in sel], [r["peak_torque_Nm"] for r in sel], color=c, s=36,
                       edgecolors="k", linewidths=0.4, label=f"{label} ({len(sel)})")  # fmt: skip
        for r in sel:
            ax.annotate(r["set"], (r["peak_speed_degps"], r["peak_torque_Nm"]), fontsize=7, xytext=(3, 3),
                        textcoords="offset points")  # fmt: skip
    w_top = max([r["peak_speed_degps"] for r in pts] + [limits.speed / DEG if limits.speed else 0.0] + [1.0])
    tq_top = max([r["peak_torque_Nm"] for r in pts] + [limits.torque or 0.0] + [0.1])
    if limits.torque is not None:
        ax.axhline(limits.torque, color="k", lw=1.2, ls="--", label=f"torque limit {limits.torque:g} N m")
    if limits.speed is not None:
        ax.axvline(limits.speed / DEG, color="k", lw=1.2, ls=":", label=f"speed limit {limits.speed / DEG:g} deg/s")
    if limits.stall_torque is not None and limits.no_load_speed is not None:
        w0 = limits.no_load_speed / DEG
        ax.plot([0, w0], [limits.stall_torque, 0], color="tab:purple", lw=1.2,
                label=f"motor line {limits.stall_torque:g} N m, {w0:g} deg/s")  # fmt: skip
    ax.set_xlim(0, 1.15 * w_top)
    ax.set_ylim(0, 1.15 * tq_top)
    ax.set_xlabel("peak |crank speed| (deg/s)")
    ax.set_ylabel("peak |crank torque| (N m)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    n_out = len(rows) - len(pts)
    ax.set_title(f"{title}" + (f"\n{n_out} set(s) without a complete motion not shown" if n_out else ""),
                 fontsize=10)  # fmt: skip
    fig.tight_layout()
    return fig


def share_vs_torque(sz: dict, title: str = "") -> Figure:
    """Share of the checked sets feasible against the motor torque limit (``sizing.motor_sizing``'s entry)."""
    fig, ax = plt.subplots(figsize=(7.5, 4.6))
    e = sz["torque_Nm"]
    needs, n = e["needs"], sz["sets_checked"]
    top = max(needs + [e["limit_now"] or 0.0, 0.1]) * 1.2
    x = np.linspace(0.0, top, 600)
    x = np.sort(np.concatenate([x, needs]))
    ax.step(x, 100 * share_feasible(needs, n, x), where="post", color="tab:blue", lw=1.6,
            label="share feasible (speed and other limits as set)")  # fmt: skip
    if e["limit_now"] is not None:
        ax.axvline(e["limit_now"], color="k", ls="--", lw=1.0, label=f"torque limit now {e['limit_now']:g} N m")
    by_value: dict[float, list[str]] = {}
    for name, v in e["least"].items():
        if v is not None:
            by_value.setdefault(v, []).append(name)  # equal answers (90 % = 100 %) share one label
    for v, names in by_value.items():
        y = 100 * share_feasible(needs, n, np.array([v]))[0]
        ax.plot([v], [y], "o", color="tab:red")
        ax.annotate(f"{', '.join(names)}: {v:.3g} N m", (v, y), fontsize=8, xytext=(4, -10),
                    textcoords="offset points")  # fmt: skip
    ceiling = 100 * e["candidates"] / n if n else 0.0
    ax.axhline(ceiling, color="0.5", ls=":", lw=1.0, label=f"ceiling: feasible with any torque ({ceiling:.0f} %)")
    ax.set_xlim(0, top)
    ax.set_ylim(-2, 102)
    ax.set_xlabel("motor torque limit (N m)")
    ax.set_ylabel(f"sets feasible (% of {n} checked)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    return fig
