"""``capaman-opt simulate``: files, columns, values and bad-input behaviour."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
from testdata import ROOT

from capaman_opt import Model, Trajectory
from capaman_opt.cli import main

CONTRACT = (
    ["t_s"]
    + [f"alpha{k}_deg" for k in (1, 2, 3)]
    + [f"alphadot{k}_degps" for k in (1, 2, 3)]
    + [f"alphaddot{k}_degps2" for k in (1, 2, 3)]
    + [f"tau{k}_Nm" for k in (1, 2, 3)]
    + [f"tauP{k}_Nm" for k in (1, 2, 3)]
    + [f"tauM{k}_Nm" for k in (1, 2, 3)]
    + ["x_m", "y_m", "z_m", "theta_deg", "phi_deg", "psi_deg"]
    + [f"s{k}_m" for k in (1, 2, 3)]
)


def _read(path: Path) -> dict[str, np.ndarray]:
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    header, data = rows[0], np.array(rows[1:], dtype=float)
    return {h: data[:, i] for i, h in enumerate(header)}


@pytest.fixture(scope="module")
def default_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    cwd = tmp_path_factory.mktemp("run")
    import os

    old = os.getcwd()
    os.chdir(cwd)
    try:
        assert main(["simulate"]) == 0
    finally:
        os.chdir(old)
    return cwd / "results" / "paper_fig4"


def test_default_run_writes_the_three_files(default_run: Path) -> None:
    names = sorted(p.name for p in default_run.iterdir())
    assert names == [".capaman_result.json", "fig4.png", "summary.json", "trajectory.csv"]  # the manifest, hidden
    assert (default_run / "fig4.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_csv_columns_and_values(default_run: Path) -> None:
    with open(default_run / "trajectory.csv") as fh:
        header = fh.readline().strip().split(",")
        first = fh.readline().strip().split(",")
    assert header[: len(CONTRACT)] == CONTRACT
    # full precision: at least 12 significant digits
    assert all(len(v.replace("-", "").replace(".", "").lstrip("0")) >= 12 for v in first[10:13])
    c = _read(default_run / "trajectory.csv")
    assert len(c["t_s"]) == 1001 and c["t_s"][-1] == pytest.approx(1.0)
    # MODEL.md section 8 at t = 0, 0.125, 0.25, 0.5 s
    for t, tau, tp, tm, z in [(0, 0.8116, 0.4537, 0.3579, 185.28), (125, 0.5176, 0.2865, 0.2311, 190.87),
                              (250, 0.0, 0.0, 0.0, 196.0), (500, -0.8116, -0.4537, -0.3579, 185.28)]:  # fmt: skip
        for k in (1, 2, 3):
            assert c[f"tau{k}_Nm"][t] == pytest.approx(tau, abs=5e-5)
            assert c[f"tauP{k}_Nm"][t] == pytest.approx(tp, abs=5e-5)
            assert c[f"tauM{k}_Nm"][t] == pytest.approx(tm, abs=5e-5)
        assert c["z_m"][t] * 1e3 == pytest.approx(z, abs=5e-3)


def test_exported_table_reevaluates_to_its_own_torques(default_run: Path) -> None:
    c = _read(default_run / "trajectory.csv")
    deg = math.pi / 180
    a = np.column_stack([c[f"alpha{k}_deg"] for k in (1, 2, 3)]) * deg
    ad = np.column_stack([c[f"alphadot{k}_degps"] for k in (1, 2, 3)]) * deg
    add = np.column_stack([c[f"alphaddot{k}_degps2"] for k in (1, 2, 3)]) * deg
    ev = Model().evaluate(Trajectory(c["t_s"], a, ad, add))
    tau = np.column_stack([c[f"tau{k}_Nm"] for k in (1, 2, 3)])
    np.testing.assert_allclose(ev.tau, tau, atol=1e-12)


def test_summary(default_run: Path) -> None:
    s = json.loads((default_run / "summary.json").read_text())
    assert s["problem"]["name"] == "paper_fig4"
    assert s["peaks"]["tau1_Nm"]["peak_abs"] == pytest.approx(0.8116, abs=5e-5)
    names = set(s["limits"])  # the one limits shape: per limit name, the worst crank's entry (+ per_crank)
    # what [limits] does not set is checked at the package's default: torque, speed, cone, ...
    assert names == {"torque", "speed", "crank_range", "stroke", "cone", "dk_margin", "cond"}
    sources = {name: lim["source"] for name, lim in s["limits"].items()}
    assert sources == {"torque": "default", "speed": "default", "crank_range": "problem", "stroke": "problem",
                       "cone": "default", "dk_margin": "default", "cond": "default"}  # fmt: skip
    assert s["within_limits"] is True
    assert {"capaman_opt", "casadi"} <= set(s["versions"])


def _bad(tmp_path: Path, capsys: pytest.CaptureFixture, text: str, extra: tuple[str, ...] = ()) -> str:
    p = tmp_path / "bad.toml"
    p.write_text(text)
    out = tmp_path / "out"
    code = main(["simulate", str(p), "--out", str(out), *extra])
    err = capsys.readouterr().err
    assert code == 2, err
    assert not out.exists() or not any(out.iterdir()), "nothing may be written on bad input"
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err
    return lines[0]


def test_bad_toml(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    assert "not valid TOML" in _bad(tmp_path, capsys, "[motion\nlaw = 1\n")


def test_unknown_key_suggests(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    msg = _bad(tmp_path, capsys, "[motion]\nlaw='cubic'\nwaypoint_deg=[[60,60,60],[90,90,90]]\ntimes_s=[0,1]\n")
    assert "bad.toml:3" in msg and "did you mean 'waypoints_deg'" in msg


def test_waypoint_outside_crank_range(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    msg = _bad(
        tmp_path,
        capsys,
        "[motion]\nlaw='cubic'\nwaypoints_deg=[[60,60,60],[140,90,90]]\ntimes_s=[0,1]\n"
        "[limits]\nalpha_min_deg=45\nalpha_max_deg=135\n",
    )
    assert "waypoint 2" in msg and "crank 1" in msg and "[45, 135]" in msg


def test_unreachable_waypoint(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    # With longer cranks, alpha = 0 on every leg asks the legs for more reach than the platform has.
    msg = _bad(
        tmp_path,
        capsys,
        "[robot]\ncrank_length_m=0.15\n[motion]\nlaw='cubic'\nwaypoints_deg=[[60,60,60],[0,0,0]]\ntimes_s=[0,1]\n",
    )
    assert "waypoint 2" in msg and "not reachable" in msg


def test_motion_leaving_the_crank_range_between_waypoints(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    msg = _bad(
        tmp_path,
        capsys,
        "[motion]\nlaw='sine'\noffset_deg=90\namplitude_deg=[50,10,10]\nfreq_hz=1\nduration_s=1\n"
        "[limits]\nalpha_min_deg=45\nalpha_max_deg=135\n",
    )
    assert "crank 1" in msg and "outside the crank range" in msg
    # alpha1 = 90 + 50 sin(2 pi t) deg first passes 135 deg at t = asin(0.9) / (2 pi)
    t_msg = float(msg.split("t = ")[1].split(" s")[0])
    t_cross = math.asin(45 / 50) / (2 * math.pi)
    assert t_cross <= t_msg <= t_cross + 0.01


def test_bad_rate(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    text = (ROOT / "problems" / "paper_fig4.toml").read_text()
    assert "--rate" in _bad(tmp_path, capsys, text, ("--rate", "-5"))


def test_help_and_version_start_without_the_numerical_libraries() -> None:
    # What makes `capaman-opt --help` fast is that no verb's core is imported: check that, not a time.
    import subprocess
    import sys

    code = (
        "import sys\nfrom capaman_opt.cli import main\n"
        "for argv in (['--help'], ['--version']):\n"
        "    try:\n        main(argv)\n    except SystemExit:\n        pass\n"
        "heavy = sorted(m for m in ('casadi', 'numpy', 'scipy', 'matplotlib') if m in sys.modules)\n"
        "print('HEAVY', heavy)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert "HEAVY []" in out and "simulate" in out and "quake" in out
