"""Our processed ground displacement against PEER's own (a ``.DT2`` beside the ``.AT2`` record).

- :func:`traces`: per mapped axis with a PEER series, both displacements in record time;
- :func:`read`: PEER's series again from the ``.DT2`` files a report names (for a caller
  that holds the report but not the job);
- :func:`displacement`: the figure, per axis ours and PEER's (mm) over record time, and
  their difference below; :func:`figures` the CLI's entry for it (none without a DT2).

"Ours" is the platform target's record part divided by the length scale: the processed
ground displacement the table reproduces, in ground units (the ramps, which reproduce no
record time, are left out). Returns a Figure (no pyplot state); the caller saves it.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from capaman_opt.ground_motion.spectra import compare_displacement
from capaman_opt.io.records import read_peer_series
from capaman_opt.quake.target import PlatformTarget

FIGURE = "peer_displacement.png"
OURS = dict(color="tab:blue", lw=1.0)
PEER = dict(color="0.2", lw=1.0, ls="--")


def read(report: dict) -> dict[str, dict]:
    """PEER's displacement by record file, read again from the ``.DT2`` files named in report.json
    ``processing.peer_displacement`` (entries with an error are left out)."""
    files = {c["axis"]: c["file"] for c in report.get("records", [])}
    out: dict[str, dict] = {}
    for axis, e in report.get("processing", {}).get("peer_displacement", {}).items():
        if "error" in e or axis not in files:
            continue
        disp, dt, _ = read_peer_series(e["file"])
        out[files[axis]] = {"file": e["file"], "disp": disp, "dt": dt}
    return out


def traces(target: PlatformTarget, peer: dict[str, dict]) -> list[dict]:
    """Per mapped axis with PEER's series: ``axis``, ``file`` (the DT2), ``t_record`` (s) and ``ours`` (m) on
    the target's record samples, ``t_peer`` (s) and ``peer`` (m, the record's sign applied) on PEER's own
    samples over the same record window, ``t_diff`` and ``diff`` (m, ours - PEER's at our samples within
    PEER's series) and ``compare`` (``spectra.compare_displacement`` there, PEER's the reference)."""
    rec = np.isfinite(target.t_record)
    t_ours = target.t_record[rec]
    out = []
    for j, c in enumerate(target.info.get("components", [])):
        p = peer.get(c["file"])
        if p is None or "disp" not in p:
            continue
        d2 = c["sign"] * np.asarray(p["disp"], float)
        t2 = p["dt"] * np.arange(len(d2))
        tol = 1e-6 * p["dt"]
        keep = (t2 >= t_ours[0] - tol) & (t2 <= t_ours[-1] + tol)
        ours = target.disp[rec, j] / target.length_scale
        inside = t_ours <= t2[-1] + tol  # PEER's series may be shorter than the record
        at_ours = np.interp(t_ours[inside], t2, d2)  # PEER's own values where the grids agree
        out.append({"axis": c["axis"], "file": p["file"], "t_record": t_ours, "ours": ours, "t_peer": t2[keep],
                    "peer": d2[keep], "t_diff": t_ours[inside], "diff": ours[inside] - at_ours,
                    "compare": compare_displacement(ours[inside], at_ours)})  # fmt: skip
    return out


def displacement(series: list[dict], title: str) -> Figure:
    """Per axis: ours and PEER's displacement (mm) over record time (``ax.lines[0]`` ours, ``[1]`` PEER's),
    and below their difference (mm); the peak ratio and correlation in each panel's title."""
    n = max(len(series), 1)
    h = 1.2 + 3.4 * n  # in: the titles, then per axis the two panels
    fig = Figure(figsize=(10.0, h))
    axs = fig.subplots(2 * n, 1, sharex=True, squeeze=False, gridspec_kw={"height_ratios": [2.2, 1.0] * n})[:, 0]
    for k, s in enumerate(series):
        top, bottom = axs[2 * k], axs[2 * k + 1]
        top.plot(s["t_record"], 1e3 * s["ours"], label="ours (processed record)", **OURS)
        top.plot(s["t_peer"], 1e3 * s["peer"], label=f"PEER ({Path(s['file']).name})", **PEER)
        cmp = s["compare"]
        top.set_title(
            f"{s['axis']}: peak ratio {cmp['peak_ratio']:.3f} (ours / PEER), correlation {cmp['correlation']:.3f}",
            fontsize=9,
        )
        top.set_ylabel(f"{s['axis']} (mm)")
        top.legend(loc="upper right", fontsize=8)
        top.grid(alpha=0.3)
        bottom.plot(s["t_diff"], 1e3 * s["diff"], color="tab:red", lw=0.8)
        bottom.axhline(0.0, color="0.5", lw=0.6)
        bottom.set_ylabel("difference (mm)")
        bottom.legend(["ours - PEER"], loc="upper right", fontsize=8)
        bottom.grid(alpha=0.3)
    axs[-1].set_xlabel("record time (s)")
    fig.suptitle(f"{title}\nprocessed ground displacement against PEER's own")
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.5 / h, top=1 - 0.95 / h, hspace=0.4)
    return fig


def figures(target: PlatformTarget, peer: dict[str, dict], title: str) -> dict[str, Callable[[], Figure]]:
    """``{FIGURE: draw}`` when a mapped axis has PEER's displacement, else ``{}`` (for the CLI's figure dicts)."""
    series = traces(target, peer)
    return {FIGURE: lambda: displacement(series, title)} if series else {}
