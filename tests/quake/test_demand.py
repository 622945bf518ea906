"""What a record asks of the table, measured right (issue 21, items 3, 4, 6).

- The demand away from the workspace's edge: a synthetic target that leaves the workspace; its dynamic
  peaks away from the span equal those of the same target clipped before the approach (an independent
  check of a record with no span at all), and the approach window is where the IK condition (of
  ``Model.inverse``) exceeds twice home's (an independent finite-difference Jacobian).
- Thermal sizing: the RMS torque per crank over the record and its D5-95 window against numpy's trapezoid
  rule and an independent Husid curve; ``continuous_torque_Nm`` binds or not around it; the sizing's
  continuous answer from rows.
- ``parasitic_rotation_deg``: the rotation from home against MODEL.md section 5's closed-form direct
  kinematics written here in numpy (checked on MODEL.md's own values first); the limit binds or not.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from capaman_opt import Model
from capaman_opt import quake as q
from capaman_opt.limits import DYNAMIC, Limits
from capaman_opt.quake.defaults import APPROACH_COND_RATIO
from capaman_opt.quake.target import PlatformTarget
from capaman_opt.quake.verdict import runs
from capaman_opt.survey import sizing

HOME_DEG = 69.0
DT = 0.002
TP = 2.0  # s: period of the sin^2 excursion
LIMITS = Limits(
    torque=2.0, speed=math.radians(360.0), accel=math.radians(1e5), alpha_min=math.radians(45.0),
    alpha_max=math.radians(135.0), stroke=0.04, cone=math.radians(30.0),
)  # fmt: skip


@pytest.fixture(scope="module")
def model() -> Model:
    return Model()


def excursion(model: Model, peak: float, axis: str = "x", until: float = TP) -> PlatformTarget:
    """d(t) = -peak sin^2(pi t / TP) on ``axis`` from home, for t in [0, until]."""
    t = DT * np.arange(int(round(until / DT)) + 1)
    w = math.pi / TP
    d, v, a = -peak * np.sin(w * t) ** 2, -peak * w * np.sin(2 * w * t), -2 * peak * w**2 * np.cos(2 * w * t)
    ha = np.full(3, math.radians(HOME_DEG))
    pose = np.ravel(model.direct(ha)["pose"])
    return PlatformTarget(t, (axis,), d[:, None], v[:, None], a[:, None], ha, pose, t.copy())


def clipped(tg: PlatformTarget, n: int) -> PlatformTarget:
    return replace(tg, t=tg.t[:n], disp=tg.disp[:n], vel=tg.vel[:n], accel=tg.accel[:n], t_record=tg.t_record[:n])


def cond_fd(model: Model, alpha: np.ndarray, h: float = 1e-6) -> float:
    """2-norm condition of d(x, y, z)/d(alpha) by central differences of ``Model.direct``."""
    cols = []
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        cols.append((np.ravel(model.direct(alpha + e)["pose"])[:3] - np.ravel(model.direct(alpha - e)["pose"])[:3])
                    / (2 * h))  # fmt: skip
    return float(np.linalg.cond(np.column_stack(cols)))


# --------------------------------------------------------------------------- item 3: the approach
@pytest.fixture(scope="module")
def out_of_reach(model: Model) -> tuple[PlatformTarget, q.QuakeCheck]:
    # 60 mm along -x: the workspace ends about 40 mm from home; the target stays beyond it to the end
    tg = excursion(model, 0.06, until=TP / 2)
    return tg, q.check(tg, model, LIMITS)


def test_the_approach_window_is_where_the_ik_condition_exceeds_twice_home_s(model: Model, out_of_reach) -> None:
    tg, qc = out_of_reach
    (sp,) = qc.unreachable
    assert sp.end == len(tg.t) - 1  # the target stays out of reach to its end
    ((a, b),) = runs(qc.approach)
    assert b == sp.start - 1
    threshold = APPROACH_COND_RATIO * cond_fd(model, tg.home_alpha)
    assert qc.approach_rule["cond_threshold"] == pytest.approx(threshold, rel=1e-6)
    assert np.all(qc.ik.cond[a : b + 1] > threshold) and qc.ik.cond[a - 1] <= threshold
    assert a < b - 2  # a window of several samples, not one


def test_peaks_away_from_the_span_are_those_of_the_record_clipped_before_the_approach(
    model: Model, out_of_reach
) -> None:
    tg, qc = out_of_reach
    a = int(np.flatnonzero(qc.approach)[0])
    ref = q.check(clipped(tg, a), model, LIMITS)
    assert not ref.unreachable and ref.valid.all()
    full, cut = q.check_report(qc), q.check_report(ref)
    assert full["verdict"][0].startswith("target out of reach")  # the verdict still says so
    for name in ("torque", "speed", "accel"):
        assert name in DYNAMIC
        e, r = full["limits"][name], cut["limits"][name]
        assert e["peak"] == pytest.approx(r["peak"], rel=1e-9), name
        for pc, pr in zip(e["per_crank"], r["per_crank"], strict=True):
            assert pc["peak"] == pytest.approx(pr["peak"], rel=1e-9) and pc["t_s"] == pytest.approx(pr["t_s"])
            # the approach's own peak, beside, inside the window and above the demand
            assert pc["approach_peak"] > pc["peak"]
            assert tg.t[a] <= pc["approach_t_s"] < tg.t[qc.unreachable[0].start]
        assert e["approach_peak"] == max(pc["approach_peak"] for pc in e["per_crank"])
    # without the window, the approach's torque would be the record's demand: the test could fail
    idx = np.flatnonzero(qc.valid)
    assert np.max(np.abs(qc.evaluation.tau)) > 2 * full["limits"]["torque"]["peak"]
    assert idx[-1] == qc.unreachable[0].start - 1
    ap = full["approach"]
    assert ap["samples"] == int(np.count_nonzero(qc.approach)) and len(ap["windows"]) == 1
    assert ap["windows"][0]["t_s"] == [pytest.approx(tg.t[a]), pytest.approx(tg.t[qc.unreachable[0].start - 1])]


def test_a_reachable_record_has_no_approach(model: Model) -> None:
    qc = q.check(excursion(model, 0.01, until=0.2), model, LIMITS)
    assert not qc.approach.any() and not qc.approach_checks
    r = q.check_report(qc)
    assert r["approach"]["windows"] == [] and "approach_peak" not in r["limits"]["torque"]


# --------------------------------------------------------------------------- item 4: RMS torque
def husid_window(a: np.ndarray, dt: float, lo: float = 0.05, hi: float = 0.95) -> tuple[float, float]:
    """The D5-95 window (s from the first sample), independently: numpy's cumulative trapezoid of a^2."""
    h = np.concatenate([[0.0], np.cumsum((a[1:] ** 2 + a[:-1] ** 2) / 2 * dt)])
    h /= h[-1]
    t = dt * np.arange(len(a))
    return float(np.interp(lo, h, t)), float(np.interp(hi, h, t))


@pytest.fixture(scope="module")
def thermal(model: Model) -> tuple[PlatformTarget, q.QuakeCheck]:
    # a 20 mm excursion along y over 0.6 s: reachable, the acceleration's energy away from the ends
    tg = excursion(model, 0.02, axis="y", until=0.6)
    return tg, q.check(tg, model, LIMITS)


def test_rms_torque_over_the_record_and_its_d5_95_window(thermal) -> None:
    tg, qc = thermal
    assert qc.valid.all()
    tau, t = qc.evaluation.tau, tg.t
    rec = np.sqrt(np.trapezoid(tau**2, t, axis=0) / (t[-1] - t[0]))
    t5, t95 = husid_window(tg.accel[:, 0], DT)
    w = (t >= t5) & (t <= t95)
    win = np.sqrt(np.trapezoid(tau[w] ** 2, t[w], axis=0) / (t[w][-1] - t[w][0]))
    assert qc.torque_rms["record"] == pytest.approx(rec, rel=1e-12)
    assert qc.torque_rms["d5_95"] == pytest.approx(win, rel=1e-12)
    assert qc.d5_95_s == pytest.approx((t5, t95), abs=1e-9)
    r = q.check_report(qc)["torque_rms"]
    assert r["record_Nm"] == pytest.approx(rec.tolist()) and r["d5_95_Nm"] == pytest.approx(win.tolist())
    assert r["d5_95_t_record_s"] == pytest.approx([t5, t95], abs=1e-9)  # t_record = t here
    from capaman_opt.quake.runs import _rms_lines

    (line,) = _rms_lines(r)  # the screen says both, per crank
    assert line.startswith("  RMS torque per crank: record ") and f"{rec[0]:.4g} N m" in line
    assert f"D5-95 (record t {t5:.3g}-{t95:.3g} s) " in line and f"{win[2]:.4g} N m" in line


@pytest.mark.parametrize("factor", [0.99, 1.01])
def test_continuous_torque_limit_binds_or_not(model: Model, thermal, factor: float) -> None:
    tg, qc = thermal
    need = float(np.max(np.fmax(qc.torque_rms["record"], qc.torque_rms["d5_95"])))
    lim = replace(LIMITS, continuous_torque=factor * need)
    qk = q.check(tg, model, lim)
    c = max((c for c in qk.checks if c.name == "continuous_torque"), key=lambda c: c.peak)
    assert c.peak == pytest.approx(need, rel=1e-12)
    names = [v.check.name for v in qk.violations]
    if factor < 1:
        assert "continuous_torque" in names
        v = next(v for v in qk.violations if v.check.name == "continuous_torque")
        assert v.sentence.startswith(f"RMS torque of crank {c.crank} is {need:.4g} N m from t = ")
        assert "continuous_torque_Nm" in v.sentence
    else:
        assert "continuous_torque" not in names and qk.feasible == qc.feasible


def test_sizing_answers_the_continuous_torque_from_the_rows() -> None:
    rows = [{"set": f"s{i}", "status": "ok", "feasible": True, "feasible_except_continuous": True,
             "rms_torque_Nm": 0.1 * (i + 1), "rms_torque_d5_95_Nm": 0.1 * (i + 1) + (0.5 if i == 0 else 0.05)}
            for i in range(4)]  # fmt: skip
    rows.append({"set": "kin", "status": "ok", "feasible": False, "feasible_except_continuous": False,
                 "rms_torque_Nm": 0.01, "rms_torque_d5_95_Nm": 0.01})  # fmt: skip
    e = sizing.motor_sizing(rows, Limits(continuous_torque=1.0), 0.1, None)["continuous_torque_Nm"]
    # needs: the larger window of each candidate: 0.6, 0.25, 0.35, 0.45 -> sorted 0.25, 0.35, 0.45, 0.6
    assert e["needs"] == pytest.approx([0.25, 0.35, 0.45, 0.6])
    assert e["least"]["50%"] == pytest.approx(0.45)  # ceil(0.5 * 5) = 3rd
    assert e["least"]["90%"] is None and e["limit_now"] == 1.0


# --------------------------------------------------------------------------- item 6: parasitic rotation
def rot(theta: float, phi: float, psi: float) -> np.ndarray:
    cz, sz, cy, sy, cx, sx = (f(a) for a in (theta, phi, psi) for f in (math.cos, math.sin))
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    return rz @ ry @ rx


def dk_pose(alpha: np.ndarray, b: float = 0.080, h: float = 0.116, rp: float = 0.1095) -> np.ndarray:
    """MODEL.md section 5, steps 1-4, for the prototype: alpha (3,) rad -> (x, y, z, theta, phi, psi)."""
    ph = np.radians([0.0, 120.0, 240.0])
    cp, sp = np.cos(ph), np.sin(ph)
    yk, zk = b * np.cos(alpha), h + b * np.sin(alpha)
    z = zk.mean()
    n1, n2 = 2 / (3 * rp) * np.sum(zk * cp), 2 / (3 * rp) * np.sum(zk * sp)
    n3 = math.sqrt(1 - n1**2 - n2**2)
    phi, psi = -math.asin(n1), math.atan2(n2, n3)
    q0 = rot(0.0, phi, psi) @ (rp * np.vstack([cp, sp, np.zeros(3)]))
    u, v = q0[1] * cp - q0[0] * sp, q0[0] * cp + q0[1] * sp
    big_a, big_b = u.sum(), v.sum()
    theta = math.atan2(big_b, big_a) - math.acos(yk.sum() / math.hypot(big_a, big_b))
    wk = yk - u * math.cos(theta) - v * math.sin(theta)
    return np.array([-(2 / 3) * np.sum(wk * sp), (2 / 3) * np.sum(wk * cp), z, theta, phi, psi])


def test_the_numpy_direct_kinematics_meets_model_md_s_values() -> None:
    assert dk_pose(np.radians([60.0, 90.0, 120.0])) == pytest.approx(
        [-0.02303567, 0.03989894, 0.18885469, 0.00092338, 0.03263279, 0.05657189], abs=1e-8
    )
    assert math.degrees(dk_pose(np.radians([60.0, 60.0, 60.0]))[3]) == pytest.approx(21.43, abs=5e-3)


def reference_rotation_deg(alpha: np.ndarray, home_alpha: np.ndarray) -> np.ndarray:
    """The angle of R_home^T R(t) (deg) from the numpy DK: arccos((trace - 1) / 2), independently."""
    r0 = rot(*dk_pose(home_alpha)[3:])
    out = []
    for a in alpha:
        m = r0.T @ rot(*dk_pose(a)[3:])
        out.append(math.degrees(math.acos(min(1.0, (np.trace(m) - 1) / 2))))
    return np.array(out)


@pytest.fixture(scope="module")
def tilted(model: Model) -> tuple[PlatformTarget, q.QuakeCheck, float]:
    # 25 mm along x: the platform turns about z (theta) and tilts as it goes
    tg = excursion(model, 0.025, axis="x", until=1.0)
    qc = q.check(tg, model, LIMITS)
    ref = reference_rotation_deg(qc.alpha[::10], tg.home_alpha)
    return tg, qc, float(ref.max())


def test_rotation_from_home_against_the_closed_form(tilted) -> None:
    tg, qc, ref = tilted
    assert qc.valid.all() and ref > 1.0
    par = qc.parasitic["angle_deg"]
    # the reference peak is taken on every 10th sample: the check's own (every sample) is at least it
    assert ref * (1 - 1e-9) <= par["peak"] <= ref * (1 + 1e-3)
    assert par["peak"] == pytest.approx(reference_rotation_deg(qc.alpha[[int(round(par["t_s"] / DT))]],
                                                               tg.home_alpha)[0], rel=1e-7)  # fmt: skip


@pytest.mark.parametrize("factor", [0.95, 1.05])
def test_parasitic_rotation_limit_binds_or_not(model: Model, tilted, factor: float) -> None:
    tg, qc, ref = tilted
    qk = q.check(tg, model, replace(LIMITS, parasitic_rotation=math.radians(factor * ref)))
    (c,) = [c for c in qk.checks if c.name == "parasitic_rotation"]
    assert c.peak == pytest.approx(qc.parasitic["angle_deg"]["peak"], rel=1e-12)
    broken = [v for v in qk.violations if v.check.name == "parasitic_rotation"]
    assert bool(broken) == (factor < 1)
    if broken:
        assert broken[0].sentence.startswith(f"platform rotation from home exceeds {factor * ref:.4g} deg")
    r = q.check_report(qk)["limits"]["parasitic_rotation"]
    assert r["checked"] and r["ok"] == (factor > 1) and r["peak"] == pytest.approx(c.peak)


def test_the_length_scale_search_stops_at_the_rotation_limit(model: Model) -> None:
    """``parasitic_rotation_deg`` binds a scale search like any limit: the largest feasible L has its rotation
    (closed-form DK of its cranks) within the bound, the first infeasible one beyond it."""
    from testdata import RECORDS

    from capaman_opt.io.records import read_record
    from capaman_opt.quake.similitude import Similitude

    motion = q.prepare(read_record(RECORDS / "RSN6_IMPVALL.I_I-ELC180.AT2"), ["x"], window_s=(1.0, 4.0))
    home = q.resolve_home(motion, model, q.DEFAULT_LIMITS, None)
    bound = 2.0  # deg
    lim = replace(q.DEFAULT_LIMITS, parasitic_rotation=math.radians(bound), torque=None, speed=None)
    s = q.max_length_scale(motion, model, lim, home, tol=1e-2)
    assert s.value is not None and s.infeasible_at is not None
    assert s.binding.startswith("platform rotation from home exceeds 2 deg")

    def rotation_at(L: float) -> float:
        qc = q.check(q.to_platform(motion, Similitude(L), home, ramp=False), model, lim)
        assert qc.valid.all()
        return float(reference_rotation_deg(qc.alpha, home.alpha).max())

    assert rotation_at(s.value) <= bound * (1 + 1e-3) < rotation_at(s.infeasible_at)


def test_survey_columns_are_the_demand_away_from_the_edge(out_of_reach, thermal) -> None:
    from types import SimpleNamespace

    from capaman_opt.survey.task import _motor_figures

    tg, qc = out_of_reach
    a = int(np.flatnonzero(qc.approach)[0])
    keep = np.zeros(len(tg.t), bool)
    keep[:a] = True  # the samples before the approach: the clipped record's
    row = _motor_figures(SimpleNamespace(check=qc), LIMITS)
    idx = np.flatnonzero(qc.valid)
    tau = np.abs(qc.evaluation.tau)
    assert row["peak_torque_Nm"] == np.max(tau[keep[idx]])
    assert row["approach_peak_torque_Nm"] == np.max(tau[qc.approach[idx]]) > row["peak_torque_Nm"]
    assert row["feasible_except_torque"] is False  # out of reach: no motor makes it feasible
    _, qt = thermal
    row = _motor_figures(SimpleNamespace(check=qt), LIMITS)
    for k in range(3):
        assert row[f"rms_torque{k + 1}_Nm"] == qt.torque_rms["record"][k]
        assert row[f"rms_torque{k + 1}_d5_95_Nm"] == qt.torque_rms["d5_95"][k]
    assert row["rms_torque_Nm"] == max(qt.torque_rms["record"]) and "approach_peak_torque_Nm" not in row
    assert row["peak_rotation_deg"] == qt.parasitic["angle_deg"]["peak"]
