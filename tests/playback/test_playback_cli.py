"""``capaman-opt playback``: files, keys, columns, exit codes, the shipped problem, earthquake tables."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from capaman_opt import Cubic, Model, Sine
from capaman_opt.cli import main
from capaman_opt.io import export

ROOT = Path(__file__).resolve().parents[2]
DEG = math.pi / 180


@pytest.fixture(scope="module")
def model() -> Model:
    return Model()


def _write_table(path: Path, model: Model, law, duration: float, time_scale: float | None = None) -> Path:
    t = np.linspace(0.0, duration, int(round(duration * 1000)) + 1)
    cols = export.trajectory_columns(model.evaluate(law.sample(t)))
    if time_scale is not None:
        cols["t_record_s"] = np.where(t <= 0.9 * duration, t / time_scale, np.nan)  # a "return ramp" at the end
    export.write_csv(path, cols, blank_nan=("t_record_s",))
    return path


@pytest.fixture(scope="module")
def short_table(tmp_path_factory, model) -> Path:
    law = Cubic(np.radians([[60] * 3, [90] * 3, [60] * 3]), [0.0, 0.25, 0.5])
    return _write_table(tmp_path_factory.mktemp("tables") / "crank_table.csv", model, law, 0.5)


LIMITS = "torque_Nm = 2.0\nalpha_min_deg = 45\nalpha_max_deg = 135"


def _problem(tmp: Path, playback: str, limits: str = LIMITS) -> Path:
    p = tmp / "p.toml"
    p.write_text(f'name = "t"\n\n[limits]\n{limits}\n\n[playback]\n{playback}\n', encoding="utf-8")
    return p


def _read_csv(path: Path) -> tuple[list[str], np.ndarray, list[list[str]]]:
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    data = np.array([[float(v) if v else np.nan for v in r] for r in rows[1:]])
    return rows[0], data, rows[1:]


def test_playback_writes_json_csv_and_plot(tmp_path, short_table) -> None:
    out = tmp_path / "out"
    rc = main(["playback", str(short_table), "--problem", str(_problem(tmp_path, "servo_period_s = 0.001")),
               "--out", str(out)])  # fmt: skip
    assert rc == 0
    assert {p.name for p in out.iterdir()} == {"playback.json", "played.csv", "played_substeps.csv", "playback.png",
                                               ".capaman_result.json"}  # fmt: skip
    r = json.loads((out / "playback.json").read_text())
    for key in ("peak_error_deg", "rms_error_deg", "per_crank", "pose_error", "saturated_s", "feedforward",
                "settings", "versions", "limits", "gains_used", "linear_loop"):  # fmt: skip
        assert key in r, key
    assert r["feedforward"] is True and r["ok"] is True and r["settings"]["servo_period_s"] == 0.001
    assert [p["crank"] for p in r["per_crank"]] == [1, 2, 3]
    assert {"peak", "rms", "t_s"} <= set(r["pose_error"]["position_mm"])
    header, data, _ = _read_csv(out / "played.csv")
    for c in [*export.TRAJECTORY_COLUMNS, "tau_cmd1_Nm", "tau_cmd3_Nm", "err1_deg", "err3_deg", "alpha_ref2_deg"]:
        assert c in header, c
    assert np.all(np.isfinite(data))
    err = data[:, [header.index(f"err{k}_deg") for k in (1, 2, 3)]]
    assert r["peak_error_deg"] == pytest.approx(np.max(np.abs(err)), rel=1e-12)
    # err = reference - played, both in the file
    ref = data[:, [header.index(f"alpha_ref{k}_deg") for k in (1, 2, 3)]]
    played = data[:, [header.index(f"alpha{k}_deg") for k in (1, 2, 3)]]
    np.testing.assert_allclose(err, ref - played, atol=1e-12)


def test_error_bound_and_limits_exit_3_after_writing(tmp_path, short_table, capsys) -> None:
    out = tmp_path / "o1"
    rc = main(["playback", str(short_table), "--problem", str(_problem(tmp_path, "max_error_deg = 1e-6")),
               "--out", str(out)])  # fmt: skip
    assert rc == 3
    assert "max_error_deg" in capsys.readouterr().err
    r = json.loads((out / "playback.json").read_text())
    assert r["ok"] is False and r["status"] == "error_bound_exceeded"
    out2 = tmp_path / "o2"
    # 0.6 N m cannot hold the platform at 60 deg (0.64 N m static): it falls out of the crank range.
    rc = main(["playback", str(short_table), "--problem", str(_problem(tmp_path, "torque_limit_Nm = 0.6")),
               "--out", str(out2)])  # fmt: skip
    assert rc == 3
    r = json.loads((out2 / "playback.json").read_text())
    assert r["saturated_s"] > 0.1 and r["status"] in ("limits_violated", "diverged")


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("bandwith_hz = 10", "did you mean 'bandwidth_hz'"),
        ("servo_period_s = -1", "servo_period_s"),
        ("kp = 100\nki = 100\nkd = 1\nbandwidth_hz = 10", "unused"),
        ("friction = { coulomb = 0.1 }", "friction"),
        ("encoder_counts = 1000.5", "encoder_counts"),
    ],
)
def test_bad_playback_keys_exit_2_with_file_and_line(tmp_path, short_table, capsys, text, needle) -> None:
    p = _problem(tmp_path, text)
    rc = main(["playback", str(short_table), "--problem", str(p), "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err
    assert rc == 2
    assert needle in err and f"{p}:" in err
    assert not (tmp_path / "x").exists()


def test_friction_subtable_and_drive_table_are_read(tmp_path, short_table) -> None:
    p = tmp_path / "f.toml"
    p.write_text('[playback]\nservo_period_s = 0.002\n\n[playback.friction]\ncoulomb_Nm = [0.01, 0.02, 0.03]\n'
                 '\n[drive]\ngear_ratio = 20\nrotor_inertia_kgm2 = 1e-5\n', encoding="utf-8")  # fmt: skip
    out = tmp_path / "o"
    assert main(["playback", str(short_table), "--problem", str(p), "--out", str(out), "--feedforward", "off"]) == 0
    r = json.loads((out / "playback.json").read_text())
    assert r["settings"]["friction"]["coulomb_Nm"] == [0.01, 0.02, 0.03]
    assert r["settings"]["drive"]["reflected_inertia_kgm2"] == pytest.approx([400 * 1e-5] * 3)
    assert r["feedforward"] is False and r["settings"]["servo_period_s"] == 0.002


def test_shipped_problem_plays_the_paper_table(tmp_path) -> None:
    out = tmp_path / "paper"
    assert main(["playback", "--problem", str(ROOT / "problems" / "playback_paper_fig4.toml"), "--out", str(out)]) == 0
    r = json.loads((out / "playback.json").read_text())
    assert r["table"]["rows"] == 1001 and r["peak_error_deg"] < r["max_error_deg"]


def test_a_problem_motion_is_played_when_no_table_is_named(tmp_path) -> None:
    p = tmp_path / "m.toml"
    p.write_text('name = "m"\n[motion]\nlaw = "cubic"\nwaypoints_deg = [[60, 60, 60], [70, 75, 80]]\n'
                 'times_s = [0, 0.3]\n[export]\nrate_hz = 500\n', encoding="utf-8")  # fmt: skip
    out = tmp_path / "o"
    assert main(["playback", "--problem", str(p), "--out", str(out), "--compare-feedforward"]) == 0
    r = json.loads((out / "playback.json").read_text())
    assert r["table"]["rows"] == 151
    assert r["feedforward_comparison"]["feedforward"] is False
    assert r["feedforward_comparison"]["peak_error_deg"] > 5 * r["peak_error_deg"]
    assert (out / "feedforward.png").stat().st_size > 1000


def test_earthquake_table_reports_the_reproduced_acceleration(tmp_path, model) -> None:
    """A vertical shake (all cranks in phase): the played z acceleration is the table's, closely."""
    law = Sine(np.full(3, 60 * DEG), np.full(3, 3 * DEG), np.full(3, 2.0), np.zeros(3), 1.0)
    table = _write_table(tmp_path / "quake.csv", model, law, 1.0, time_scale=0.5)
    out = tmp_path / "q"
    assert main(["playback", str(table), "--out", str(out)]) == 0
    r = json.loads((out / "playback.json").read_text())
    q = r["quake"]
    assert r["table"]["kind"] == "quake" and q["time_scale"] == pytest.approx(0.5)
    assert set(q["axes"]) == {"z"}
    assert q["axes"]["z"]["pga_ratio"] == pytest.approx(1.0, abs=0.03)
    assert q["axes"]["z"]["correlation"] > 0.99
    header, _, rows = _read_csv(out / "played.csv")
    j = header.index("t_record_s")
    assert rows[0][j] != "" and rows[-1][j] == ""  # empty on the return ramp, never NaN


def test_a_table_plays_under_the_limits_recorded_beside_it(tmp_path, model) -> None:
    # optimise's crank_table.json records the problem's [limits]: playback checks those, not the defaults
    law = Cubic(np.radians([[60] * 3, [90] * 3, [60] * 3]), [0.0, 0.25, 0.5])
    table = _write_table(tmp_path / "crank_table.csv", model, law, 0.5)
    (tmp_path / "crank_table.json").write_text(json.dumps({"limits": [], "problem": {"limits": {"torque_Nm": 1.2}}}))
    out = tmp_path / "out"
    main(["playback", str(table), "--out", str(out)])
    r = json.loads((out / "playback.json").read_text())
    torque = {c["limit"] for c in r["limits"]["torque"]["per_crank"]}
    assert torque == {1.2} and r["limits"]["torque"]["limit"] == 1.2
    assert r["limits_from"].endswith("crank_table.json")
    # the keys the record does not give: the package's defaults (the crank range among them)
    assert {c["source"] for c in r["limits"]["crank_range"]["per_crank"]} == {"default"}


def test_a_quake_report_beside_the_table_gives_its_limits_used(tmp_path, model) -> None:
    law = Cubic(np.radians([[60] * 3, [90] * 3, [60] * 3]), [0.0, 0.25, 0.5])
    table = _write_table(tmp_path / "crank_table.csv", model, law, 0.5)
    limits = {"torque": {"peak": 0.7, "limit": 2.0, "per_crank": []}}  # a report's own shape: not a [limits] table
    used = {"source": "problem", "values": {"torque_Nm": 1.1, "stroke_m": 0.05}}
    (tmp_path / "report.json").write_text(json.dumps({"limits": limits, "limits_used": used}))
    out = tmp_path / "out"
    main(["playback", str(table), "--out", str(out)])
    r = json.loads((out / "playback.json").read_text())
    assert {c["limit"] for c in r["limits"]["torque"]["per_crank"]} == {1.1}
    assert {c["limit"] for c in r["limits"]["stroke"]["per_crank"]} == {0.05}
