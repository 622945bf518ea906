"""The return ramp to rest after a record that ends in motion: gentle (jerk-limited, within a fraction of
each axis's PGA), planned under the limits.

References are independent of the code under test: the record's own peak displacement, a
single quintic from the record's end to rest (the law the ramp replaces, written out here),
the trapezoid integrals of the ramp's own velocity and acceleration, an IK of the ramp's positions by
``Model.inverse`` with crank rates from a cubic spline (not the check's exact-Jacobian rates),
and the level-pose kinematics of MODEL.md section 4 (z = h + b sin alpha).
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import cumulative_trapezoid
from scipy.interpolate import CubicSpline
from testdata import PEER_DOWNLOAD, RECORDS

from capaman_opt import Model, Trajectory
from capaman_opt import quake as q
from capaman_opt.errors import InputError
from capaman_opt.io import quake_problem
from capaman_opt.io.records import read_record
from capaman_opt.limits import Limits
from capaman_opt.limits import check as check_limits
from capaman_opt.quake import ramp, runs
from capaman_opt.quake.similitude import Similitude
from capaman_opt.quake.target import PlatformTarget

ELC = RECORDS / "RSN6_IMPVALL.I_I-ELC180.AT2"
B, H = 0.080, 0.116  # crank and rod lengths of the preset (MODEL.md section 2)
LIMITS = Limits(
    torque=2.0, speed=math.radians(360.0), alpha_min=math.radians(45.0), alpha_max=math.radians(135.0),
    stroke=0.04, cone=math.radians(30.0),
)  # fmt: skip


@pytest.fixture(scope="module")
def model() -> Model:
    return Model()


#: The raw chain (as for a record nobody processed), so that the windows below end where they did when
#: it was the default for PEER's records too: at samples of large velocity.
RAW_CHAIN = {"demean": True, "baseline_order": 2, "taper_fraction": 0.05, "bandpass_hz": [0.1, 25.0],
             "displacement_baseline_order": 6}  # fmt: skip


def windowed(end_s: float) -> q.RecordMotion:
    return q.prepare(read_record(ELC), ["x"], RAW_CHAIN, window_s=(0.0, end_s))


def within_ramp_bounds(tg: PlatformTarget, fraction: float = 0.1) -> None:
    """The ramp's platform acceleration within ``fraction`` of the record's PGA on every axis (or the
    record's last |accel| when larger: the brake starts from it), and its jerk (differences of the
    acceleration from the record's last sample on) within that bound per 0.1 s of record time."""
    rows = ramp_rows(tg)
    last = int(np.flatnonzero(~rows)[-1])
    pga = np.max(np.abs(tg.accel[~rows]), axis=0)
    bound = np.maximum(fraction * pga, np.abs(tg.accel[last]))
    assert np.all(np.max(np.abs(tg.accel[rows]), axis=0) <= bound * (1 + 1e-9))
    jerk = np.max(np.abs(np.diff(tg.accel[last:], axis=0)), axis=0) / tg.dt
    assert np.all(jerk <= bound / (0.1 * tg.time_scale) * (1 + 1e-6))


def ramp_rows(tg: PlatformTarget) -> np.ndarray:
    return ~np.isfinite(tg.t_record)


def plain_quintic_peak(tg: PlatformTarget) -> float:
    """Peak |disp| of a single quintic from the record's last (d, v, a) to rest at home (the law the ramp
    replaces), the shortest (0.05 s steps of record time) whose peak |accel| is within 10 % of the record's
    (or its last |accel|)."""
    rows = ramp_rows(tg)
    rec = np.flatnonzero(~rows)[-1]
    d, v, a = tg.disp[rec, 0], tg.vel[rec, 0], tg.accel[rec, 0]
    a_max = max(0.1 * np.max(np.abs(tg.accel[~rows, 0])), abs(a)) * (1 + 1e-9)
    for k in range(1, 641):
        T = 0.05 * k * tg.time_scale
        m = np.array([[T**3, T**4, T**5], [3 * T**2, 4 * T**3, 5 * T**4], [6 * T, 12 * T**2, 20 * T**3]])
        c3, c4, c5 = np.linalg.solve(m, -np.array([d + v * T + a * T**2 / 2, v + a * T, a]))
        s = np.linspace(0.0, T, 2001)
        if np.max(np.abs(a + 6 * c3 * s + 12 * c4 * s**2 + 20 * c5 * s**3)) <= a_max:
            return float(np.max(np.abs(d + v * s + a * s**2 / 2 + c3 * s**3 + c4 * s**4 + c5 * s**5)))
    raise AssertionError("no quintic within 32 s keeps 10 % of the record's peak acceleration")


# --------------------------------------------------------------------------- the law
@pytest.mark.parametrize(("end_s", "L"), [(9.0, 0.4), (5.0, 0.1)])
def test_a_window_ending_in_motion_gets_a_gentle_ramp(model: Model, end_s: float, L: float) -> None:
    motion = windowed(end_s)
    # the window is cut at a sample of large velocity
    assert abs(motion.vel[-1, 0]) > 0.5 * np.max(np.abs(motion.vel[:, 0]))
    home = q.resolve_home(motion, model, q.DEFAULT_LIMITS, None)
    tg = q.to_platform(motion, Similitude(L), home)
    rows = ramp_rows(tg)
    assert rows.any()
    # the ramp is gentle: within 10 % of the record's PGA, jerk-limited
    within_ramp_bounds(tg)
    assert tg.info["ramp"]["peaks"]["x"]["disp_m"] == pytest.approx(np.max(np.abs(tg.disp[rows, 0])))
    peak = np.max(np.abs(tg.disp[~rows, 0]))
    # it ends at rest at home, and its displacement and velocity are its velocity's and acceleration's integrals
    assert tg.disp[-1, 0] == 0.0 and tg.vel[-1, 0] == 0.0 and tg.accel[-1, 0] == 0.0
    i = np.flatnonzero(rows)
    seg = slice(i[0] - 1, None)  # from the record's last sample on: the join is continuous
    d_int = tg.disp[i[0] - 1, 0] + cumulative_trapezoid(tg.vel[seg, 0], dx=tg.dt, initial=0.0)
    v_int = tg.vel[i[0] - 1, 0] + cumulative_trapezoid(tg.accel[seg, 0], dx=tg.dt, initial=0.0)
    assert np.max(np.abs(d_int - tg.disp[seg, 0])) < 1e-3 * peak
    assert np.max(np.abs(v_int - tg.vel[seg, 0])) < 1e-2 * np.max(np.abs(tg.vel[:, 0]))


def independent_ramp_check(model: Model, tg: PlatformTarget, limits: Limits, alpha0: np.ndarray) -> list:
    """Every limit on the ramp rows (and the record's last row): IK by ``Model.inverse``, rates by a spline."""
    i0 = int(np.flatnonzero(ramp_rows(tg))[0]) - 1
    t = tg.t[i0:]
    ik = model.inverse(tg.positions()[i0:], ("x", "y", "z"), alpha0=alpha0, tol=1e-12)
    assert ik.converged.all()
    sp = CubicSpline(t, ik.alpha, axis=0)
    return check_limits(model.evaluate(Trajectory(t, sp(t), sp(t, 1), sp(t, 2))), limits)


def test_a_windowed_record_is_feasible_where_its_record_is(model: Model) -> None:
    motion = windowed(9.0)
    home = q.resolve_home(motion, model, q.DEFAULT_LIMITS, None)
    sim = Similitude(0.4)
    # the record part alone is feasible ...
    assert q.check(q.to_platform(motion, sim, home, ramp=False), model, q.DEFAULT_LIMITS).feasible
    # so the run's check of the windowed record is feasible, its ramp planned within the limits
    job = quake_problem.read(quake_problem.Options(records=[str(ELC)], axes="x", length_scale="0.4",
                                                   record_window="0,9", no_search=True))  # fmt: skip
    job.processing = RAW_CHAIN
    run = runs.run_check(job)
    assert run.report["feasible"] is True, run.report["verdict"]
    r = run.report["ramp"]
    assert r["added"] and r["within_limits"] is True and r["tries"][-1]["within_limits"] is True
    # the gentle first plan (10 % of the PGA) travels out of reach at this scale: harder brakes are tried
    # until one is within the limits, and the report says how hard it brakes
    assert (r["level"] == 0) == r["tries"][0]["within_limits"]
    if r["level"] == 0:
        assert r["accel_vs_record"]["x"] <= 0.1 * (1 + 1e-9)
    rows = ramp_rows(run.target)
    acc = np.abs(run.target.accel[:, 0])
    assert r["accel_vs_record"]["x"] == pytest.approx(np.max(acc[rows]) / np.max(acc[~rows]))
    # ... and so is the chosen ramp, by an independent check
    checks = independent_ramp_check(model, run.target, q.DEFAULT_LIMITS, home.alpha)
    assert all(c.ok for c in checks), [c.to_dict() for c in checks if not c.ok]
    assert run.table is not None and run.table.feasible
    assert np.count_nonzero(ramp_rows(run.table.target)) > 0


def test_the_scale_searches_are_not_bound_by_the_ramp(model: Model) -> None:
    motion = windowed(9.0)
    home = q.resolve_home(motion, model, q.DEFAULT_LIMITS, None)
    kw = {"time_scale": 1.0, "tol": 1e-2}
    plain = q.max_length_scale(motion, model, q.DEFAULT_LIMITS, home, ramp=False, **kw)
    ramped = q.max_length_scale(motion, model, q.DEFAULT_LIMITS, home, **kw)
    assert plain.value is not None and ramped.value is not None
    # the largest feasible scale of the record is feasible with its ramp too (the bracket of the plain search)
    assert ramped.value >= plain.value / (1 + 1e-2) ** 2
    sim = Similitude(plain.value / (1 + 1e-2), time_scale=1.0)
    # the ramp as the search plans it there (harder brakes when the gentle one travels out of reach)
    at = ramp.checked(lambda k: q.to_platform(motion, sim, home, ramp_level=k), model, q.DEFAULT_LIMITS,
                      mode="plan").target  # fmt: skip
    checks = independent_ramp_check(model, at, q.DEFAULT_LIMITS, home.alpha)
    assert all(c.ok for c in checks)


# --------------------------------------------------------------------------- a ramp that cannot be feasible
P_S, DT = 8.0, 0.01  # the cosine ground motion of tests/quake/test_quake.py, cut at P/4: moving fastest


def cut_cosine(path: Path, amp: float = -0.1) -> Path:
    """A record whose displacement amp (1 - cos(2 pi t / P)) / 2 is cut at t = P/4, where it moves fastest."""
    w = 2 * math.pi / P_S
    t = DT * np.arange(int(round(P_S / 4 / DT)) + 1)
    with open(path, "w", newline="") as fh:
        wr = csv.writer(fh)
        wr.writerow(["t_s", "UP_m/s^2"])
        for ti in t:
            wr.writerow([f"{ti:.2f}", repr(float(amp * w * w / 2 * math.cos(w * ti)))])
    return path


def cut_problem(path: Path, record: Path, ramp_on: bool, length_scale: float = 0.24) -> Path:
    lines = [
        'name = "cut"', "[quake]", f'records = ["{record}"]', 'axes = ["z"]', f"length_scale = {length_scale}",
        "home_alpha_deg = 60.0", "search = false", f"ramp = {'true' if ramp_on else 'false'}",
        "[processing]", "demean = false", 'baseline_order = "off"', "taper_fraction = 0.0",
        'bandpass_hz = "off"', 'displacement_baseline_order = "off"',
        "[limits]", "torque_Nm = 2.0", "speed_degps = 360.0", "alpha_min_deg = 45.0", "alpha_max_deg = 135.0",
        "stroke_m = 0.04", "cone_deg = 30.0",
    ]  # fmt: skip
    path.write_text("\n".join(lines) + "\n")
    return path


def test_a_ramp_that_cannot_be_feasible_is_named_as_the_cause(tmp_path: Path) -> None:
    rec = cut_cosine(tmp_path / "cut.csv")
    off = runs.run_check(quake_problem.read(quake_problem.Options(
        records=[], problem=str(cut_problem(tmp_path / "off.toml", rec, False)))))  # fmt: skip
    assert off.report["feasible"] is True  # the record alone: 12 mm down, within the crank range
    run = runs.run_check(quake_problem.read(quake_problem.Options(
        records=[], problem=str(cut_problem(tmp_path / "on.toml", rec, True)))))  # fmt: skip
    r = run.report
    assert r["feasible"] is False
    v = r["verdict"][0]
    assert v.startswith("the return ramp to rest after the record (t = ")
    # the ramp travels too far: below the crank range, or out of the workspace
    assert ("angle of crank" in v or "out of reach" in v) and "the record itself is within every limit" in v
    assert "(braking harder)" in v  # a kinematic limit: the plans tried stop sooner, not later
    ramp_info = r["ramp"]
    assert ramp_info["within_limits"] is False
    tries = ramp_info["tries"]
    assert len(tries) == ramp.MAX_HARD + 1 and not any(t["within_limits"] for t in tries)
    assert all(b["brake_s"] < a["brake_s"] for a, b in zip(tries, tries[1:], strict=False))
    # independently: the lowest level pose the crank range allows (alpha = 45 deg, MODEL.md section 4) is
    # the record's reach; the record stays above it, every plan of the ramp goes below it
    tg = run.target
    z = tg.positions()[:, 2]
    z_low = H + B * math.sin(math.radians(45.0 * (1 - 1e-3)))
    assert np.min(z[ramp_rows(tg)]) < z_low < np.min(z[~ramp_rows(tg)])
    room = tg.home_pose[2] - z_low
    assert all(t["peaks"]["z"]["disp_m"] > room for t in tries)


def test_a_ramp_that_travels_too_far_is_planned_again_braking_harder(tmp_path: Path, model: Model) -> None:
    rec = cut_cosine(tmp_path / "cut.csv")
    run = runs.run_check(quake_problem.read(quake_problem.Options(
        records=[], problem=str(cut_problem(tmp_path / "on.toml", rec, True, 0.22)))))  # fmt: skip
    r = run.report
    tries = r["ramp"]["tries"]
    # the first plan goes below the crank range (or out of reach); a harder brake stops within it
    assert tries[0]["within_limits"] is False
    assert "angle of crank" in tries[0]["worst"] or "out of reach" in tries[0]["worst"]
    assert tries[-1]["within_limits"] is True and tries[-1]["level"] < 0
    assert r["feasible"] is True and r["ramp"]["within_limits"] is True and r["ramp"]["level"] == tries[-1]["level"]
    tg = run.target
    z_low = H + B * math.sin(math.radians(45.0))
    assert np.min(tg.positions()[ramp_rows(tg), 2]) > z_low  # MODEL.md section 4: the crank range's reach
    checks = independent_ramp_check(model, tg, LIMITS, tg.home_alpha)
    assert all(c.ok for c in checks), [c.to_dict() for c in checks if not c.ok]
    assert run.table is not None and run.table.feasible  # the exported table's ramp is planned the same way


# --------------------------------------------------------------------------- the fit
def test_a_fit_window_ending_in_motion_follows_the_planned_ramp(model: Model) -> None:
    job = quake_problem.read(quake_problem.Options(records=[str(ELC)], axes="x", length_scale="0.1",
                                                   record_window="0,5", no_search=True))  # fmt: skip
    run = runs.run_fit(job)
    tg = run.target
    rows = ramp_rows(tg)
    peak = np.max(np.abs(tg.disp[~rows, 0]))
    assert rows.any() and plain_quintic_peak(tg) > 1.2 * peak  # the window ends in motion
    within_ramp_bounds(tg)
    r = run.report["ramp"]
    assert r["added"] and r["within_limits"] is True and r["table_within_limits"] is True
    # the exported table's ramp rows, evaluated again by the model, are within every limit
    ev = run.table
    sel = ~np.isfinite(run.table_t_record)
    assert sel.any()
    tr = ev.traj
    sub = Trajectory(tr.t[sel], tr.alpha[sel], tr.alpha_dot[sel], tr.alpha_ddot[sel])
    checks = check_limits(model.evaluate(sub), job.limits)
    assert all(c.ok for c in checks), [c.to_dict() for c in checks if not c.ok]
    # and the fitted table ends at home at rest
    np.testing.assert_allclose(tr.alpha[-1], tg.home_alpha, atol=1e-6)
    assert np.max(np.abs(tr.alpha_dot[-1])) < 1e-6


# --------------------------------------------------------------------------- a ramp a specimen does not feel
PUD = [PEER_DOWNLOAD / f"RSN48_LYTLECR_PUD{c}.AT2" for c in ("055", "325", "DWN")]


@pytest.mark.parametrize("processing", [None, RAW_CHAIN], ids=["as PEER processed it", "raw chain"])
def test_the_ramp_of_a_three_component_set_stays_within_a_tenth_of_each_axis_pga(
    model: Model, processing: dict | None
) -> None:
    # issue 21: with the raw chain the old 0.04 s brake of this set reached 69 % and 90 % of the y and z PGA
    motion = q.prepare([read_record(f)[0] for f in PUD], ["x", "y", "z"], processing)
    home = q.resolve_home(motion, model, q.DEFAULT_LIMITS, None)
    tg = q.to_platform(motion, Similitude(0.1), home)
    assert ramp_rows(tg).any()
    within_ramp_bounds(tg, 0.1)
    tight = q.to_platform(motion, Similitude(0.1), home, ramp_accel_fraction=0.02)
    within_ramp_bounds(tight, 0.02)
    info = tight.info["ramp"]
    rows = ramp_rows(tight)
    pga = np.max(np.abs(tight.accel[~rows]), axis=0)
    a_end = np.abs(tight.accel[np.flatnonzero(~rows)[-1]])
    assert info["max_accel_fraction"] == 0.02
    for j, ax in enumerate("xyz"):  # the bound, or the record's last |accel| where larger (the brake starts there)
        assert info["accel_vs_record"][ax] <= max(0.02, a_end[j] / pga[j]) * (1 + 1e-9)
    # on the screen beside the record's peak, per axis
    (line,) = ramp.ramp_lines(info)
    for j, ax in enumerate("xyz"):
        assert f"{ax} {np.max(np.abs(tight.accel[rows, j])):.4g} m/s^2" in line
        assert f"of the record's {np.max(np.abs(tight.accel[~rows, j])):.4g}" in line


def test_the_ramp_bound_is_a_problem_file_key(tmp_path: Path) -> None:
    base = ['name = "r"', "[quake]", f'records = ["{ELC}"]', 'axes = ["x"]', "search = false"]
    f = tmp_path / "p.toml"
    f.write_text("\n".join([*base, "ramp_max_accel_fraction = 0.05"]) + "\n")
    job = quake_problem.read(quake_problem.Options(records=[], problem=str(f)))
    assert job.ramp_accel_fraction == 0.05
    f.write_text("\n".join([*base, "ramp_max_accel_fraction = 1.5"]) + "\n")
    with pytest.raises(InputError, match="ramp_max_accel_fraction"):
        quake_problem.read(quake_problem.Options(records=[], problem=str(f)))
