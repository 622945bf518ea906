"""Identification (``capaman-opt identify``) and excitation motions: truth planted through the package's own
playback, the regressor against the model's torque and finite differences, bad logs, exit codes."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from capaman_opt.cli import main
from capaman_opt.io import export, playback_problem, problem_file
from capaman_opt.io.crank_table import read_crank_table
from capaman_opt.limits import Limits
from capaman_opt.model.dynamics import barycentric_vector
from capaman_opt.model.model import Model
from capaman_opt.model.params import Payload, Robot, composite_body
from capaman_opt.motion import Trajectory
from capaman_opt.playback import identify as idf
from capaman_opt.playback.drives import Friction, PlaybackSettings, plant_parameters
from capaman_opt.playback.excitation import ExcitationSpec, optimise_excitation
from capaman_opt.playback.run import CrankTable, play, played_columns

DEG = math.pi / 180
PAYLOAD = Payload(0.8, (0.01, -0.005, 0.02), ((0.002, 0.0, 0.0), (0.0, 0.0025, 0.0), (0.0, 0.0, 0.003)))
FRICTION = Friction(coulomb_Nm=(0.05, 0.04, 0.06), viscous_Nms=(0.02, 0.03, 0.025))
PLANT = PlaybackSettings(mass_error=0.2, friction=FRICTION, servo_period_s=0.002)
PROBLEM = """
name = "ident"
[payload]
mass_kg = 0.8
com_m = [0.01, -0.005, 0.02]
inertia_kgm2 = [0.002, 0.0025, 0.003]
"""


def fourier(seed: int, duration: float = 5.0, rate: float = 500.0, harmonics: int = 4) -> Trajectory:
    """A Fourier crank motion about 70 deg starting at rest (written here, not taken from excitation.py)."""
    t = np.arange(int(round(duration * rate)) + 1) / rate
    w = 2 * math.pi / duration
    rng = np.random.default_rng(seed)
    q, qd, qdd = (np.zeros((t.size, 3)) for _ in range(3))
    for k in range(3):
        q[:, k] = 70 * DEG
        for m in range(1, harmonics + 1):
            a, b = 6 * DEG * rng.standard_normal(2) / m
            q[:, k] += a * np.sin(w * m * t) + b * (np.cos(w * m * t) - 1)
            qd[:, k] += w * m * (a * np.cos(w * m * t) - b * np.sin(w * m * t))
            qdd[:, k] -= (w * m) ** 2 * (a * np.sin(w * m * t) + b * np.cos(w * m * t))
    return Trajectory(t, q, qd, qdd)


def truth_vector(model: Model, st: PlaybackSettings) -> np.ndarray:
    """The plant's parameters, from the playback's own mass-error rule and composite body."""
    robot, payload = plant_parameters(model.robot, model.payload, st)
    body = composite_body(robot, payload)
    fr = st.friction
    return np.concatenate([barycentric_vector(body.mass, body.com, body.inertia), robot.J, fr.viscous_Nms,
                           fr.coulomb_Nm])  # fmt: skip


def played_log(model: Model, tr: Trajectory, st: PlaybackSettings, path: Path) -> Path:
    """Play the motion's crank table through the package's playback; its played.csv is the log."""
    table = CrankTable(tr.t, tr.alpha, model.torques(tr.alpha, tr.alpha_dot, tr.alpha_ddot), source="fourier")
    res = play(table, model, st)
    assert res.ok, res.message
    export.write_csv(path, played_columns(res))
    return path


@pytest.fixture(scope="module")
def model() -> Model:
    return Model(None, PAYLOAD)


@pytest.fixture(scope="module")
def logs(tmp_path_factory, model) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("logs")
    (d / "p.toml").write_text(PROBLEM)
    return {"fit": played_log(model, fourier(3), PLANT, d / "fit" / "played.csv"),
            "validate": played_log(model, fourier(11, duration=4.0), PLANT, d / "val" / "played.csv"),
            "problem": d / "p.toml"}  # fmt: skip


# ---------------------------------------------------------------------- the regressor
def test_regressor_times_the_preset_parameters_is_the_models_torque() -> None:
    robot = Robot()
    model = Model(robot, compiled=False)
    reg = idf.Regressor(robot)
    tr = fourier(5, duration=1.0, rate=50.0)
    y, tau0 = reg(tr.alpha, tr.alpha_dot, tr.alpha_ddot)
    theta = idf.prior_parameters(robot, None, np.zeros(3), np.zeros(3))
    np.testing.assert_allclose(y @ theta + tau0, model.torques(tr.alpha, tr.alpha_dot, tr.alpha_ddot), rtol=0,
                               atol=1e-12)  # fmt: skip


def test_regressor_columns_equal_the_models_torque_differences() -> None:
    """Independent of the AD: the torque change of the package's Model (moments about the mass centre, composite
    body by parallel axes) when a point mass, a link inertia or friction is added, against Y d theta."""
    robot = Robot(rod_mass_kg=(0.01, 0.02, 0.0))
    base = Model(robot, compiled=False)
    reg = idf.Regressor(robot)
    tr = fourier(7, duration=1.0, rate=40.0)
    y, _ = reg(tr.alpha, tr.alpha_dot, tr.alpha_ddot)
    args = (tr.alpha, tr.alpha_dot, tr.alpha_ddot)
    dm, p = 0.3, np.array([0.02, -0.03, 0.04])
    heavier = Model(robot, Payload(dm, tuple(p)), compiled=False)
    d_theta = np.zeros(idf.N_PARAMS)
    d_theta[:10] = barycentric_vector(dm, p, np.zeros((3, 3)))  # a point mass: m, m p, m (|p|^2 1 - p p^T)
    np.testing.assert_allclose(heavier.torques(*args) - base.torques(*args), y @ d_theta, rtol=0, atol=1e-12)
    dj = 2e-4
    stiffer = Model(replace(robot, crank_inertia_kgm2=tuple(x + dj for x in robot.crank_inertia_kgm2)), compiled=False)
    d_theta = np.zeros(idf.N_PARAMS)
    d_theta[10:13] = dj
    np.testing.assert_allclose(stiffer.torques(*args) - base.torques(*args), y @ d_theta, rtol=0, atol=1e-12)
    # friction columns: MODEL.md section 11's law written out
    np.testing.assert_allclose(y[:, :, 13:16], np.einsum("nk,kj->nkj", tr.alpha_dot, np.eye(3)), atol=1e-15)
    np.testing.assert_allclose(y[:, :, 16:19], np.einsum("nk,kj->nkj", np.tanh(tr.alpha_dot / 0.01), np.eye(3)),
                               atol=1e-15)  # fmt: skip


# ---------------------------------------------------------------------- recovering planted truth
def test_identify_recovers_the_played_plant(logs, model, tmp_path) -> None:
    out = tmp_path / "out"
    code = main(["identify", str(logs["fit"]), "--problem", str(logs["problem"]), "--validate", str(logs["validate"]),
                 "--out", str(out)])  # fmt: skip
    assert code == 0
    rec = json.loads((out / "identification.json").read_text())
    truth = truth_vector(model, PLANT)
    p = rec["parameters"]
    assert abs(p["mass_kg"]["value"] / truth[0] - 1) < 0.01
    for key, sl in (("viscous_Nms", slice(13, 16)), ("coulomb_Nm", slice(16, 19))):
        np.testing.assert_allclose(p["friction"][key]["value"], truth[sl], rtol=0.10)
    np.testing.assert_allclose(p["com_m"]["value"], truth[1:4] / truth[0], atol=1e-3)
    assert rec["condition_number"] < 100
    val = rec["torque_fit"]["validate"]
    assert rec["torque_rms_error_Nm"]["validate"] < 0.02 * val["peak_logged_Nm"]
    assert rec["inputs"]["log_torque_columns"] == "tau_applied{k}_Nm"
    assert rec["unidentifiable"] == []
    assert (out / "torque_fit.png").stat().st_size > 10_000
    # identified.toml is a problem file the package reads: its body and friction are the identified ones
    prob = problem_file.load(out / "identified.toml")
    st, _ = playback_problem.read_settings(prob)
    body = composite_body(prob.robot, prob.payload)
    assert body.mass == pytest.approx(p["mass_kg"]["value"], rel=1e-12)
    np.testing.assert_allclose(prob.robot.J, p["crank_inertia_kgm2"]["value"], rtol=1e-9)
    np.testing.assert_allclose(st.friction.coulomb_Nm, p["friction"]["coulomb_Nm"]["value"], rtol=1e-12)


def test_optimised_excitation_is_well_conditioned_and_identifies(tmp_path) -> None:
    model = Model()
    limits = Limits.resolved(Limits(torque=2.0, speed=360 * DEG, alpha_min=45 * DEG, alpha_max=135 * DEG,
                                    stroke=0.04))  # fmt: skip
    spec = ExcitationSpec(period_s=5.0, harmonics=4, grid_points=40, starts=1, max_iter=15)
    res = optimise_excitation(model, limits, spec, rate_hz=500.0)
    assert res.ok and res.condition_number < 100
    tr = res.evaluation.traj
    # the motion starts at rest (what the NLP's equalities say)
    np.testing.assert_allclose(tr.alpha_dot[0], 0.0, atol=1e-9)
    st = PlaybackSettings(mass_error=-0.1, payload_error_kg=0.5, payload_error_com_m=(0.0, 0.02, 0.01),
                          friction=Friction(coulomb_Nm=0.03, viscous_Nms=0.04), servo_period_s=0.002)  # fmt: skip
    log = idf.read_log(played_log(model, tr, st, tmp_path / "played.csv"))
    reg = idf.Regressor(model.robot)
    ident = idf.identify(idf.smooth(log), reg, idf.prior_parameters(model.robot, None, np.zeros(3), np.zeros(3)),
                         model.robot)  # fmt: skip
    truth = truth_vector(model, st)
    assert abs(ident.mass / truth[0] - 1) < 0.01
    np.testing.assert_allclose(ident.theta[13:19], truth[13:19], rtol=0.10)


def test_consistency_is_enforced_when_the_data_ask_for_negative_friction() -> None:
    """A torque with 'negative Coulomb friction' planted: the unconstrained answer has c_c < 0; the returned one
    is the constrained least squares, friction >= 0, a rigid body."""
    robot = Robot()
    tr = fourier(2, duration=2.0, rate=500.0)
    tau = Model(robot, compiled=False).torques(tr.alpha, tr.alpha_dot, tr.alpha_ddot)
    tau -= 0.03 * np.tanh(tr.alpha_dot / 0.01)
    log = idf.Log(tr.t, tr.alpha, tau, "tau", "synthetic")
    prior = idf.prior_parameters(robot, None, np.zeros(3), np.zeros(3))
    ident = idf.identify(idf.smooth(log, hold=False), idf.Regressor(robot), prior, robot)
    assert ident.consistency["broken_by_unconstrained"]
    assert ident.consistency["solution"].startswith("constrained")
    assert np.all(ident.theta[13:19] >= -1e-9)
    assert idf.consistency_violations(ident.theta, idf.link_point_mass_inertia(robot)) == []
    lam = np.linalg.eigvalsh(idf.pseudo_inertia(ident.theta))
    assert lam[0] >= -1e-12 * lam[-1]  # positive semi-definite up to rounding


# ---------------------------------------------------------------------- bad input, nothing excited
def _write(path: Path, header: str, rows: list[str]) -> Path:
    path.write_text(header + "\n" + "\n".join(rows) + "\n")
    return path


def _rows(n: int = 200) -> list[str]:
    t = np.arange(n) * 0.002
    return [f"{x:.6f},{60 + 5 * np.sin(3 * x):.6f},{62 + 4 * np.sin(2 * x):.6f},{64 + 3 * np.cos(x):.6f},0.6,0.6,0.6"
            for x in t]  # fmt: skip


HEADER = "t_s,alpha1_deg,alpha2_deg,alpha3_deg,tau1_Nm,tau2_Nm,tau3_Nm"


def test_bad_logs_name_file_line_and_column(tmp_path, capsys) -> None:
    missing = _write(tmp_path / "missing.csv", HEADER.replace(",tau3_Nm", ""), [r.rsplit(",", 1)[0] for r in _rows()])
    assert main(["identify", str(missing), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert f"{missing}:1:" in err and "tau3_Nm" in err and "Traceback" not in err
    rows = _rows()
    rows[41] = rows[41].replace(",0.6,0.6,0.6", ",0.6,nan,0.6")
    nan = _write(tmp_path / "nan.csv", HEADER, rows)
    assert main(["identify", str(nan)]) == 2
    err = capsys.readouterr().err
    assert f"{nan}:43:" in err and "tau2_Nm" in err
    rows = _rows()
    rows[10], rows[11] = rows[11], rows[10]
    back = _write(tmp_path / "back.csv", HEADER, rows)
    assert main(["identify", str(back)]) == 2
    err = capsys.readouterr().err
    assert f"{back}:13:" in err and "t_s" in err and "increase" in err
    assert not (tmp_path / "o").exists()


def test_a_log_at_rest_excites_nothing_identifiable(tmp_path, capsys) -> None:
    rows = [f"{i * 0.002:.6f},60,62,64,0.6,0.6,0.6" for i in range(300)]
    still = _write(tmp_path / "still.csv", HEADER, rows)
    assert main(["identify", str(still), "--out", str(tmp_path / "o")]) == 3
    err = capsys.readouterr().err
    assert "excite nothing identifiable" in err and "J_1" in err
    assert not (tmp_path / "o").exists()


def test_optimise_writes_an_excitation_crank_table(tmp_path) -> None:
    prob = tmp_path / "exc.toml"
    prob.write_text('name = "exc"\n[objective]\nkind = "excitation"\n[excitation]\nperiod_s = 2.0\nharmonics = 3\n'
                    "grid_points = 24\nstarts = 1\nmax_iter = 5\n[limits]\nalpha_min_deg = 45\nalpha_max_deg = 135\n"
                    "stroke_m = 0.04\ntorque_Nm = 2.0\n[export]\nrate_hz = 200\n")  # fmt: skip
    assert main(["optimise", str(prob), "--out", str(tmp_path / "o")]) == 0
    table = read_crank_table(tmp_path / "o" / "crank_table.csv")
    assert table.t[-1] == pytest.approx(2.0) and table.tau is not None
    rec = json.loads((tmp_path / "o" / "crank_table.json").read_text())
    assert rec["objective"]["kind"] == "excitation" and rec["within_limits"]
    # the table's angles are the recorded Fourier series
    m = rec["motion"]
    w = 2 * math.pi / m["period_s"] * np.arange(1, 4)
    a, b = np.array(m["a_radps"]), np.array(m["b_radps"])
    q = np.radians(m["q0_deg"]) + np.sin(np.outer(table.t, w)) @ (a / w).T - np.cos(np.outer(table.t, w)) @ (b / w).T
    np.testing.assert_allclose(table.alpha, q, atol=1e-9)
