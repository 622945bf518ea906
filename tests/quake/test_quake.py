"""``quake check``: feasibility verdicts, scale searches, exported crank tables, problems, bad input.

References are independent of the code under test: closed-form level-pose kinematics
(MODEL.md section 4: z_k = h + b sin alpha_k, all three legs equal on the level line),
the analytic double integral of a cosine ground motion, and ``Model`` itself (the model
layer has its own tests) to re-evaluate exported tables.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
from testdata import ROOT

from capaman_opt import Model, Trajectory
from capaman_opt import quake as q
from capaman_opt.cli import main
from capaman_opt.errors import InputError
from capaman_opt.io.records import read_record
from capaman_opt.limits import Limits
from capaman_opt.limits import check as check_limits
from capaman_opt.quake.similitude import Similitude

B, H = 0.080, 0.116  # crank and rod lengths of the preset (MODEL.md section 2)
HOME_DEG = 60.0
Z_HOME = H + B * math.sin(math.radians(HOME_DEG))  # 0.18528 m, MODEL.md section 5
A_G = -0.1  # m: trough of the synthetic ground displacement
PERIOD = 8.0  # s, record time
DT = 0.01
OFF = {
    "demean": False,
    "baseline_order": None,
    "taper_fraction": 0.0,
    "bandpass_hz": None,
    "displacement_baseline_order": None,
}
LIMITS = Limits(
    torque=2.0, speed=math.radians(360.0), alpha_min=math.radians(45.0), alpha_max=math.radians(135.0),
    stroke=0.04, cone=math.radians(30.0),
)  # fmt: skip


def ground_disp(t: np.ndarray, amp: float = A_G) -> np.ndarray:
    """d(t) = amp (1 - cos(2 pi t / P)) / 2: starts at rest, trough ``amp`` at P/2 (m)."""
    return amp * (1.0 - np.cos(2 * math.pi * t / PERIOD)) / 2.0


def ground_accel(t: np.ndarray, amp: float = A_G) -> np.ndarray:
    w = 2 * math.pi / PERIOD
    return amp * w**2 / 2.0 * np.cos(w * t)


def write_record(path: Path, amp: float = A_G) -> Path:
    t = DT * np.arange(int(PERIOD / DT) + 1)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t_s", "UP_m/s^2"])
        for ti, ai in zip(t, ground_accel(t, amp), strict=True):
            w.writerow([f"{ti:.2f}", repr(float(ai))])
    return path


@pytest.fixture(scope="module")
def model() -> Model:
    return Model()


@pytest.fixture(scope="module")
def record(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_record(tmp_path_factory.mktemp("rec") / "cosine_up.csv")


@pytest.fixture(scope="module")
def motion(record: Path) -> q.RecordMotion:
    return q.prepare(read_record(record), ["z"], OFF)


@pytest.fixture(scope="module")
def home(model: Model, motion: q.RecordMotion) -> q.HomeChoice:
    return q.home_from_alpha(model, LIMITS, np.full(3, math.radians(HOME_DEG)), motion.axes, "user")


def level_alpha(z: np.ndarray) -> np.ndarray:
    """Crank angle (rad) of the level pose at height z (all legs equal, low branch)."""
    return np.arcsin((z - H) / B)


def alpha_min_reach() -> float:
    """Lowest z the crank range allows, with the package's 0.1 % tolerance on the bound."""
    return H + B * math.sin(math.radians(45.0 * (1 - 1e-3)))


# --------------------------------------------------------------------------- analytic verdicts
def test_processing_off_integrates_the_record(motion: q.RecordMotion) -> None:
    # double trapezoid integration of the cosine: error ~ |A| (w dt)^2 (w t) / 24, about 2e-6 m here
    assert np.max(np.abs(motion.disp[:, 0] - ground_disp(motion.t))) < 2e-6  # 1e-6 measured


@pytest.mark.parametrize("amp_table, feasible", [(-0.0120, True), (-0.0135, False), (0.0100, True), (0.0115, False)])
def test_vertical_verdict_matches_level_pose_kinematics(
    model: Model, motion: q.RecordMotion, home: q.HomeChoice, amp_table: float, feasible: bool
) -> None:
    # The ground trough A_G maps to amp_table on the table: L = amp_table / A_G (sign flips for up).
    L = abs(amp_table / A_G)
    m = motion if amp_table < 0 else q.RecordMotion(**{**motion.__dict__, "disp": -motion.disp,
                                                       "vel": -motion.vel, "accel": -motion.accel})  # fmt: skip
    tg = q.to_platform(m, Similitude(L), home, ramp=False)
    qc = q.check(tg, model, LIMITS)
    assert qc.feasible is feasible
    if feasible:
        # every crank follows the level-pose formula; the platform stays level
        z = Z_HOME + tg.disp[:, 0]
        for k in range(3):
            np.testing.assert_allclose(qc.alpha[:, k], level_alpha(z), atol=1e-8)
        assert qc.parasitic["phi_deg"]["peak"] < 1e-6 and qc.parasitic["psi_deg"]["peak"] < 1e-6
    elif amp_table < 0:
        # down: the crank range binds, at the analytic least angle, at the trough (record time P/2)
        bad = {v.check.name for v in qc.violations}
        assert bad == {"crank_range"}
        c = qc.violations[0].check
        z_min = Z_HOME + L * A_G
        # 5e-4 deg: the 1e-6 m trapezoid error of the ground displacement, times L, over b cos(alpha)
        assert c.peak == pytest.approx(math.degrees(level_alpha(np.array(z_min))), abs=5e-4)
        assert "goes below 45 deg" in qc.verdict[0]
        rec_t = float(qc.verdict[0].split("(record time ")[1].split(" s)")[0])
        assert rec_t == pytest.approx(PERIOD / 2, abs=0.02)
    else:
        # up: beyond the top of the vertical range (alpha = 90 deg) no pose exists
        assert Z_HOME + amp_table > H + B
        assert "ik" in {v.check.name for v in qc.violations}


def test_max_length_scale_is_the_analytic_crank_range_bound_and_flips(
    model: Model, motion: q.RecordMotion, home: q.HomeChoice
) -> None:
    tol = 1e-3
    res = q.max_length_scale(motion, model, LIMITS, home, tol=tol)
    analytic = (Z_HOME - alpha_min_reach()) / abs(A_G)  # the trough reaches 45 deg (- 0.1 %)
    assert res.value == pytest.approx(analytic, rel=2e-3)
    assert res.infeasible_at is not None and res.infeasible_at / res.value <= 1 + tol + 1e-12
    assert "crank" in res.binding

    def feasible(L: float) -> bool:
        return q.check(q.to_platform(motion, Similitude(L), home), model, LIMITS).feasible

    # the verdict flips exactly where the limit is crossed, within the bisection tolerance
    assert feasible(res.value * (1 - tol))
    assert not feasible(res.value * (1 + tol))


def test_min_time_scale_flips_and_null_when_displacement_alone_fails(
    model: Model, motion: q.RecordMotion, home: q.HomeChoice
) -> None:
    tol = 1e-3
    fast = q.min_time_scale(motion, model, LIMITS, home, length_scale=0.1, tol=tol)
    assert fast.value is not None

    def feasible(T: float) -> bool:
        return q.check(q.to_platform(motion, Similitude(0.1, T), home), model, LIMITS).feasible

    assert feasible(fast.value * (1 + tol))
    assert not feasible(fast.value * (1 - tol))
    # at L = 0.2 the trough (-20 mm) is below the crank range whatever the time scale
    none = q.min_time_scale(motion, model, LIMITS, home, length_scale=0.2, tol=tol)
    assert none.value is None and "length scale" in none.reason


def test_max_length_scale_null_when_accelerations_alone_exceed(
    model: Model, motion: q.RecordMotion, home: q.HomeChoice
) -> None:
    # With time scale sqrt(L) the accelerations are the record's at every L, so a torque
    # bound just above the weight's torque at home (which the record's small acceleration,
    # 0.03 m/s^2, then exceeds) fails at every length scale; a slow time scale passes.
    z = np.zeros((1, 3))
    static = float(np.max(np.abs(model.torques(home.alpha[None, :], z, z))))
    weak = Limits(torque=static + 2e-4, alpha_min=LIMITS.alpha_min, alpha_max=LIMITS.alpha_max)
    res = q.max_length_scale(motion, model, weak, home)
    assert res.value is None
    assert "every length scale" in res.reason and "slower time scale" in res.reason
    slow = q.min_time_scale(motion, model, weak, home, length_scale=1e-4)
    assert slow.value is not None and slow.value > math.sqrt(1e-4)
    # below the weight's torque nothing helps: the reason says so
    none = q.max_length_scale(motion, model, Limits(torque=0.9 * static), home)
    assert none.value is None and "at rest" in none.reason


# --------------------------------------------------------------------------- CLI + exported table
def problem_text(record: str, **extra: str) -> str:
    quake = {
        "records": f'["{record}"]', "axes": '["z"]', "length_scale": "0.1", "home_alpha_deg": str(HOME_DEG),
    }  # fmt: skip
    quake.update(extra)
    lines = ['name = "cosine_up"', "[quake]"] + [f"{k} = {v}" for k, v in quake.items()]
    lines += [
        "[processing]", "demean = false", 'baseline_order = "off"', "taper_fraction = 0.0",
        'bandpass_hz = "off"', 'displacement_baseline_order = "off"',
        "[limits]", "torque_Nm = 2.0", "speed_degps = 360.0", "alpha_min_deg = 45.0", "alpha_max_deg = 135.0",
        "stroke_m = 0.04", "cone_deg = 30.0",
        "[export]", "rate_hz = 200",
    ]  # fmt: skip
    return "\n".join(lines) + "\n"


def read_table(path: Path) -> dict[str, np.ndarray]:
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    header = rows[0]
    data = np.array([[float(x) if x != "" else np.nan for x in r] for r in rows[1:]])
    return {h: data[:, i] for i, h in enumerate(header)}


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory: pytest.TempPathFactory, record: Path) -> tuple[int, Path]:
    d = tmp_path_factory.mktemp("cli")
    p = d / "cosine_up.toml"
    p.write_text(problem_text(str(record)))
    rc = main(["quake", "check", "--problem", str(p), "--out", str(d / "out")])
    return rc, d / "out"


def test_cli_report_contract(cli_run: tuple[int, Path]) -> None:
    rc, out = cli_run
    assert rc == 0
    r = json.loads((out / "report.json").read_text())
    assert r["feasible"] is True and r["verdict"] == []
    for name in ("torque", "speed", "crank_range", "stroke", "cone", "dk_margin", "ik"):
        e = r["limits"][name]
        for key in ("peak", "limit", "margin", "t_s", "crank"):
            assert key in e, (name, key)
    assert r["limits"]["torque"]["crank"] in (1, 2, 3)
    analytic = (Z_HOME - alpha_min_reach()) / abs(A_G)
    assert r["max_length_scale"] == pytest.approx(analytic, rel=2e-3)
    assert r["min_time_scale"] > 0
    assert set(r["parasitic_rotation"]) == {"theta_deg", "phi_deg", "psi_deg", "angle_deg"}
    assert {"peak", "rms"} <= set(r["parasitic_rotation"]["theta_deg"])
    # a vertical motion turns the platform about z only: the rotation from home is theta's
    assert r["parasitic_rotation"]["angle_deg"]["peak"] == pytest.approx(r["parasitic_rotation"]["theta_deg"]["peak"])
    assert r["approach"]["windows"] == [] and len(r["torque_rms"]["record_Nm"]) == 3
    assert r["processing"]["settings"]["bandpass_hz"] is None
    assert r["similitude"]["time_scale"] == pytest.approx(math.sqrt(0.1))
    assert r["home"]["alpha_deg"] == pytest.approx([HOME_DEG] * 3)
    for f in ("tracking.png", "torque_speed.png", "parasitic_rotation.png", "crank_table.csv"):
        assert (out / f).stat().st_size > 0


def test_exported_table_respects_its_limits_and_reproduces_the_target(cli_run: tuple[int, Path], model: Model) -> None:
    rc, out = cli_run
    r = json.loads((out / "report.json").read_text())
    cols = read_table(out / "crank_table.csv")
    t = cols["t_s"]
    assert np.allclose(np.diff(t), 1 / 200.0)  # [export] rate_hz
    deg = np.radians
    tr = Trajectory(
        t,
        np.column_stack([deg(cols[f"alpha{k}_deg"]) for k in (1, 2, 3)]),
        np.column_stack([deg(cols[f"alphadot{k}_degps"]) for k in (1, 2, 3)]),
        np.column_stack([deg(cols[f"alphaddot{k}_degps2"]) for k in (1, 2, 3)]),
    )
    ev = model.evaluate(tr)
    claimed = Limits.from_file_dict(r["limits_used"]["values"])
    assert all(c.ok for c in check_limits(ev, claimed))
    for k in (1, 2, 3):
        np.testing.assert_allclose(ev.tau[:, k - 1], cols[f"tau{k}_Nm"], atol=1e-9)
    # DK of the exported angles = the target: home + L d(t_record) on z, x = y = 0
    dk = model.direct(tr.alpha)["pose"]
    rec = np.isfinite(cols["t_record_s"])
    T = r["similitude"]["time_scale"]
    np.testing.assert_allclose(cols["t_record_s"][rec], t[rec] / T, rtol=0, atol=1e-9)
    z_target = Z_HOME + 0.1 * ground_disp(cols["t_record_s"][rec])
    # 1e-6 m: trapezoid integration (1e-7 m here) and the anti-aliased resampling to 200 Hz (its end transient)
    np.testing.assert_allclose(dk[rec, 2], z_target, atol=1e-6)
    np.testing.assert_allclose(dk[:, :2], 0.0, atol=1e-9)
    np.testing.assert_allclose(dk[:, 2], cols["z_m"], atol=1e-12)
    # the return ramp (the cosine ends with a non-zero acceleration) has no record time, ends at home at rest
    assert (~rec).any() and not rec[-1] and rec[0]
    assert np.all(np.flatnonzero(~rec) > np.flatnonzero(rec).max())
    assert dk[-1, 2] == pytest.approx(Z_HOME, abs=1e-9)
    assert np.abs(tr.alpha_dot[-1]).max() < 1e-9


def test_exported_table_equals_the_target_to_1e_9(model: Model, motion: q.RecordMotion, home: q.HomeChoice) -> None:
    tg = q.to_platform(motion, Similitude(0.1), home, rate_hz=200.0)
    qc = q.check(tg, model, LIMITS)
    assert qc.feasible
    dk = model.direct(qc.trajectory().alpha)["pose"]
    assert np.max(np.abs(dk[:, :3] - tg.positions())) < 1e-9


def test_infeasible_cli_exit_3_no_table_and_verdict_in_record_time(tmp_path: Path, record: Path) -> None:
    p = tmp_path / "p.toml"
    p.write_text(problem_text(str(record), length_scale="0.2", search="false"))
    rc = main(["quake", "check", "--problem", str(p), "--out", str(tmp_path / "o")])
    assert rc == 3
    r = json.loads((tmp_path / "o" / "report.json").read_text())
    assert r["feasible"] is False and r["crank_table"] is None
    assert not (tmp_path / "o" / "crank_table.csv").exists()
    v = r["verdict"][0]
    assert v.startswith("angle of crank") and "from t = " in v and "(record time " in v
    T = math.sqrt(0.2)
    a, b = r["violations"][0]["intervals_s"][0]
    ra, rb = r["violations"][0]["intervals_record_s"][0]
    assert ra == pytest.approx(a / T) and rb == pytest.approx(b / T)
    assert ra < PERIOD / 2 < rb  # the trough is inside the violation interval


# --------------------------------------------------------------------------- problems
@pytest.mark.parametrize("name", ["horizontal", "vertical", "combined"])
def test_problem_files_run(tmp_path: Path, name: str) -> None:
    path = ROOT / "problems" / f"quake_elcentro_{name}.toml"
    rc = main(["quake", "check", "--problem", str(path), "--out", str(tmp_path), "--no-search"])
    assert rc == 0
    r = json.loads((tmp_path / "report.json").read_text())
    assert r["feasible"] is True
    assert (tmp_path / "crank_table.csv").is_file()
    axes = {"horizontal": ["x"], "vertical": ["z"], "combined": ["x", "y", "z"]}[name]
    assert list(r["axes"]) == axes
    alpha = r["home"]["alpha_deg"][0]
    assert 45.0 < alpha < 90.0  # below the alpha = 90 deg singularity
    if name == "vertical":
        assert 55.0 < alpha < 66.0  # centres the vertical range of a 45..135 deg crank (MODEL.md section 6)


def test_fast_problem_is_infeasible_by_torque(tmp_path: Path) -> None:
    path = ROOT / "problems" / "quake_elcentro_horizontal_fast.toml"
    rc = main(["quake", "check", "--problem", str(path), "--out", str(tmp_path), "--no-search"])
    assert rc == 3
    r = json.loads((tmp_path / "report.json").read_text())
    assert r["verdict"][0].startswith("torque of crank")
    assert r["similitude"]["time_scale"] == 0.2 and r["processing"]["record_window_s"][1] == pytest.approx(10.0)
    assert not (tmp_path / "crank_table.csv").exists()


def test_problem_beyond_its_length_scale_is_infeasible(tmp_path: Path) -> None:
    path = ROOT / "problems" / "quake_elcentro_horizontal.toml"
    rc = main(["quake", "check", "--problem", str(path), "--out", str(tmp_path), "--no-search", "--length-scale", "1"])
    assert rc == 3
    r = json.loads((tmp_path / "report.json").read_text())
    assert r["feasible"] is False and r["verdict"]


# --------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    "extra, words",
    [
        (["--axes", "w"], "unknown axis"),
        (["--axes", "x,y"], "2 axes given but the records have 1"),
        (["--length-scale", "-1"], "--length-scale"),
        (["--length-scale", "abc"], "--length-scale"),
        (["--length-scale", "0"], "--length-scale"),
        (["--time-scale", "nan"], "--time-scale"),
        (["--home-alpha-deg", "30"], "home_alpha_deg"),
        (["--record-window", "5,1"], "record_window_s"),
    ],
)
def test_bad_input_exits_2_with_one_line(
    tmp_path: Path, record: Path, capsys: pytest.CaptureFixture, extra: list[str], words: str
) -> None:
    rc = main(["quake", "check", str(record), "--out", str(tmp_path / "o"), "--no-search", *extra])
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and words in err, err
    assert not (tmp_path / "o").exists()


def test_missing_record_file_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    rc = main(["quake", "check", str(tmp_path / "nope.AT2"), "--out", str(tmp_path / "o")])
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "nope.AT2" in err


def test_unknown_quake_key_names_file_and_line(tmp_path: Path, record: Path, capsys: pytest.CaptureFixture) -> None:
    p = tmp_path / "p.toml"
    p.write_text(problem_text(str(record), lenght_scale="0.1"))
    assert main(["quake", "check", "--problem", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert f"{p}:" in err and "lenght_scale" in err and "length_scale" in err


def test_axes_mapping() -> None:
    assert q.default_axes(["UP"]) == ["z"]
    assert q.default_axes(["UP_m/s^2"]) == ["z"] and q.default_axes(["DWN [g]"]) == ["z"]
    assert q.default_axes(["180"]) == ["x"]
    assert q.default_axes(["180 Deg", "90 Deg", "Up"]) == ["x", "y", "z"]
    # every vertical name of a PEER NGA-West2 download (RSN40's header names its -UP file VRT)
    for v in ("UP", "-UP", "DWN", "DOWN", "V", "-V", "VRT"):
        assert q.default_axes(["33", "303", v]) == ["x", "y", "z"], v
    assert q.parse_axes("x,-,z", 3) == ["x", None, "z"]
    with pytest.raises(InputError, match="each axis"):
        q.parse_axes("x,x", 2)
    with pytest.raises(InputError, match="cannot map"):
        q.default_axes(["1", "2", "3"])


# --------------------------------------------------------------------------- fit CLI
def test_fit_cli_exports_a_table_within_its_limits(tmp_path: Path, record: Path, model: Model) -> None:
    # A short, feasible target (L = 0.01: 0.8 s of table time): the fit must track it closely.
    p = tmp_path / "p.toml"
    p.write_text(problem_text(str(record), length_scale="0.01", search="false"))
    rc = main(["quake", "fit", "--problem", str(p), "--out", str(tmp_path / "o")])
    assert rc == 0
    r = json.loads((tmp_path / "o" / "report.json").read_text())
    assert r["status"] == "optimal" and r["within_limits"] is True
    fz = r["fidelity"]["z"]
    assert fz["pga_ratio"] == pytest.approx(1.0, abs=0.1) and fz["correlation"] > 0.95
    for f in ("tracking.png", "torque_speed.png", "spectra.png", "parasitic_rotation.png"):
        assert (tmp_path / "o" / f).stat().st_size > 0
    cols = read_table(tmp_path / "o" / "crank_table.csv")
    assert np.allclose(np.diff(cols["t_s"]), 1 / 200.0)
    tr = Trajectory(
        cols["t_s"],
        np.column_stack([np.radians(cols[f"alpha{k}_deg"]) for k in (1, 2, 3)]),
        np.column_stack([np.radians(cols[f"alphadot{k}_degps"]) for k in (1, 2, 3)]),
        np.column_stack([np.radians(cols[f"alphaddot{k}_degps2"]) for k in (1, 2, 3)]),
    )
    ev = model.evaluate(tr)
    assert all(c.ok for c in check_limits(ev, Limits.from_file_dict(r["limits_used"]["values"])))
    np.testing.assert_allclose(ev.tau[:, 0], cols["tau1_Nm"], atol=1e-9)
    rec = np.isfinite(cols["t_record_s"])
    np.testing.assert_allclose(cols["t_record_s"][rec], cols["t_s"][rec] / 0.1, atol=1e-9)


def test_down_component_is_flipped_to_positive_up() -> None:
    from capaman_opt.ground_motion.record import Record

    t = DT * np.arange(801)
    a = ground_accel(t)
    up = q.prepare([Record(a, DT, "synthetic", "UP", "m/s^2", "", ())], None, OFF)
    down = q.prepare([Record(a, DT, "synthetic", "DWN", "m/s^2", "", ())], None, OFF)
    assert up.axes == down.axes == ("z",)
    np.testing.assert_allclose(down.disp, -up.disp)
    assert down.components[0]["sign"] == -1.0
