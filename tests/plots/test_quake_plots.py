"""The quake figures (issue 9, points 1 and 7): unreachable spans shaded, y axes scaled to the
reachable data (the limit lines stay visible), a strokes panel, coincident cranks visible, the
worst-sample label clear of the data.

The figures are matplotlib Figure objects; the tests read their artists (axis limits, patches,
lines, titles, legends) against values computed here: the limits, the check's spans, the
level-pose symmetry of a vertical motion (MODEL.md section 4: all three cranks equal).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.patches import Rectangle
from testdata import RECORDS

from capaman_opt import Model, Trajectory
from capaman_opt import quake as q
from capaman_opt.io import quake_problem
from capaman_opt.limits import Limits
from capaman_opt.limits import check as check_limits
from capaman_opt.plots import quake as qp
from capaman_opt.quake.target import PlatformTarget

TORQUE = 2.0  # N m: the default torque limit (quake.defaults)
LIMITS = Limits(torque=TORQUE, speed=math.radians(360.0), stroke=0.04, cone=math.radians(30.0))


@pytest.fixture(scope="module")
def oak() -> q.QuakeCheck:
    opts = quake_problem.Options(records=[str(RECORDS / "Oak_2_50_5_FN.AT2")], length_scale="0.05", no_search=True)
    job = quake_problem.read(opts)
    _, _, target = job.prepare()
    qc = q.check(target, job.model, job.limits)
    assert qc.unreachable  # the case: the target leaves the workspace on x
    return qc


def reach_patches(ax) -> list[Rectangle]:
    return [p for p in ax.patches if p.get_label() == "out of reach" or p.get_hatch() == "//"]


def test_torque_axis_keeps_the_limit_visible_and_says_the_peak(oak: q.QuakeCheck) -> None:
    fig = qp.torque_speed(oak)
    ta, sa, st = fig.axes[:3]
    lo, hi = ta.get_ylim()
    # within a few times the 2 N m limit, although the approach to the fold reaches ~147 N m
    assert TORQUE < hi <= 4 * TORQUE and -4 * TORQUE <= lo < -TORQUE
    peak = float(np.nanmax(np.abs(oak.evaluation.tau)))
    assert peak > 10 * hi
    labels = ta.get_legend_handles_labels()[1]
    assert any(f"peak {peak:.4g} N m" in s and "off scale" in s for s in labels), labels
    lim_speed = 360.0
    assert sa.get_ylim()[1] <= 4 * lim_speed
    assert st.get_ylim()[1] >= 40.0  # the stroke limit line (mm) is inside the strokes panel


def test_span_patches_at_the_spans_times(oak: q.QuakeCheck) -> None:
    t = oak.target.t
    want = [(t[sp.start], t[sp.end]) for sp in oak.unreachable]
    figs = {
        "torque_speed": qp.torque_speed(oak),
        "rotation": qp.rotation(oak),
        "tracking": qp.tracking(oak.target, oak.evaluation, oak.valid, oak.violations),
    }
    for name, fig in figs.items():
        for ax in fig.axes:
            if not ax.lines:  # secondary (record-time) axes
                continue
            got = [(p.get_x(), p.get_x() + p.get_width()) for p in reach_patches(ax)]
            assert len(got) == len(want), name
            for (a, b), (ga, gb) in zip(want, got, strict=True):
                assert ga == pytest.approx(a) and gb == pytest.approx(b), name
    assert "out of reach" in figs["torque_speed"].axes[0].get_legend_handles_labels()[1]


def test_strokes_panel_against_the_stroke_limit(oak: q.QuakeCheck) -> None:
    st = qp.torque_speed(oak).axes[2]
    assert "stroke" in st.get_title(loc="left")
    ys = {round(float(ln.get_ydata()[0]), 9) for ln in st.lines if len(ln.get_ydata()) == 2}
    assert {40.0, -40.0} <= ys  # the 0.04 m limit, in mm
    s_mm = oak.evaluation.s * 1e3
    data = [ln for ln in st.lines if ln.get_label() in ("s1", "s2", "s3")]
    assert len(data) == 3
    for k, ln in enumerate(data):
        y = np.asarray(ln.get_ydata(), float)[oak.valid]
        np.testing.assert_allclose(y, s_mm[:, k])


def vertical_case(model: Model) -> tuple[PlatformTarget, q.QuakeCheck]:
    """z(t) = -A sin^2(pi t / P): a purely vertical motion from the level home, all cranks alike."""
    dt, P, A = 0.005, 2.0, 0.004
    t = dt * np.arange(int(P / dt) + 1)
    w = math.pi / P
    d = -A * np.sin(w * t) ** 2
    v = -A * w * np.sin(2 * w * t)
    a = -2 * A * w**2 * np.cos(2 * w * t)
    ha = np.full(3, math.radians(60.0))
    pose = np.ravel(model.direct(ha)["pose"])
    tg = PlatformTarget(t, ("z",), d[:, None], v[:, None], a[:, None], ha, pose, t.copy())
    return tg, q.check(tg, model, LIMITS)


def test_coincident_cranks_stay_visible() -> None:
    model = Model()
    _, qc = vertical_case(model)
    assert qc.feasible
    tau = qc.evaluation.tau
    assert np.max(np.abs(tau[:, 0] - tau[:, 2])) < 1e-9 * np.max(np.abs(tau))  # level pose: cranks alike
    fig = qp.torque_speed(qc)
    for ax in fig.axes[:3]:
        lines = [ln for ln in ax.lines if ln.get_label()[-1:] in "123" and len(ln.get_xdata()) > 2]
        assert len(lines) == 3
        looks = {(ln.get_linestyle(), ln.get_linewidth()) for ln in lines}
        assert len(looks) == 3
        # each crank drawn above a wider one: the lower ones show around it
        order = sorted(lines, key=lambda ln: ln.get_zorder())
        widths = [ln.get_linewidth() for ln in order]
        assert widths == sorted(widths, reverse=True)
        assert ax.get_legend().get_title().get_text() == "cranks 1-3 coincide"


def test_worst_label_is_clear_of_the_data() -> None:
    model = Model()
    # the paper's example (MODEL.md section 8): 60 -> 120 deg in 0.5 s, cubic law, all cranks equal
    t = np.linspace(0.0, 0.5, 101)
    s = t / 0.5
    a0, a1 = math.radians(60.0), math.radians(120.0)
    al = a0 + (a1 - a0) * (3 * s**2 - 2 * s**3)
    ad = (a1 - a0) * (6 * s - 6 * s**2) / 0.5
    add = (a1 - a0) * (6 - 12 * s) / 0.25
    ev = model.evaluate(Trajectory(t, np.tile(al[:, None], 3), np.tile(ad[:, None], 3), np.tile(add[:, None], 3)))
    lim = Limits(torque=0.7, speed=math.radians(360.0), stroke=0.04)  # torque broken at t = 0 (0.81 N m)
    fig = qp.torque_speed_ev(ev, check_limits(ev, lim), lim, None)
    renderer = FigureCanvasAgg(fig).get_renderer()
    ta = fig.axes[0]
    assert not any("worst" in tx.get_text() for tx in ta.texts)
    title = ta.title if "worst" in ta.title.get_text() else ta._right_title
    assert "worst" in title.get_text() and "torque of crank" in title.get_text()
    box, area = title.get_window_extent(renderer), ta.get_window_extent(renderer)
    assert box.y0 >= area.y1 - 1.0  # above the plotting area: the circle cannot cover it
