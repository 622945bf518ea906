"""``capaman-opt optimise`` end to end: every problem in problems/ that this verb owns, exit
codes, files, the JSON record, and the exported crank table re-evaluated through the model.
"""

from __future__ import annotations

import csv
import json
import math
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from testdata import ROOT

from capaman_opt import cli
from capaman_opt.model import Model
from capaman_opt.model.params import Robot

PROBLEMS = ("min_torque_vertical", "min_peak_vertical", "time_optimal_vertical", "spline_all_limits")
K = (1, 2, 3)


def read_table(path: Path) -> dict[str, np.ndarray]:
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    data = np.array(rows[1:], dtype=float)
    return {name: data[:, j] for j, name in enumerate(rows[0])}


def cols(table: dict, prefix: str, unit: str) -> np.ndarray:
    return np.column_stack([table[f"{prefix}{k}_{unit}"] for k in K])


@pytest.mark.parametrize("name", PROBLEMS)
def test_problem_runs_and_its_table_reproduces_itself(name: str, tmp_path: Path, capsys) -> None:
    out = tmp_path / name
    code = cli.main(["optimise", str(ROOT / "problems" / f"{name}.toml"), "--out", str(out)])
    text = capsys.readouterr()
    assert code == 0, text.err
    assert "iter" in text.err and "\r" not in text.err  # progress as plain lines: stderr is no terminal here
    assert "margin" in text.out  # the limit table
    for f in ("crank_table.csv", "crank_table.json", "timing.png", "phase_plane.png"):
        assert (out / f).stat().st_size > 0
    rec = json.loads((out / "crank_table.json").read_text())
    assert rec["optimal"] is True and rec["status"] == "optimal"
    assert rec["objective"]["kind"] == rec["problem"]["document"]["objective"]["kind"]
    assert rec["versions"]["casadi"] and rec["versions"]["capaman_opt"]
    assert all(c["ok"] for c in rec["limits"].values())
    for e in rec["limits"].values():  # the one limits shape of every output
        assert {"peak", "limit", "margin", "t_s", "crank", "source"} <= set(e)
        assert all(c["peak"] <= e["peak"] or c["margin_rel"] >= e["margin_rel"] for c in e.get("per_crank", []))
    assert len(rec["limits"]["torque"]["per_crank"]) == 3
    tab = read_table(out / "crank_table.csv")
    t = tab["t_s"]
    np.testing.assert_allclose(t, np.arange(len(t)) * 1e-3, rtol=0, atol=1e-12)  # one row per 1 kHz period
    assert -1e-9 <= t[-1] - rec["duration_s"] < 1e-3  # up to the first period at (1e-6 periods) or after the end
    assert rec["crank_table"]["rows"] == len(t)
    # Re-evaluated through the model, the angles, rates and accelerations give the torque columns.
    deg = math.pi / 180
    alpha, ad, add = (
        cols(tab, p, u) * deg for p, u in (("alpha", "deg"), ("alphadot", "degps"), ("alphaddot", "degps2"))
    )
    tau = Model(Robot()).torques(alpha, ad, add)
    np.testing.assert_allclose(tau, cols(tab, "tau", "Nm"), atol=1e-9)
    # The rate column integrates to the angle column (the time stamps are right; pointwise
    # differences would not do: the acceleration jumps where a torque limit switches).
    integral = np.concatenate([np.zeros((1, 3)), np.cumsum((ad[1:] + ad[:-1]) / 2 * np.diff(t)[:, None], axis=0)])
    # Trapezoid error here ~ dt^2/8 per acceleration jump (~3e-5 rad); 1e-4 rad over strokes of
    # ~1 rad catches a time-stamp error above 1e-4 relative.
    assert np.max(np.abs(alpha - alpha[0] - integral)) < 1e-4
    # The path stays on the geometry: straight segments through the waypoints.
    w = np.radians(rec["problem"]["document"]["path"]["waypoints_deg"])
    if rec["problem"]["document"]["path"].get("shape", "linear") == "linear":
        d = np.full(len(t), np.inf)
        for j in range(len(w) - 1):
            e = w[j + 1] - w[j]
            u = np.clip((alpha - w[j]) @ e / (e @ e), 0, 1)
            d = np.minimum(d, np.linalg.norm(alpha - (w[j] + u[:, None] * e), axis=1))
        assert np.max(d) < 1e-9
    else:
        from scipy.interpolate import CubicSpline

        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(w, axis=0), axis=1))])
        spline = CubicSpline(s / s[-1], w, bc_type="clamped")
        u = np.linspace(0, 1, 20001)
        ref = spline(u)
        d1, d2 = spline.derivative(), spline.derivative(2)
        d = []
        for a in alpha[::10]:  # the nearest sample, the nearest point between its neighbours, then Newton
            i = int(np.argmin(np.linalg.norm(ref - a, axis=1)))
            fine = np.linspace(u[max(i - 1, 0)], u[min(i + 1, len(u) - 1)], 20001)
            x = fine[np.argmin(np.linalg.norm(spline(fine) - a, axis=1))]
            # The grid leaves the foot of the perpendicular up to half a spacing (~1e-8 rad) off:
            # Newton on (spline(x) - a) . spline'(x) = 0 finds it to rounding (not at the
            # clamped ends, where spline' = 0: there x is the grid's and a full step would overshoot).
            for _ in range(4):
                r = spline(x) - a
                h = d1(x) @ d1(x) + r @ d2(x)
                if d1(x) @ d1(x) > 1e-6 and h > 0:
                    x = float(np.clip(x - (r @ d1(x)) / h, 0.0, 1.0))
            d.append(np.linalg.norm(spline(x) - a))
        assert np.max(d) < 1e-9  # the table lies on the spline (as on the segments above)


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "p.toml"
    p.write_text(text)
    return p


VERTICAL = """
[path]
waypoints_deg = [[60, 60, 60], [120, 120, 120], [60, 60, 60]]
[objective]
kind = "{kind}"
[timing]
{timing}
[limits]
torque_Nm = 1.5
speed_degps = 300
"""


def test_too_short_duration_exits_3_without_a_table(tmp_path: Path, capsys) -> None:
    p = write(tmp_path, VERTICAL.format(kind="min_torque_squared", timing="duration_s = 0.3"))
    for force in ([], ["--force"]):
        code = cli.main(["optimise", str(p), "--out", str(tmp_path / "o"), *force])
        err = capsys.readouterr().err
        assert code == 3
        m = re.search(r"duration_s = 0.3 s is below the least feasible duration ([0-9.]+) s", err)
        assert m and float(m.group(1)) > 120 / 300  # 120 deg of travel at 300 deg/s at most
        assert not (tmp_path / "o" / "crank_table.csv").exists()


def test_force_on_a_budget_below_the_least_feasible_duration_says_why_nothing_is_written(
    tmp_path: Path, capsys
) -> None:
    """A time budget below the least feasible duration leaves no schedule at all: ``--force`` has
    nothing to write, and the output says so with the least feasible duration and the limit that
    binds. With a torque limit that hardly binds, the cranks' travel (60 -> 120 -> 60 deg) at the
    300 deg/s speed limit takes 120 / 300 = 0.4 s at least (the reference): speed is what binds."""
    text = VERTICAL.format(kind="min_torque_squared", timing="max_duration_s = 0.3").replace(
        "torque_Nm = 1.5", "torque_Nm = 100"
    )
    p = write(tmp_path, text)
    code = cli.main(["optimise", str(p), "--out", str(tmp_path / "o"), "--force"])
    cap = capsys.readouterr()
    assert code == 3
    m = re.search(r"no crank table written, even with --force: there is no schedule to write: the least feasible "
                  r"duration is ([0-9.]+) s; at that duration (.*) bind", cap.out)  # fmt: skip
    assert m, cap.out
    assert 0.4 <= float(m.group(1)) < 0.4 * 1.05
    assert all(f"speed of crank {k} (speed_degps)" in m.group(2) for k in K)
    assert "max_duration_s = 0.3 s is below the least feasible duration" in cap.err
    assert "there is no schedule within 0.3 s; at that duration: " in cap.err and "speed_degps" in cap.err
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


def test_not_converged_exits_3_and_force_writes_optimal_false(tmp_path: Path, capsys) -> None:
    p = write(tmp_path, VERTICAL.format(kind="min_time", timing="") + "[solver]\nmax_iter = 3\n")
    assert cli.main(["optimise", str(p), "--out", str(tmp_path / "a")]) == 3
    assert "not converged" in capsys.readouterr().err
    assert not (tmp_path / "a").exists()
    assert cli.main(["optimise", str(p), "--out", str(tmp_path / "b"), "--force"]) == 3
    rec = json.loads((tmp_path / "b" / "crank_table.json").read_text())
    assert rec["optimal"] is False and rec["status"] == "not_converged"
    assert (tmp_path / "b" / "crank_table.csv").exists()


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        ('[objective]\nkind = "min_time"\nduration_s = 1\n', "belongs in [timing]"),
        ('[objective]\nkind = "fastest"\n', "'fastest' is not allowed"),
        ('[objective]\nkind = "min_time"\n[timing]\ngrid_point = 100\n', "did you mean 'grid_points'"),
        ('[objective]\nkind = "min_peak_torque"\n', "needs [timing] duration_s or max_duration_s"),
        ('continuous_torque_Nm = 0.5\n[objective]\nkind = "min_time"\n', "optimise does not plan for the RMS"),
        ("feedback_reserve = 1\n[objective]\nkind = \"min_time\"\n", "0 <= r < 1, got 1"),
    ],
)
def test_malformed_problem_exits_2(tmp_path: Path, capsys, extra: str, match: str) -> None:
    p = write(tmp_path, "[path]\nwaypoints_deg = [[60, 60, 60], [120, 120, 120]]\n[limits]\ntorque_Nm = 1.5\n" + extra)
    assert cli.main(["optimise", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert match in err and "Traceback" not in err
    assert str(p) in err  # file (and line) named


def test_cubic_times_from_a_problem_file(tmp_path: Path, capsys) -> None:
    p = write(
        tmp_path,
        """
[motion]
law = "cubic"
waypoints_deg = [[60, 65, 70], [110, 90, 120], [70, 60, 80]]
times_s = "optimise"
segment_bounds_s = [[0.3, 0.7], [0.3, 0.7]]
[objective]
kind = "min_torque_squared"
[timing]
duration_s = 1.0
[export]
rate_hz = 500
""",
    )
    assert cli.main(["optimise", str(p), "--out", str(tmp_path / "o")]) == 0
    rec = json.loads((tmp_path / "o" / "crank_table.json").read_text())
    times = rec["solver"]["segment_times_s"]
    assert sum(times) == pytest.approx(1.0, abs=1e-9) and all(0.3 <= x <= 0.7 for x in times)
    assert rec["objective"]["value"] < rec["objective"]["initial_value"]
    shutil.rmtree(tmp_path / "o")


def test_progress_line_rewrites_in_place_on_a_terminal() -> None:
    import io

    from capaman_opt.commands.optimise import ProgressLine

    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    for stream, expect_cr in ((Tty(), True), (io.StringIO(), False)):
        line = ProgressLine(stream)
        for i in range(5):
            line({"phase": "min_time", "iter": i, "objective": 1.0 / (i + 1), "inf_pr": 0.0})
        line.close()
        text = stream.getvalue()
        assert ("\r" in text) is expect_cr
        assert text.count("\n") == 1 and "iter    4" in text


@pytest.mark.parametrize(("solver", "expect"), [("", "reachability pass"), ('min_time = "ipopt"', "IPOPT")])
def test_solver_min_time_chooses_the_least_time_solver(tmp_path: Path, capsys, solver: str, expect: str) -> None:
    p = write(tmp_path, VERTICAL.format(kind="min_time", timing="grid_points = 100") + f"[solver]\n{solver}\n")
    assert cli.main(["optimise", str(p), "--out", str(tmp_path / "o")]) == 0
    rec = json.loads((tmp_path / "o" / "crank_table.json").read_text())
    assert rec["solver"]["solver"] == expect
    assert rec["problem"]["document"].get("solver", {}).get("min_time", "auto") in ("auto", "ipopt")
    out = capsys.readouterr().out
    assert ("interior-point iterations" in out) == (expect == "reachability pass")


def test_solver_min_time_refuses_other_values(tmp_path: Path, capsys) -> None:
    p = write(tmp_path, VERTICAL.format(kind="min_time", timing="") + '[solver]\nmin_time = "greedy"\n')
    assert cli.main(["optimise", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "'greedy' is not allowed" in err and str(p) in err


def test_solver_screen_false_solves_the_whole_nlp(tmp_path: Path) -> None:
    text = (ROOT / "problems" / "spline_all_limits.toml").read_text()
    recs = {}
    for screen in ("true", "false"):
        p = tmp_path / f"spline_{screen}.toml"
        p.write_text(text + f"\n[solver]\nscreen = {screen}\n")
        assert cli.main(["optimise", str(p), "--out", str(tmp_path / screen)]) == 0
        recs[screen] = json.loads((tmp_path / screen / "crank_table.json").read_text())
    screened, whole = recs["true"]["solver"], recs["false"]["solver"]
    assert "screen_rounds" in screened and "screen_rounds" not in whole
    assert screened["rows_solved"] < whole["rows_solved"]
    assert recs["true"]["duration_s"] == pytest.approx(recs["false"]["duration_s"], rel=1e-5)


def test_solver_screen_refuses_a_non_boolean(tmp_path: Path, capsys) -> None:
    p = write(tmp_path, VERTICAL.format(kind="min_time", timing="") + '[solver]\nscreen = "no"\n')
    assert cli.main(["optimise", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert str(p) in err and "screen" in err


def test_limits_giving_only_torque_and_speed_keep_the_default_crank_range(tmp_path: Path, capsys) -> None:
    # a new user's [limits]: torque and speed only; waypoints at 150 deg leave the default 45..135 deg range
    p = write(tmp_path, '[path]\nwaypoints_deg = [[60, 60, 60], [150, 150, 150]]\n[objective]\nkind = "min_time"\n'
                        "[limits]\ntorque_Nm = 1.5\nspeed_degps = 360\n")  # fmt: skip
    assert cli.main(["optimise", str(p), "--out", str(tmp_path / "o")]) in (2, 3)
    err = capsys.readouterr().err
    assert "alpha_max_deg = 135" in err and "Traceback" not in err, err
    assert not (tmp_path / "o" / "crank_table.csv").exists()
