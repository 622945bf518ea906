"""``[limits] feedback_reserve``: optimise plans within (1 - r) of the torque and speed limits,
playback reports how much of the reserve its loop used.

The done-when of the issue: the least-time table of ``problems/time_optimal_vertical.toml``
played at its own limits saturates; the same problem optimised with a 20 % reserve plays
without saturation and within every limit.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from testdata import PROBLEMS

from capaman_opt import cli
from capaman_opt.errors import InputError
from capaman_opt.limits import Limits
from capaman_opt.playback.reserve import reserve_use

TORQUE, SPEED = 1.5, 300.0  # the problem file's limits (N m, deg/s)


def with_reserve(tmp_path: Path, r: float | None) -> Path:
    text = (PROBLEMS / "time_optimal_vertical.toml").read_text()
    if r is not None:
        text = text.replace("[limits]\n", f"[limits]\nfeedback_reserve = {r}\n")
    p = tmp_path / f"tov_{r}.toml"
    p.write_text(text)
    return p


def optimise_and_play(tmp_path: Path, r: float | None, capsys) -> tuple[dict, dict, str]:
    out, played = tmp_path / f"o{r}", tmp_path / f"p{r}"
    assert cli.main(["optimise", str(with_reserve(tmp_path, r)), "--out", str(out)]) == 0
    screen = capsys.readouterr().out
    code = cli.main(["playback", str(out / "crank_table.csv"), "--out", str(played)])
    screen += capsys.readouterr().out
    rec = json.loads((out / "crank_table.json").read_text())
    pb = json.loads((played / "playback.json").read_text())
    assert code == (0 if pb["ok"] else 3)
    return rec, pb, screen


def test_a_reserve_keeps_the_least_time_table_off_saturation(tmp_path: Path, capsys) -> None:
    rec0, pb0, _ = optimise_and_play(tmp_path, None, capsys)
    rec2, pb2, screen = optimise_and_play(tmp_path, 0.2, capsys)
    # without a reserve the table rides its limits and the loop saturates
    assert pb0["saturated_s"] > 0.01 and not pb0["ok"]
    assert pb0["feedback_reserve"]["fraction"] == 0 and pb0["feedback_reserve"]["torque_Nm"]["used"] is None
    # with one it is planned within 80 % of both limits (the table's own columns say so) ...
    table = np.genfromtxt(tmp_path / "o0.2" / "crank_table.csv", delimiter=",", names=True)
    tau = np.abs([table[f"tau{k}_Nm"] for k in (1, 2, 3)])
    rate = np.abs([table[f"alphadot{k}_degps"] for k in (1, 2, 3)])
    assert tau.max() <= 0.8 * TORQUE * (1 + 1e-3) and tau.max() > 0.79 * TORQUE
    assert rate.max() <= 0.8 * SPEED * (1 + 1e-3)
    assert rec2["feedback_reserve"] == {"fraction": 0.2, "planned": {"torque_Nm": 1.2, "speed_degps": 240.0}}
    assert rec2["duration_s"] > rec0["duration_s"]  # slower, as a reserve must be
    assert "planned within torque_Nm 1.2, speed_degps 240 (feedback_reserve 0.2)" in screen
    # ... and plays at the full limits without saturation, using part of the reserve
    assert pb2["ok"] and pb2["saturated_s"] == 0 and pb2["within_limits"]
    res = pb2["feedback_reserve"]
    assert res["fraction"] == 0.2 and res["torque_Nm"]["limit"] == TORQUE
    assert 0 < res["torque_Nm"]["used"] < 1
    assert res["torque_Nm"]["used"] == pytest.approx((res["torque_Nm"]["peak"] - 1.2) / 0.3)
    assert re.search(r"feedback reserve 20 %: torque peak [0-9.]+ of 1.5, \d+ % of the reserve used", screen)


def test_reserve_use_by_hand() -> None:
    lim = Limits(torque=2.0, speed=math.radians(100.0), feedback_reserve=0.25)
    u = np.array([[1.0, -1.8, 0.0], [1.6, 0.5, 0.2]])
    ff = np.array([[1.0, -1.5, 0.0], [1.2, 0.5, 0.0]])
    w_ref = np.radians([[50.0, 0.0, 0.0], [70.0, 0.0, -10.0]])
    w = np.radians([[55.0, 0.0, 0.0], [80.0, 0.0, -30.0]])
    rec = reserve_use(lim, 2.0, u, ff, w, w_ref)
    # planned torque 1.5; peak |u| 1.8 -> (1.8 - 1.5)/0.5 = 0.6 of the reserve; added: 1.6 - 1.2 = 0.4 -> 20 %
    assert rec["torque_Nm"] == pytest.approx({"limit": 2.0, "planned": 1.5, "peak": 1.8, "used": 0.6, "needed": 0.2})
    # planned speed 75 deg/s; peak 80 -> 5/25 = 0.2; added: 30 - 10 = 20 deg/s of 100
    assert rec["speed_degps"] == pytest.approx(
        {"limit": 100.0, "planned": 75.0, "peak": 80.0, "used": 0.2, "needed": 0.2}
    )
    assert rec["needed"] == pytest.approx(0.2)
    # without feed-forward the whole command is the loop's
    assert reserve_use(lim, 2.0, u, None, w, w_ref)["torque_Nm"]["needed"] == pytest.approx(0.9)
    assert reserve_use(None, None, u, ff, w, w_ref) is None


def test_planned_limits_and_their_record() -> None:
    lim = Limits.resolved({"torque_Nm": 1.0, "stall_torque_Nm": 3.0, "no_load_speed_degps": 600.0,
                           "feedback_reserve": 0.1})  # fmt: skip
    p = lim.planned()
    assert (p.torque, p.stall_torque, p.feedback_reserve) == pytest.approx((0.9, 2.7, 0.0))
    assert math.degrees(p.speed) == pytest.approx(324.0) and math.degrees(p.no_load_speed) == pytest.approx(540.0)
    assert p.stroke == lim.stroke and p.alpha_max == lim.alpha_max  # the geometry keeps its limits
    assert Limits.resolved(lim.to_file_dict()) == lim  # a record read back is the same limits
    assert "feedback_reserve" in lim.given and Limits.resolved(None).planned() == Limits.resolved(None)
    for bad in (1.0, -0.1, math.nan):
        with pytest.raises(InputError, match="feedback_reserve"):
            Limits(feedback_reserve=bad)


def test_quake_refuses_a_reserve(tmp_path: Path, capsys) -> None:
    src = (PROBLEMS / "quake_elcentro_vertical.toml").read_text()
    src = src.replace('"../capaman_opt/', f'"{PROBLEMS.parent.as_posix()}/capaman_opt/')  # records by absolute path
    src = src.replace("[limits]\n", "[limits]\nfeedback_reserve = 0.2\n") if "[limits]" in src else (
        src + "\n[limits]\nfeedback_reserve = 0.2\n")
    p = tmp_path / "q.toml"
    p.write_text(src)
    assert cli.main(["quake", "check", "--problem", str(p), "--out", str(tmp_path / "q")]) == 2
    err = capsys.readouterr().err
    assert "[limits] feedback_reserve: a quake check judges the record against the full limits" in err
