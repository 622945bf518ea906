"""``capaman-opt playback TABLE --compensate N`` and ``--measured RUN.csv`` on El Centro UP (issue 22, part 3).

The done-when case: the shipped vertical problem's quake check table of the whole record (at the
problem's own scales, ``--no-search``), played at a 4 ms servo on a plant 20 % heavier than the
table's model, compensated three times and played again. The other tests use the table of the
record's strong-motion window (record time 0-6 s: its PGA is at 2.3 s), on the same drives.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
from testdata import PROBLEMS

from capaman_opt.cli import main

PROBLEM = PROBLEMS / "quake_elcentro_vertical.toml"
PLAY = ["--problem", str(PROBLEM), "--servo-period", "0.004", "--mass-error", "0.2"]


def _csv(path: Path) -> tuple[list[str], np.ndarray]:
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], np.array([[float(v) if v else np.nan for v in r] for r in rows[1:]])


def _check(tmp_path_factory, *window: str) -> Path:
    out = tmp_path_factory.mktemp("elcentro") / "check"
    assert main(["quake", "check", "--problem", str(PROBLEM), "--no-search", *window, "--out", str(out)]) == 0
    return out / "crank_table.csv"


def _compensate(table: Path, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("elcentro") / "comp"
    assert main(["playback", str(table), *PLAY, "--compensate", "3", "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def table(tmp_path_factory) -> Path:
    return _check(tmp_path_factory, "--record-window", "0,6")


@pytest.fixture(scope="module")
def compensated(table, tmp_path_factory) -> Path:
    return _compensate(table, tmp_path_factory)


@pytest.fixture(scope="module")
def full_table(tmp_path_factory) -> Path:
    return _check(tmp_path_factory)


@pytest.fixture(scope="module")
def full_compensated(full_table, tmp_path_factory) -> Path:
    return _compensate(full_table, tmp_path_factory)


@pytest.mark.parametrize("which", ["full_compensated", "compensated"])
def test_three_iterations_meet_the_shake_table_criteria(which, request) -> None:
    r = json.loads((request.getfixturevalue(which) / "playback.json").read_text())
    its = r["compensation"]["iterations"]
    assert [e["iteration"] for e in its] == [0, 1, 2, 3]
    for e in its:
        assert {"pga_ratio", "correlation", "rms_error_rel", "sa_within_10pct"} <= set(e)
    # the miss to correct: the heavier plant overshoots the peak, and the spectrum misses ordinates
    assert its[0]["pga_ratio"] > 1.08 and its[0]["sa_within_10pct"] < 0.9
    # the uncompensated entry is the playback's own quake figures
    assert its[0]["pga_ratio"] == r["quake"]["axes"]["z"]["pga_ratio"]
    last = its[-1]
    assert abs(last["pga_ratio"] - 1.0) <= 0.05
    assert last["sa_within_10pct"] >= 0.9
    assert last["correlation"] > its[0]["correlation"] and last["rms_error_rel"] < its[0]["rms_error_rel"]
    assert r["compensation"]["within_limits"] is True


def test_the_compensated_table_is_a_crank_table_within_the_limits(compensated, table) -> None:
    h0, d0 = _csv(table)
    h1, d1 = _csv(compensated / "compensated_table.csv")
    assert h1 == h0  # exactly the crank-table columns, in order
    c0, c1 = dict(zip(h0, d0.T, strict=True)), dict(zip(h1, d1.T, strict=True))
    np.testing.assert_array_equal(c1["t_s"], c0["t_s"])
    np.testing.assert_array_equal(c1["zddot_mps2"], c0["zddot_mps2"])  # the target is kept
    np.testing.assert_array_equal(np.isnan(c1["t_record_s"]), np.isnan(c0["t_record_s"]))
    moved = np.max(np.abs(c1["alpha1_deg"] - c0["alpha1_deg"]))
    assert 1e-4 < moved < 0.1  # the drive moved, by a fraction of the tracking error's size
    # the problem's limits, read from the table's own columns (its torque column is the feed-forward)
    for k in (1, 2, 3):
        assert np.max(np.abs(c1[f"tau{k}_Nm"])) <= 2.0
        assert np.max(np.abs(c1[f"alphadot{k}_degps"])) <= 360.0
        assert 45.0 <= np.min(c1[f"alpha{k}_deg"]) and np.max(c1[f"alpha{k}_deg"]) <= 135.0
        assert np.max(np.abs(c1[f"s{k}_m"])) <= 0.04
    # the torque column is the model's inverse dynamics of the angles: its change follows the angles'
    dtau = c1["tau1_Nm"] - c0["tau1_Nm"]
    assert np.max(np.abs(dtau)) > 1e-3


def test_playing_the_compensated_table_again_gives_the_same_figures(full_compensated, tmp_path) -> None:
    compensated = full_compensated
    out = tmp_path / "again"
    assert main(["playback", str(compensated / "compensated_table.csv"), *PLAY, "--out", str(out)]) == 0
    again = json.loads((out / "playback.json").read_text())["quake"]["axes"]["z"]
    last = json.loads((compensated / "playback.json").read_text())["compensation"]["iterations"][-1]["axes"]["z"]
    for key in ("pga_ratio", "correlation", "rms_error_rel", "sa_within_10pct"):
        assert again[key] == pytest.approx(last[key], rel=1e-9, abs=1e-12), key


def test_the_played_acceleration_is_the_substeps(compensated) -> None:
    """played_substeps.csv: k rows a tick, its first of each tick the tick's own; between them the crank
    velocity is the integral of the acceleration (RK4's substeps, an independent check: the trapezoid)."""
    r = json.loads((compensated / "playback.json").read_text())
    k = r["stats"]["substeps"]
    assert k == 4 and r["quake"]["dt_s"] == pytest.approx(0.001)
    hs, ds = _csv(compensated / "played_substeps.csv")
    hp, dp = _csv(compensated / "played.csv")
    s, p = dict(zip(hs, ds.T, strict=True)), dict(zip(hp, dp.T, strict=True))
    assert ds.shape[0] == k * dp.shape[0]
    np.testing.assert_allclose(s["t_s"][::k], p["t_s"], atol=1e-12)
    np.testing.assert_allclose(s["zddot_mps2"][::k], p["zddot_mps2"], rtol=1e-9, atol=1e-9)
    h = np.diff(s["t_s"])
    trap = 0.5 * (s["alphaddot1_degps2"][1:] + s["alphaddot1_degps2"][:-1]) * h
    inside = np.arange(h.size) % k != k - 1  # the torque steps at each tick: compare within ticks
    dv = np.diff(s["alphadot1_degps"])
    scale = np.max(np.abs(dv[inside]))
    assert np.max(np.abs(dv[inside] - trap[inside])) < 0.02 * scale
    # the substeps see what the ticks miss: the accelerations between ticks are not the ticks' values
    assert np.max(np.abs(np.diff(s["zddot_mps2"])[inside])) > 1e-3


def test_settling_past_the_table_end(compensated) -> None:
    st = json.loads((compensated / "playback.json").read_text())
    rho, s = st["linear_loop"]["spectral_radius"], st["settling"]
    n = math.ceil(math.log(0.01) / math.log(rho))  # the stated rule: the slowest mode down to 1 %
    assert s["ticks"] == n and s["time_s"] == pytest.approx(n * 0.004)
    assert s["ticks_played"] == n
    assert s["error_at_settling_end_deg"] <= max(s["error_at_table_end_deg"], 1e-6)


def test_a_measured_run_gives_the_model_plays_correction(table, compensated) -> None:
    """The model's own play written as a run (played.csv: t_s, alpha{k}_deg at the ticks; the compensating run
    wrote the table's uncompensated play) corrects the table as one iteration on the model does."""
    from capaman_opt.io import playback_problem, problem_file
    from capaman_opt.io.crank_table import read_crank_table
    from capaman_opt.model.model import Model
    from capaman_opt.playback.compensate import compensate, correct_measured
    from capaman_opt.playback.drives import PlaybackSettings

    problem = problem_file.load(PROBLEM)
    limits, _ = playback_problem.limits_for(problem, None)
    model = Model(problem.robot, problem.payload, problem.load)
    st = PlaybackSettings(servo_period_s=0.004, mass_error=0.2)
    tab = read_crank_table(table)
    one = compensate(tab, model, st, limits, 1)
    meas = correct_measured(tab, read_crank_table(compensated / "played.csv"), model, st, limits)
    assert list(meas.columns) == list(one.columns)
    # played.csv holds the angles in degrees: read back they differ from the model's radians by an ulp
    # (1e-14 deg). The angles and torques agree to that; the acceleration column, the spline's second
    # derivative over 1 ms rows, magnifies it by about 6 / dt^2 = 6e6, to 1e-7 deg/s^2.
    for name, col in one.columns.items():
        tol = 1e-6 if "ddot" in name else 1e-9
        np.testing.assert_allclose(meas.columns[name], col, rtol=0, atol=tol, equal_nan=True, err_msg=name)
    np.testing.assert_allclose(meas.columns["alpha1_deg"], one.columns["alpha1_deg"], rtol=0, atol=1e-11)
    assert [e["iteration"] for e in meas.iterations] == [0, 1]
    assert meas.iterations[0]["source"].startswith("measured run")
    assert meas.iterations[1]["pga_ratio"] == pytest.approx(one.iterations[1]["pga_ratio"], rel=1e-6)


def test_the_measured_option_writes_the_corrected_table(table, compensated, tmp_path) -> None:
    out = tmp_path / "meas"
    run = compensated / "played.csv"
    assert main(["playback", str(table), *PLAY, "--measured", str(run), "--out", str(out)]) == 0
    r = json.loads((out / "playback.json").read_text())["compensation"]
    assert r["measured"] == str(run) and r["within_limits"] is True
    h, _ = _csv(out / "compensated_table.csv")
    assert h == _csv(table)[0]


@pytest.mark.parametrize(
    ("body", "needle"),
    [
        ("t_s,alpha1_deg,alpha2_deg\n0,60,60\n0.1,60,60\n0.2,60,60\n0.3,60,60\n", "missing column(s) alpha3_deg"),
        ("t_s,alpha1_deg,alpha2_deg,alpha3_deg\n0,60,60,60\n0.1,60,60,60\n0.2,60,60,60\n0.3,60,60,60\n",
         "the measured run covers t_s = 0 .. 0.3 s"),
        ("t_s,alpha1_deg,alpha2_deg,alpha3_deg\n0,60,60,60\n0.1,60,x,60\n", "expected numbers in column alpha2_deg"),
    ],
)
def test_bad_measured_runs_exit_2_naming_the_file(table, tmp_path, capsys, body, needle) -> None:
    run = tmp_path / "run.csv"
    run.write_text(body, encoding="utf-8")
    assert main(["playback", str(table), *PLAY, "--measured", str(run), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert needle in err and "run.csv" in err


def test_bad_compensation_options_exit_2(table, tmp_path, capsys) -> None:
    out = ["--out", str(tmp_path / "o")]
    assert main(["playback", str(table), *PLAY, "--compensate", "0", *out]) == 2
    assert "--compensate" in capsys.readouterr().err
    assert main(["playback", str(table), *PLAY, "--compensate", "1", "--measured", str(table), *out]) == 2
    assert "not both" in capsys.readouterr().err
    crank = tmp_path / "crank.csv"  # a table without a record time is not an earthquake table
    crank.write_text("t_s,alpha1_deg,alpha2_deg,alpha3_deg\n" + "".join(f"{i / 10},60,60,60\n" for i in range(6)),
                     encoding="utf-8")  # fmt: skip
    assert main(["playback", str(crank), "--compensate", "1", *out]) == 2
    assert "earthquake tables" in capsys.readouterr().err


def test_a_compensated_table_over_a_limit_is_not_written_and_exits_3(table, tmp_path, capsys) -> None:
    """At a torque limit just above the table's own peak (0.857 N m) the heavier plant saturates, and the drive
    table that asks it for the target's accelerations needs more torque than the limit."""
    p = tmp_path / "tight.toml"
    p.write_text('name = "tight"\n\n[limits]\ntorque_Nm = 0.86\n', encoding="utf-8")
    out = tmp_path / "o"
    rc = main(["playback", str(table), "--problem", str(p), "--servo-period", "0.004", "--mass-error", "0.2",
               "--compensate", "1", "--out", str(out)])  # fmt: skip
    assert rc == 3
    assert "the compensated table breaks its limits (torque of crank" in capsys.readouterr().err
    assert not (out / "compensated_table.csv").exists()
    r = json.loads((out / "playback.json").read_text())["compensation"]
    assert r["within_limits"] is False and r["limits"]["torque"]["ok"] is False
    assert r["limits"]["torque"]["peak"] > 0.86


@pytest.mark.parametrize("f_hz", [20.0, 45.0])
def test_the_loops_response_is_the_nonlinear_plays(f_hz) -> None:
    """linear.reference_response (the inverse's model) against the nonlinear closed loop: a 0.02 deg sine about
    a pose, played at 4 ms on the 20 % heavier plant, its steady response fitted at the ticks. The nonlinear
    terms are of the relative order of the amplitude (3.5e-4 rad); near the loop's resonance (45 Hz) the gain
    is about 2.8."""
    from capaman_opt import Model, Sine
    from capaman_opt.model.forward import forward_dynamics
    from capaman_opt.playback.drives import PlaybackSettings
    from capaman_opt.playback.linear import plant_matrices, reference_response
    from capaman_opt.playback.run import CrankTable, plant_of, play

    model, st = Model(), PlaybackSettings(servo_period_s=0.004, mass_error=0.2)
    a0, amp, w = np.radians(np.full(3, 58.6)), math.radians(0.02), 2 * math.pi * f_hz
    tr = Sine(a0, np.full(3, amp), np.full(3, f_hz), np.zeros(3), 1.0).sample(np.linspace(0.0, 1.0, 1001))
    res = play(CrankTable(tr.t, tr.alpha, model.torques(tr.alpha, tr.alpha_dot, tr.alpha_ddot)), model, st)
    on = res.t > 0.5  # the start's transient has decayed (spectral radius 0.91 a tick: 1e-10 after 0.5 s)
    basis = np.column_stack([np.sin(w * res.t[on]), np.cos(w * res.t[on]), np.ones(int(on.sum()))])
    a, b, _ = np.linalg.lstsq(basis, res.record.alpha[on, 0] - a0[0], rcond=None)[0]
    played = (b - 1j * a) / (-1j * amp)  # complex amplitudes: sin(wt) = Re(-i e^(iwt))
    g = reference_response(plant_of(model, st)[1], a0, res.gains, 0.004, np.array([f_hz]),
                           plant_matrices(forward_dynamics(model), a0))  # fmt: skip
    linear = (g[0] @ np.ones(3))[0]  # the cranks move together
    assert abs(linear) > 1.05
    assert abs(played - linear) < 1e-4 * abs(linear)


def test_spline_derivatives_are_scipys_at_the_knots() -> None:
    """What the feed-forward sees of a correction at the ticks: SciPy's cubic spline through samples of
    e^(iwt), its derivatives at an interior knot, against linear.spline_derivatives."""
    from scipy.interpolate import CubicSpline

    from capaman_opt.playback.linear import spline_derivatives

    period, f = 0.004, np.array([5.0, 50.0, 100.0])
    t = period * np.arange(400)
    d1, d2 = spline_derivatives(f, period)
    for k, fk in enumerate(f):
        s = CubicSpline(t, np.exp(2j * math.pi * fk * t))
        j = 200  # far from the ends: the not-a-knot conditions' effect has died out
        z = np.exp(2j * math.pi * fk * t[j])
        assert s(t[j], 1) / z == pytest.approx(d1[k], rel=1e-9)
        assert s(t[j], 2) / z == pytest.approx(d2[k], rel=1e-9)
    w = 2 * math.pi * f[0]
    assert d2[0] == pytest.approx(-(w**2), rel=2e-3)  # at low frequency, the derivative itself
