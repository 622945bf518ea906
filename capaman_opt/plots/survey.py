"""Figures of a catalogue survey (matplotlib, Agg backend), from its rows and motor sizing.

- :func:`scale_vs_peaks`: max_length_scale against PGA and against PGV, coloured by the
  limit that binds it;
- :func:`scale_vs_catalogue`: max_length_scale against the catalogue's magnitude, Rrup and
  D5-95, coloured by the binding limit, a search's bound drawn as an up-triangle;
- :func:`demands`: each set's peak crank torque and speed at the given scales against the
  motor's limits (torque, speed, torque-speed line);
- :func:`share_vs_torque`: the share of the checked sets feasible against the motor torque
  limit (speed and every other limit as set), with the 50 %, 90 % and 100 % answers.

Each function returns a Figure; the caller saves and closes it (``export.save_figure``).
The figures read at 100 to 10,000 record sets: one ``scatter`` per colour group, points
smaller and lighter as the count grows, and labels only on the extremes and the set ids the
caller asks for (every set when there are at most :data:`LABEL_ALL` of them). Every title
ends with the count of record sets unless the caller's title already says "sets".
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Sequence
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.ticker import NullFormatter  # noqa: E402

from capaman_opt.limits import DEG, Limits  # noqa: E402
from capaman_opt.survey.sizing import share_feasible  # noqa: E402

#: At most this many sets: every point is labelled with its set id.
LABEL_ALL = 12
_LABEL_BOX = {"boxstyle": "round,pad=0.15", "fc": "white", "ec": "0.6", "lw": 0.4, "alpha": 0.8}


def _colours(names: Sequence[str]) -> dict[str, str]:
    cycle = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    return {n: cycle[i % len(cycle)] for i, n in enumerate(sorted(set(names)))}


def _log_if_wide(ax: Axes, values: Sequence[float], axis: str, factor: float = 20.0) -> None:
    """Log scale when the values span more than ``factor`` (a narrow range reads better linear)."""
    v = [x for x in values if x and x > 0 and math.isfinite(x)]
    if v and max(v) / min(v) > factor:
        (ax.set_xscale if axis == "x" else ax.set_yscale)("log")
        (ax.xaxis if axis == "x" else ax.yaxis).set_minor_formatter(NullFormatter())


def _num(v: Any) -> float:
    """A row's value as a float, NaN for None, empty or non-numeric."""
    if v is None or v == "" or isinstance(v, bool):
        return math.nan
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def _counted(title: str, n: int, note: str = "") -> str:
    """``title`` and ``note`` ending with "(n record sets)", unless ``title`` already says "sets"."""
    if re.search(r"\bsets?\b", title, re.IGNORECASE):
        return f"{title}{note}"
    count = f"({n} record set{'' if n == 1 else 's'})"
    text = f"{title}{note}".lstrip(", ")
    return f"{text} {count}" if text else count


def _point_style(n: int) -> dict[str, Any]:
    """Marker size, alpha and edges of a scatter of ``n`` points: full below 200, lighter above."""
    if n <= 200:
        return {"s": 36.0, "alpha": 1.0, "edgecolors": "k", "linewidths": 0.4}
    f = math.sqrt(200.0 / n)
    return {"s": max(6.0, 36.0 * f), "alpha": max(0.3, f), "edgecolors": "none", "linewidths": 0.0}


def _chosen(rows: Sequence[dict], extremes: Sequence[tuple[str, int, bool]], label: Sequence[str]) -> list[int]:
    """Indices of the rows to label: all of them when few, else the extremes and the asked ids.

    Parameters
    ----------
    rows : the rows drawn.
    extremes : (key, count, largest): the ``count`` rows with the largest (smallest) value of key.
    label : set ids the caller asks for (always labelled when drawn).

    Returns
    -------
    list of int
        Row indices, each once, asked ids first.
    """
    if len(rows) <= LABEL_ALL:
        return list(range(len(rows)))
    asked = set(label)
    out = [i for i, r in enumerate(rows) if r.get("set") in asked]
    for key, count, largest in extremes:
        v = np.array([_num(r.get(key)) for r in rows])
        ok = np.flatnonzero(np.isfinite(v))
        if not ok.size:
            continue
        order = ok[np.argsort(-v[ok] if largest else v[ok], kind="stable")]
        for i in order[:count]:
            if int(i) not in out:
                out.append(int(i))
    return out


def _annotate(ax: Axes, rows: Sequence[dict], chosen: Sequence[int], x: np.ndarray, y: np.ndarray) -> None:
    """Set-id labels of the chosen rows where both values are finite (small offset, light box)."""
    for i in chosen:
        if math.isfinite(x[i]) and math.isfinite(y[i]):
            ax.annotate(str(rows[i].get("set")), (x[i], y[i]), fontsize=7, xytext=(4, 4), textcoords="offset points",
                        bbox=_LABEL_BOX, zorder=5)  # fmt: skip


#: The extremes labelled on the max_length_scale figures.
_SCALE_EXTREMES = (("max_length_scale", 3, False), ("max_length_scale", 2, True), ("peak_torque_Nm", 2, True))


def _scale_panels(
    axs: Sequence[Axes],
    rows: Sequence[dict],
    pts: Sequence[dict],
    panels: Sequence[tuple[str | Callable[[dict], Any], str, float]],
    label: Sequence[str],
) -> None:
    """max_length_scale against each panel's x, coloured by the binding limit, bounds as up-triangles."""
    binding = np.array([r.get("binding_limit") or "none found" for r in pts], dtype=object)
    bound = np.array([r.get("max_length_scale_is_bound") is True for r in pts], dtype=bool)
    y = np.array([_num(r.get("max_length_scale")) for r in pts])
    col = _colours(list(binding))
    style = _point_style(len(pts))
    chosen = _chosen(pts, _SCALE_EXTREMES, label)
    L = next((r.get("length_scale") for r in rows if r.get("length_scale")), None)
    for ax, (key, xlabel, factor) in zip(axs, panels, strict=True):
        get = key if callable(key) else (lambda r, k=key: r.get(k))
        x = np.array([_num(get(r)) for r in pts])
        for name in sorted(col):
            for is_bound, marker in ((False, "o"), (True, "^")):
                sel = (binding == name) & (bound == is_bound)
                if sel.any():
                    ax.scatter(x[sel], y[sel], color=col[name], marker=marker,
                               label=None if is_bound else name, **style)  # fmt: skip
        if bound.any():
            ax.scatter([], [], color="0.5", marker="^", label="\u2265 (the search's bound)", **style)
        _annotate(ax, pts, chosen, x, y)
        if L is not None:
            ax.axhline(L, color="0.4", ls="--", lw=0.8, label=f"L of the check = {L:.3g}")
        ax.set_xlabel(xlabel)
        _log_if_wide(ax, list(x), "x", factor)
        ax.grid(True, which="both", alpha=0.3)
    _log_if_wide(axs[0], list(y), "y")
    axs[0].set_ylabel("max_length_scale (table / ground)")
    if pts:
        axs[-1].legend(title="binding limit", fontsize=8)
    else:
        axs[0].text(0.5, 0.5, "no set has a max_length_scale", transform=axs[0].transAxes, ha="center")


def _scale_title(title: str, rows: Sequence[dict], missing: int) -> str:
    note = f" ({missing} set(s) without a max_length_scale not shown)" if missing else ""
    return _counted(title, len(rows), note)


def scale_vs_peaks(rows: Sequence[dict], title: str = "", label: Sequence[str] = ()) -> Figure:
    """max_length_scale against PGA and PGV (processed, largest component), coloured by the binding limit.

    Parameters
    ----------
    rows : survey.csv rows (dicts, :data:`capaman_opt.survey.sets.COLUMNS`).
    title : the figure's title; "(N record sets)" is appended unless it says "sets".
    label : set ids to label besides the extremes (smallest and largest max_length_scale,
        largest peak torque); every set is labelled when there are at most :data:`LABEL_ALL`.

    Returns
    -------
    Figure
    """
    fig, axs = plt.subplots(1, 2, figsize=(11, 4.6), sharey=True)
    pts = [r for r in rows if r.get("max_length_scale") is not None and r.get("pga_mps2")]
    panels = (("pga_mps2", "PGA (m/s$^2$)", 20.0), ("pgv_mps", "PGV (m/s)", 20.0))
    _scale_panels(axs, rows, pts, panels, label)
    fig.suptitle(_scale_title(title, rows, len(rows) - len(pts)))
    fig.tight_layout()
    return fig


def _d5_95(r: dict) -> Any:
    v = r.get("peer_d5_95_s")
    return v if v is not None and v != "" else r.get("d5_95_s")


def scale_vs_catalogue(rows: Sequence[dict], title: str = "", label: Sequence[str] = ()) -> Figure | None:
    """max_length_scale against the catalogue's magnitude, Rrup and D5-95, coloured by the binding limit.

    Parameters
    ----------
    rows : survey.csv rows with the catalogue's ``magnitude``, ``rrup_km`` and ``peer_d5_95_s``
        (``d5_95_s`` where the catalogue has none); a panel no row has a value for is left out.
        Rows whose ``max_length_scale_is_bound`` is true are drawn as up-triangles ("at least").
    title : the figure's title; "(N record sets)" is appended unless it says "sets".
    label : set ids to label besides the extremes (as :func:`scale_vs_peaks`).

    Returns
    -------
    Figure or None
        None when no row has a value for any panel.
    """
    pts = [r for r in rows if r.get("max_length_scale") is not None]
    candidates = (
        ("magnitude", "magnitude", 1e300),  # never log
        ("rrup_km", "Rrup (km)", 10.0),
        (_d5_95, "D5-95 (s)", 20.0),
    )
    panels = []
    for key, xlabel, factor in candidates:
        get = key if callable(key) else (lambda r, k=key: r.get(k))
        if any(math.isfinite(_num(get(r))) for r in rows):
            panels.append((key, xlabel, factor))
    if not panels:
        return None
    fig, axs = plt.subplots(1, len(panels), figsize=(4.4 * len(panels) + 1.0, 4.6), sharey=True, squeeze=False)
    _scale_panels(list(axs[0]), rows, pts, panels, label)
    fig.suptitle(_scale_title(title, rows, len(rows) - len(pts)))
    fig.tight_layout()
    return fig


#: The extremes labelled on the demands figure.
_DEMAND_EXTREMES = (("peak_torque_Nm", 3, True), ("peak_speed_degps", 2, True), ("max_length_scale", 2, False),
                    ("max_length_scale", 1, True))  # fmt: skip


def demands(rows: Sequence[dict], limits: Limits, title: str = "", label: Sequence[str] = ()) -> Figure:
    """Peak |torque| against peak |speed| of each set at the given scales, with the motor's limits.

    Parameters
    ----------
    rows : survey.csv rows (dicts).
    limits : the motor's limits drawn (torque, speed, torque-speed line).
    title : the figure's title; "(N record sets)" is appended unless it says "sets".
    label : set ids to label besides the extremes (largest peak torque and speed, smallest
        and largest max_length_scale); every set is labelled when there are at most :data:`LABEL_ALL`.

    Returns
    -------
    Figure
    """
    fig, ax = plt.subplots(figsize=(7.5, 5.2))
    pts = [r for r in rows if r.get("peak_torque_Nm") is not None]
    groups = (
        ("feasible", lambda r: r.get("feasible") is True, "tab:green"),
        ("motor limits only", lambda r: r.get("feasible") is not True and r.get("feasible_any_motor") is True,
         "tab:orange"),
        ("other limits too", lambda r: r.get("feasible_any_motor") is not True, "tab:red"),
    )  # fmt: skip
    speed = np.array([_num(r.get("peak_speed_degps")) for r in pts])
    torque = np.array([_num(r.get("peak_torque_Nm")) for r in pts])
    style = _point_style(len(pts))
    for name, pick, c in groups:
        sel = np.array([bool(pick(r)) for r in pts], dtype=bool)
        if sel.any():
            ax.scatter(speed[sel], torque[sel], color=c, label=f"{name} ({int(sel.sum())})", **style)
    _annotate(ax, pts, _chosen(pts, _DEMAND_EXTREMES, label), speed, torque)
    w_top = max([float(np.nanmax(speed)) if np.isfinite(speed).any() else 0.0]
                + [limits.speed / DEG if limits.speed else 0.0] + [1.0])  # fmt: skip
    tq_top = max([float(np.nanmax(torque)) if np.isfinite(torque).any() else 0.0]
                 + [limits.torque or 0.0] + [0.1])  # fmt: skip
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
    note = f"\n{n_out} set(s) without a complete motion not shown" if n_out else ""
    ax.set_title(_counted(title, len(rows), note), fontsize=10)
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
    ax.set_title(_counted(title, int(n)), fontsize=10)
    fig.tight_layout()
    return fig
