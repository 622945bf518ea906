"""The survey figures at 8 to 10,000 record sets: labels only on the extremes and the asked set
ids (every set when few), the catalogue figure's panels and bound markers, titles that count
record sets. The tests read the Figure's artists (texts, collections, legends, titles).
"""

from __future__ import annotations

import math

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.figure import Figure
from matplotlib.markers import MarkerStyle

from capaman_opt.limits import Limits
from capaman_opt.plots import survey as sp

LIMITS = Limits(torque=2.0, speed=math.radians(360.0))
BINDING = ("torque", "speed", "stroke", None)


def synthetic_rows(n: int, seed: int = 0) -> list[dict]:
    """``n`` survey rows with random but plausible values (the catalogue columns included)."""
    rng = np.random.default_rng(seed)
    rows = []
    for i in range(n):
        rows.append(
            {
                "set": f"S{i:05d}",
                "max_length_scale": float(10 ** rng.uniform(-2, 0)),
                "max_length_scale_is_bound": bool(i % 7 == 0),
                "binding_limit": BINDING[i % len(BINDING)],
                "pga_mps2": float(rng.uniform(0.5, 10.0)),
                "pgv_mps": float(rng.uniform(0.01, 2.0)),
                "peak_torque_Nm": float(rng.uniform(0.0, 5.0)),
                "peak_speed_degps": float(rng.uniform(0.0, 400.0)),
                "feasible": bool(i % 2),
                "feasible_any_motor": bool(i % 3),
                "length_scale": 0.1,
                "magnitude": float(rng.uniform(4.0, 8.0)),
                "rrup_km": float(10 ** rng.uniform(0.0, 2.5)),
                "peer_d5_95_s": float(rng.uniform(2.0, 60.0)),
            }
        )
    return rows


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def _labels(ax) -> set[str]:
    return {t.get_text() for t in ax.texts}


def _title(fig: Figure) -> str:
    return fig._suptitle.get_text() if fig._suptitle is not None else fig.axes[0].get_title()


def _extreme(rows: list[dict], key: str, largest: bool) -> str:
    r = (max if largest else min)(rows, key=lambda r: r[key])
    return r["set"]


def _figures(rows: list[dict], **kw) -> list[Figure]:
    return [
        sp.scale_vs_peaks(rows, "t", **kw),
        sp.demands(rows, LIMITS, "t", **kw),
        sp.scale_vs_catalogue(rows, "t", **kw),
    ]


def test_many_sets_label_only_the_extremes():
    rows = synthetic_rows(500)
    peaks, dem, cat = _figures(rows)
    for fig in (peaks, dem, cat):
        for ax in fig.axes:
            assert 0 < len(ax.texts) <= 12
    scale_extremes = {
        _extreme(rows, "max_length_scale", True),
        _extreme(rows, "max_length_scale", False),
        _extreme(rows, "peak_torque_Nm", True),
    }
    for fig in (peaks, cat):
        for ax in fig.axes:
            assert scale_extremes <= _labels(ax)
    assert _extreme(rows, "peak_torque_Nm", True) in _labels(dem.axes[0])
    assert _extreme(rows, "peak_speed_degps", True) in _labels(dem.axes[0])
    box = peaks.axes[0].texts[0].get_bbox_patch()
    assert box is not None  # the light box keeps a label readable over the points


def test_few_sets_label_every_set():
    rows = synthetic_rows(8)
    ids = {r["set"] for r in rows}
    for fig in _figures(rows):
        for ax in fig.axes:
            assert _labels(ax) == ids


def test_requested_label_appears():
    rows = synthetic_rows(500)
    asked = rows[123]["set"]
    for fig in _figures(rows):
        assert asked not in _labels(fig.axes[0])  # an ordinary set, not an extreme here
    for fig in _figures(rows, label=[asked]):
        for ax in fig.axes:
            assert asked in _labels(ax)
            assert len(ax.texts) <= 12


def test_scale_vs_catalogue_panels():
    rows = synthetic_rows(50)
    fig = sp.scale_vs_catalogue(rows)
    assert [ax.get_xlabel() for ax in fig.axes] == ["magnitude", "Rrup (km)", "D5-95 (s)"]
    assert fig.axes[1].get_xscale() == "log"  # Rrup spans more than a decade
    assert fig.axes[0].get_xscale() == "linear"

    no_rrup = [{k: v for k, v in r.items() if k != "rrup_km"} for r in rows]
    fig = sp.scale_vs_catalogue(no_rrup)
    assert [ax.get_xlabel() for ax in fig.axes] == ["magnitude", "D5-95 (s)"]

    fallback = [{**{k: v for k, v in r.items() if k != "peer_d5_95_s"}, "d5_95_s": 10.0} for r in rows]
    fig = sp.scale_vs_catalogue(fallback)
    assert [ax.get_xlabel() for ax in fig.axes][-1] == "D5-95 (s)"

    none = [{k: v for k, v in r.items() if k not in ("magnitude", "rrup_km", "peer_d5_95_s")} for r in rows]
    assert sp.scale_vs_catalogue(none) is None


def test_bound_rows_are_up_triangles():
    rows = synthetic_rows(60)
    fig = sp.scale_vs_catalogue(rows)
    ax = fig.axes[0]
    up = MarkerStyle("^")
    tri = up.get_path().transformed(up.get_transform())  # as scatter draws it
    n_tri = 0
    for coll in ax.collections:
        v = coll.get_paths()[0].vertices if coll.get_paths() else np.empty((0, 2))
        if v.shape == tri.vertices.shape and np.allclose(v, tri.vertices):
            n_tri += len(coll.get_offsets())
    assert n_tri == sum(r["max_length_scale_is_bound"] for r in rows)
    legend = [t.get_text() for t in fig.axes[-1].get_legend().get_texts()]
    assert any(t.startswith("\u2265") and "bound" in t for t in legend)
    # without a bound, no triangles and no legend entry
    fig = sp.scale_vs_catalogue([{**r, "max_length_scale_is_bound": False} for r in rows])
    legend = [t.get_text() for t in fig.axes[-1].get_legend().get_texts()]
    assert not any("bound" in t for t in legend)


def test_titles_count_record_sets():
    rows = synthetic_rows(30)
    sz = {
        "sets_checked": 30,
        "torque_Nm": {"needs": [1.0, 2.0], "limit_now": 2.0, "least": {"50 %": 1.0}, "candidates": 2},
    }
    for fig in [*_figures(rows), sp.share_vs_torque(sz, "t")]:
        assert _title(fig).endswith("(30 record sets)")
    # a caller's title that already counts sets is kept as it is
    fig = sp.scale_vs_peaks(rows, "30 sets, L = 0.1")
    assert _title(fig) == "30 sets, L = 0.1"
    missing = [*rows, {"set": "X", "max_length_scale": None}]
    assert _title(sp.scale_vs_peaks(missing, "t")).endswith("(31 record sets)")


def test_ten_thousand_rows_draw():
    rows = synthetic_rows(10_000)
    for fig in _figures(rows):
        fig.canvas.draw()
        for ax in fig.axes:
            assert len(ax.texts) <= 12
            # one scatter per colour group (and marker), not one per point
            assert len(ax.collections) <= 2 * len(BINDING) + 1
