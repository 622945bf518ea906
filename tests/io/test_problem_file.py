"""Problem files: parsing, defaults, and errors that name the file, line and key."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from testdata import ROOT

from capaman_opt import InputError, Robot
from capaman_opt.commands import default_problem_path
from capaman_opt.io.problem_file import load, loads


def _write(tmp_path: Path, text: str, name: str = "p.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_packaged_default_is_the_paper_problem() -> None:
    assert default_problem_path().read_bytes() == (ROOT / "problems" / "paper_fig4.toml").read_bytes()


def test_every_problem_file_parses() -> None:
    files = sorted((ROOT / "problems").glob("*.toml"))
    assert files
    for f in files:
        assert load(f).name


def test_robot_overrides_and_defaults(tmp_path: Path) -> None:
    p = load(
        _write(
            tmp_path,
            """
[robot]
crank_length_m = [0.08, 0.081, 0.082]
rod_mass_kg = 0.02
platform_inertia_kgm2 = [0.005, 0.005, 0.009]
gravity_mps2 = 9.80665
""",
        )
    )
    r = p.robot
    assert r.crank_length_m == (0.08, 0.081, 0.082)
    assert r.rod_mass_kg == (0.02, 0.02, 0.02)
    assert r.platform_inertia_kgm2[2][2] == 0.009 and r.platform_inertia_kgm2[0][1] == 0.0
    assert r.coupler_length_m == Robot().coupler_length_m
    assert p.motion is None and not p.limits.given and p.export.rate_hz == 1000  # no [limits]: the defaults


def test_preset_inertia_is_the_declared_plate() -> None:
    r = Robot()
    side = math.sqrt(3) * 0.1095
    np.testing.assert_allclose(np.diag(r.platform_inertia_kgm2), [2.912 * side**2 / 24] * 2 + [2.912 * side**2 / 12])
    np.testing.assert_allclose(np.diag(r.platform_inertia_kgm2), [0.004364, 0.004364, 0.008729], atol=5e-7)


@pytest.mark.parametrize(
    ("text", "pattern"),
    [
        (
            "[robot]\ncrank_lenght_m = 0.08\n",
            r"p\.toml:2: \[robot\] crank_lenght_m: unknown key \(did you mean 'crank_length_m'\?\)",
        ),
        ("[robot]\ncrank_length_m = -0.08\n", r"p\.toml:2: \[robot\] crank_length_m: expected a positive value"),
        ('[robot]\nplatform_mass_kg = "heavy"\n', r"p\.toml:2: \[robot\] platform_mass_kg: expected a number"),
        (
            "[robot]\nplatform_inertia_kgm2 = [[1, 0, 0], [0, 1, 0], [0, 0, -1]]\n",
            r"platform_inertia_kgm2: .*positive definite",
        ),
        (
            "[payload]\nmass_kg = 1.0\ninertia_kgm2 = [1.0, 1.0, 5.0]\n",
            r"\[payload\] inertia_kgm2: .*triangle inequality",
        ),
        ("[payload]\ninertia_kgm2 = [1.0, 1.0, 1.0]\n", r"\[payload\] mass_kg: missing \(required\)"),
        ("[load]\nforce_N = [1, 2]\n", r"\[load\] force_N: expected an array of shape 3"),
        ("[motoin]\nlaw = 'cubic'\n", r"p\.toml:1: motoin: unknown table or key \(did you mean 'motion'\?\)"),
        ("[motion]\nlaw = 'cubik'\n", r"p\.toml:2: \[motion\] law: 'cubik' is not allowed.*did you mean 'cubic'"),
        (
            "[motion]\nlaw = 'cubic'\nwaypoints_deg = [[60, 60, 60], [90, 90, 90]]\ntimes_s = [0, 0]\n",
            r"p\.toml:4: \[motion\] times_s: times must increase",
        ),
        (
            "[motion]\nlaw = 'cubic'\nwaypoints_deg = [[60, 60], [90, 90]]\ntimes_s = [0, 1]\n",
            r"p\.toml:3: \[motion\] waypoints_deg: expected an array of shape n x 3",
        ),
        (
            "[motion]\nlaw = 'sine'\noffset_deg = 60\namplitude_deg = 5\nfreq_hz = 1\n",
            r"\[motion\] duration_s: missing",
        ),
        (
            "[limits]\nalpha_min_deg = 100\nalpha_max_deg = 90\n",
            r"p\.toml:2: \[limits\] alpha_min_deg: 100 deg must be below alpha_max_deg = 90 deg",
        ),
        ("[limits]\ntorque_Nm = -1\n", r"p\.toml:2: \[limits\] torque_Nm: expected a positive number, got -1"),
        ("[limits]\ntorque_nm = 1\n", r"\[limits\] torque_nm: unknown key \(did you mean 'torque_Nm'\?\)"),
        ("[limits]\nstall_torque_Nm = 1\n", r"torque-speed line needs both"),
        ("[export]\nrate_hz = 0\n", r"\[export\] rate_hz: expected a positive number"),
        ("name = 'a b'\n", r"name: expected a name of letters"),
        ("[robot\ncrank_length_m = 1\n", r"p\.toml: not valid TOML: .*line 1"),
    ],
)
def test_bad_input_names_file_line_and_key(tmp_path: Path, text: str, pattern: str) -> None:
    with pytest.raises(InputError, match=pattern):
        load(_write(tmp_path, text))


def test_missing_file() -> None:
    with pytest.raises(InputError, match="no such problem file"):
        load("/nonexistent/problem.toml")


def test_sine_law(tmp_path: Path) -> None:
    p = loads(
        """
[motion]
law = "sine"
offset_deg = [62, 63, 64]
amplitude_deg = [5, 4, 3]
freq_hz = [1.0, 2.0, 0.5]
phase_deg = [0, 90, 180]
duration_s = 2.0
"""
    )
    t = np.array([0.0, 0.1, 0.7])
    tr = p.motion.sample(t)
    deg = math.pi / 180
    expect = np.array([62, 63, 64]) * deg + np.array([5, 4, 3]) * deg * np.sin(
        2 * np.pi * np.array([1.0, 2.0, 0.5]) * t[:, None] + np.array([0, 90, 180]) * deg
    )
    np.testing.assert_allclose(tr.alpha, expect, atol=1e-14)
    # derivatives against central differences of the law itself
    h = 1e-5
    fd = (p.motion.sample(t + h).alpha - p.motion.sample(t - h).alpha) / (2 * h)
    np.testing.assert_allclose(tr.alpha_dot, fd, atol=1e-7)


def test_quintic_has_zero_velocity_and_acceleration_at_waypoints() -> None:
    p = loads("[motion]\nlaw='quintic'\nwaypoints_deg=[[60,60,60],[100,80,70],[60,65,70]]\ntimes_s=[0,0.5,1.2]\n")
    tr = p.motion.sample(np.array([0.0, 0.5, 1.2]))
    np.testing.assert_allclose(tr.alpha_dot, 0, atol=1e-12)
    np.testing.assert_allclose(tr.alpha_ddot, 0, atol=1e-9)
    np.testing.assert_allclose(np.degrees(tr.alpha[1]), [100, 80, 70], atol=1e-12)


def test_table_law_reads_csv_relative_to_the_problem(tmp_path: Path) -> None:
    t = np.linspace(0, 1, 21)
    a = np.column_stack([60 + 10 * np.sin(np.pi * t), 62 + 0 * t, 64 + 5 * t**2])
    rows = "\n".join(",".join(f"{v:.12g}" for v in (ti, *ai)) for ti, ai in zip(t, a, strict=True))
    (tmp_path / "tables").mkdir()
    (tmp_path / "tables" / "c.csv").write_text("t_s,alpha1_deg,alpha2_deg,alpha3_deg\n" + rows + "\n")
    p = load(_write(tmp_path, "[motion]\nlaw = 'table'\nfile = 'tables/c.csv'\n"))
    tr = p.motion.sample(t)
    np.testing.assert_allclose(np.degrees(tr.alpha), a, atol=1e-9)
    # the spline is C2: the quadratic column has second derivative 10 deg/s^2 inside
    np.testing.assert_allclose(np.degrees(tr.alpha_ddot[5:-5, 2]), 10.0, rtol=1e-6)


def test_table_law_errors_name_the_line(tmp_path: Path) -> None:
    (tmp_path / "c.csv").write_text("t_s,alpha1_deg,alpha2_deg,alpha3_deg\n0,60,60,60\n0.1,61,x,60\n")
    with pytest.raises(InputError, match=r"c\.csv:3: expected numbers"):
        load(_write(tmp_path, "[motion]\nlaw = 'table'\nfile = 'c.csv'\n"))
    (tmp_path / "d.csv").write_text("t_s,alpha1_deg,alpha2_deg\n0,60,60\n")
    with pytest.raises(InputError, match=r"d\.csv:1: missing column\(s\) alpha3_deg"):
        load(_write(tmp_path, "[motion]\nlaw = 'table'\nfile = 'd.csv'\n"))


def test_structural_limits_always_checked_and_sourced() -> None:
    # A [limits] table with torque and speed only: cone, DK margin and force-system condition
    # still apply, at the package's defaults, and say so.
    p = loads("[limits]\ntorque_Nm = 2.0\nspeed_degps = 360\ndk_margin = 0.01\n")
    lim = p.limits
    assert lim.cone is not None and abs(lim.cone - math.radians(30)) < 1e-15 and lim.cond_max == 1e4
    assert lim.dk_margin == 0.01
    assert {k: lim.source(k) for k in ("torque", "speed", "dk_margin", "cone", "cond_max")} == {
        "torque": "problem", "speed": "problem", "dk_margin": "problem", "cone": "default", "cond_max": "default"
    }
    # a problem that sets the cone keeps its own value
    assert loads("[limits]\ncone_deg = 20\n").limits.source("cone") == "problem"
