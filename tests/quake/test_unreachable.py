"""Reach failures are kinematic verdicts (issue 9, point 1).

A synthetic platform target leaves the workspace on x for a known span: its expected
span comes from an independent bisection of the reach along x with ``Model.inverse``
(a ray from home, warm-started, converged and within the IK condition bound), not from
the check. Then the Oak record end to end through the CLI.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from testdata import RECORDS

from capaman_opt import Model
from capaman_opt import quake as q
from capaman_opt.cli import main
from capaman_opt.limits import DYNAMIC, Limits
from capaman_opt.quake.defaults import IK_COND_MAX, IK_TOL
from capaman_opt.quake.target import PlatformTarget
from capaman_opt.quake.verdict import runs

HOME_DEG = 69.0
LIMITS = Limits(
    torque=2.0, speed=math.radians(360.0), alpha_min=math.radians(45.0), alpha_max=math.radians(135.0),
    stroke=0.04, cone=math.radians(30.0),
)  # fmt: skip
DT = 0.002
TP = 2.0  # s: duration of the excursion
EXTRA = 0.004  # m: how far the excursion goes beyond the reach


@pytest.fixture(scope="module")
def model() -> Model:
    return Model()


def home_alpha() -> np.ndarray:
    return np.full(3, math.radians(HOME_DEG))


def reach_minus_x(model: Model) -> float:
    """How far H can move along -x from home with the IK converged and within IK_COND_MAX (bisection)."""
    a0 = home_alpha()
    p0 = np.ravel(model.direct(a0)["pose"])[:3]

    def ok(s: float) -> bool:
        ray = np.tile(p0, (400, 1))
        ray[:, 0] -= np.linspace(0.0, s, 400)
        r = model.inverse(ray, ("x", "y", "z"), alpha0=a0, tol=IK_TOL)
        return bool(r.converged.all() and np.all(r.cond <= IK_COND_MAX))

    lo, hi = 0.0, 0.2
    assert ok(lo) and not ok(hi)
    for _ in range(45):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


def excursion_target(model: Model, peak: float) -> PlatformTarget:
    """x(t) = -peak sin^2(pi t / TP): from rest at home to -peak at TP/2 and back to rest."""
    t = DT * np.arange(int(round(TP / DT)) + 1)
    w = math.pi / TP
    d = -peak * np.sin(w * t) ** 2
    v = -peak * w * np.sin(2 * w * t)
    a = -2 * peak * w**2 * np.cos(2 * w * t)
    ha = home_alpha()
    pose = np.ravel(model.direct(ha)["pose"])
    return PlatformTarget(t, ("x",), d[:, None], v[:, None], a[:, None], ha, pose, t.copy())


@pytest.fixture(scope="module")
def case(model: Model) -> tuple[PlatformTarget, q.QuakeCheck, np.ndarray]:
    reach = reach_minus_x(model)
    tg = excursion_target(model, reach + EXTRA)
    qc = q.check(tg, model, LIMITS)
    beyond = -tg.disp[:, 0] > reach  # the independent expectation of the span
    return tg, qc, beyond


def test_span_times_and_samples_from_an_independent_reach(case: tuple) -> None:
    tg, qc, beyond = case
    assert not qc.feasible
    assert len(qc.unreachable) == 1
    sp = qc.unreachable[0]
    i0, i1 = int(np.flatnonzero(beyond)[0]), int(np.flatnonzero(beyond)[-1])
    # one sample of slack each side: the bisection's edge can fall between two samples
    assert abs(sp.start - i0) <= 1 and abs(sp.end - i1) <= 1
    assert sp.samples == sp.end - sp.start + 1
    assert sp.axis == "x"
    # the target is at most EXTRA beyond a reachable point (home - reach e_x), and beyond the fold
    assert 0.0 < sp.miss_m <= EXTRA * (1 + 1e-6)


def test_the_span_is_one_kinematic_verdict_first(case: tuple) -> None:
    tg, qc, _ = case
    sp = qc.unreachable[0]
    v = qc.verdict[0]
    a, b = tg.t[sp.start], tg.t[sp.end]
    assert v.startswith(f"target out of reach from t = {a:.4g} s to {b:.4g} s (record time {a:.4g} to {b:.4g} s)")
    assert f"missed by {sp.miss_m * 1e3:.3g} mm on axis x" in v
    assert sum("out of reach" in s and s.startswith("target") for s in qc.verdict) == 1
    assert not any("inverse kinematics" in s for s in qc.verdict)


def test_dynamic_peaks_exclude_the_span(case: tuple) -> None:
    tg, qc, beyond = case
    sp = qc.unreachable[0]
    span = np.zeros(len(tg.t), bool)
    span[sp.start : sp.end + 1] = True
    assert not qc.valid[span].any()
    assert np.all(np.isnan(qc.alpha_dot[span]))
    idx = np.flatnonzero(qc.valid)
    assert qc.evaluation is not None and len(qc.evaluation.t) == idx.size
    for c in qc.checks:
        if c.name in DYNAMIC:
            assert not span[idx[c.index]], c
    # the samples beyond the IK condition bound are excluded too (only converged ones were before)
    assert np.all(qc.ik.cond[qc.valid] <= IK_COND_MAX)


def test_violations_next_to_the_span_say_so(case: tuple) -> None:
    tg, qc, _ = case
    sp = qc.unreachable[0]
    for v in qc.violations[1:]:
        near = any(b >= sp.start - 4 and a <= sp.end + 4 for a, b in v.intervals)
        run = next(r for r in v.intervals if r[0] <= v.worst_index <= r[1])
        worst_near = run[1] >= sp.start - 4 and run[0] <= sp.end + 4
        if v.check.name in DYNAMIC and worst_near:
            assert "out-of-reach span" in v.sentence, v.sentence
        if not near:
            assert "out-of-reach span" not in v.sentence


def test_report_lists_the_span(case: tuple) -> None:
    tg, qc, _ = case
    r = q.check_report(qc)
    (u,) = r["unreachable"]
    sp = qc.unreachable[0]
    assert u["t_s"] == [pytest.approx(tg.t[sp.start]), pytest.approx(tg.t[sp.end])]
    assert u["t_record_s"] == u["t_s"]  # t_record = t in this target
    assert u["samples"] == sp.samples and u["axis"] == "x"
    assert u["miss_mm"] == pytest.approx(sp.miss_m * 1e3)
    json.dumps(r["unreachable"], allow_nan=False)


def test_all_reachable_gives_an_empty_list(model: Model) -> None:
    tg = excursion_target(model, 0.01)
    qc = q.check(tg, model, LIMITS)
    assert qc.unreachable == [] and q.check_report(qc)["unreachable"] == []


def test_oak_end_to_end(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    rec = RECORDS / "Oak_2_50_5_FN.AT2"
    out = tmp_path / "oak"
    rc = main(["quake", "check", str(rec), "--length-scale", "0.05", "--no-search", "--out", str(out)])
    assert rc == 3
    text = capsys.readouterr().out
    assert "out of reach" in text
    assert "checked: " in text and "torque" in text.split("checked: ")[1]
    assert "approach to the out-of-reach spans (" in text and "left out of the peaks above" in text
    r = json.loads((out / "report.json").read_text())
    assert r["unreachable"], r["verdict"]
    u = r["unreachable"][0]
    # the record as PEER processed it (integration only; 0.9023 s under the raw chain it used to get)
    assert u["t_s"][0] == pytest.approx(0.9000, abs=1e-3) and u["axis"] == "x"
    assert r["verdict"][0].startswith("target out of reach")
    assert r["crank_table"] is None and not (out / "crank_table.csv").exists()
    # the torque peaks of the approach to the span are its own, beside the record's demand (issue 21, item 3)
    (w_in, w_out) = r["approach"]["windows"]
    assert w_in["t_s"][1] < u["t_s"][0] < u["t_s"][1] < w_out["t_s"][0]
    torque = r["limits"]["torque"]
    assert w_in["t_s"][0] <= torque["approach_t_s"] <= w_out["t_s"][1]
    assert not any(w["t_s"][0] <= torque["t_s"] <= w["t_s"][1] for w in (w_in, w_out))
    assert torque["approach_peak"] > 10 * torque["peak"]
    tv = [v for v in r["verdict"] if v.startswith("torque of crank")]
    assert all(f"{torque['approach_peak']:.4g} N m" not in v for v in tv)


def test_samples_beyond_the_condition_bound_are_a_span_and_not_evaluated(model: Model) -> None:
    # an excursion within reach, with a condition bound between the IK's least and largest condition
    tg = excursion_target(model, 0.6 * reach_minus_x(model))
    ik = model.inverse(tg.positions(), ("x", "y", "z"), alpha0=tg.home_alpha, tol=IK_TOL)
    assert ik.converged.all()
    bound = float(np.sqrt(ik.cond.min() * ik.cond.max()))
    over = ik.cond > bound
    qc = q.check(tg, model, LIMITS, ik_cond_max=bound)
    assert not qc.valid[over].any() and qc.valid[~over].all()
    assert [(sp.start, sp.end) for sp in qc.unreachable] == [
        (int(np.flatnonzero(over)[0]), int(np.flatnonzero(over)[-1]))
    ]
    sp = qc.unreachable[0]
    assert sp.cond_only and sp.miss_m == 0.0
    assert qc.verdict[0].startswith("target out of reach from t = ")
    assert f"beyond ik_cond_max = {bound:.4g}" in qc.verdict[0]
    assert q.check_report(qc)["unreachable"][0]["cause"] == "IK condition"


def test_two_spans_one_sentence(model: Model) -> None:
    reach = reach_minus_x(model)
    tg = excursion_target(model, reach + EXTRA)
    # the same excursion twice: x(t) = -peak sin^2(2 pi t / TP)
    t = tg.t
    w = 2 * math.pi / TP
    peak = reach + EXTRA
    d, v, a = -peak * np.sin(w * t) ** 2, -peak * w * np.sin(2 * w * t), -2 * peak * w**2 * np.cos(2 * w * t)
    tg2 = PlatformTarget(t, ("x",), d[:, None], v[:, None], a[:, None], tg.home_alpha, tg.home_pose, t.copy())
    qc = q.check(tg2, model, LIMITS)
    beyond = -d > reach
    assert len(qc.unreachable) == 2 == len(runs(beyond))
    first, last = qc.unreachable[0], qc.unreachable[-1]
    assert qc.verdict[0].startswith("target out of reach from t = ")
    assert qc.verdict[0].endswith(f"; 1 more span between t = {t[first.start]:.4g} s and {t[last.end]:.4g} s")
    assert sum(s.startswith("target out of reach") for s in qc.verdict) == 1


# --------------------------------------------------------------------------- screen summary (point 4, quake side)
def test_fit_screen_lists_what_was_checked(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    # a short vertical cosine record (0.8 s of table time at L = 0.01): a feasible fit
    t = 0.01 * np.arange(801)
    w = 2 * math.pi / 8.0
    rec = tmp_path / "cosine_up.csv"
    rec.write_text("t_s,UP_m/s^2\n" + "".join(f"{ti:.2f},{-0.1 * w**2 / 2 * math.cos(w * ti)!r}\n" for ti in t))
    p = tmp_path / "p.toml"
    p.write_text(
        f'name = "cosine_up"\n[quake]\nrecords = ["{rec}"]\naxes = ["z"]\nlength_scale = 0.01\nhome_alpha_deg = 60\n'
        'search = false\n[processing]\ndemean = false\nbaseline_order = "off"\ntaper_fraction = 0.0\n'
        'bandpass_hz = "off"\ndisplacement_baseline_order = "off"\n'
        "[limits]\ntorque_Nm = 2.0\nspeed_degps = 360.0\nstroke_m = 0.04\n"
    )
    main(["quake", "fit", "--problem", str(p), "--out", str(tmp_path / "o")])
    line = next(s for s in capsys.readouterr().out.splitlines() if s.strip().startswith("checked: "))
    # the limits given, and the structural ones the problem left out, marked as defaults
    for word in ("torque", "speed", "stroke", "cone (default)", "DK margin (default)"):
        assert word in line, line


def _det_fd(model: Model, alpha: np.ndarray, h: float = 1e-6) -> float:
    """det of d(x, y, z)/d(alpha) by central differences of ``Model.direct`` (independent of the check)."""
    cols = []
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        p1 = np.ravel(model.direct(alpha + e)["pose"])[:3]
        p0 = np.ravel(model.direct(alpha - e)["pose"])[:3]
        cols.append((p1 - p0) / (2 * h))
    return float(np.linalg.det(np.column_stack(cols)))


def test_after_the_span_the_cranks_stay_on_home_s_assembly(case: tuple, model: Model) -> None:
    """Back from out of reach, the table takes its own pose again, not the other assembly of the same point
    (Newton warm-started at the fold used to land on every crank near 111 deg instead of 69 deg)."""
    tg, qc, _ = case
    end = qc.unreachable[-1].end
    after = np.flatnonzero(qc.valid)
    after = after[after > end]
    assert after.size > 10
    s0 = np.sign(_det_fd(model, home_alpha()))
    for i in after[:: max(1, after.size // 12)]:
        assert np.sign(_det_fd(model, qc.alpha[i])) == s0
    # the target ends at home at rest: so must the cranks
    np.testing.assert_allclose(qc.alpha[-1], home_alpha(), atol=1e-7)
