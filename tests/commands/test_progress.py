"""Progress on stderr: the one progress line (a terminal rewrites it, a file gets plain lines), the check's
IK and search steps, the fit's stages and windows, and the bench's quick run."""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np
import pytest

from capaman_opt import Model
from capaman_opt.cli import main
from capaman_opt.commands import quake as cq
from capaman_opt.commands.progress import ProgressLine
from capaman_opt.limits import Limits
from capaman_opt.quake.fit import fit
from capaman_opt.quake.target import PlatformTarget

DEG = math.pi / 180.0


@pytest.fixture(scope="module")
def model() -> Model:
    return Model()


def sine_target(model: Model, seconds: float, dt: float = 0.01) -> PlatformTarget:
    """x = 1 cm sin(2 pi 1.5 t), from rest to rest (a cosine window): velocity, acceleration by hand."""
    t = dt * np.arange(int(round(seconds / dt)) + 1)
    w, W = 2 * math.pi * 1.5, math.pi / seconds
    e, de, dde = np.sin(W * t) ** 2, W * np.sin(2 * W * t), 2 * W * W * np.cos(2 * W * t)
    s, c = np.sin(w * t), np.cos(w * t)
    d = 0.01 * e * s
    v = 0.01 * (de * s + e * w * c)
    a = 0.01 * (dde * s + 2 * de * w * c - e * w * w * s)
    home_alpha = np.full(3, 62.0 * DEG)
    pose = model.direct(home_alpha)["pose"][0]
    return PlatformTarget(t, ("x",), d[:, None], v[:, None], a[:, None], home_alpha, pose, t.copy())


# ---------------------------------------------------------------- progress
class _Stream(io.StringIO):
    def __init__(self, tty: bool) -> None:
        super().__init__()
        self._tty = tty

    def isatty(self) -> bool:
        return self._tty


def test_progress_line_rewrites_on_a_terminal_and_writes_plain_lines_otherwise() -> None:
    clock = iter(np.arange(0.0, 100.0, 1.0)).__next__
    tty = ProgressLine(_Stream(True), interval_s=5.0, interval_tty_s=0.0, clock=clock)
    for i in range(3):
        tty.show("a", f"step {i}")
    tty.show("b", "done", final=True)
    tty.close()
    out = tty.stream.getvalue()
    assert out.count("\r") == 4 and "step 2" in out and out.endswith("done\n")

    clock = iter(np.arange(0.0, 100.0, 1.0)).__next__
    plain = ProgressLine(_Stream(False), interval_s=5.0, clock=clock)
    for i in range(12):
        plain.show("a", f"step {i}")
    plain.show("b", "done", final=True)
    lines = plain.stream.getvalue().splitlines()
    assert "\r" not in plain.stream.getvalue()
    assert lines == ["step 5", "step 10", "step 11", "done"]  # every 5 s, the phase's last state, the end


def test_check_prints_the_ik_and_each_search_step(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from testdata import RECORDS

    code = main(["quake", "check", str(RECORDS / "RSN6_IMPVALL.I_I-ELC180.AT2"), "--axes", "x", "--length-scale",
                 "0.25", "--record-window", "0,8", "--out", str(tmp_path / "c")])  # fmt: skip
    assert code == 0
    err = capsys.readouterr().err
    assert "IK over the record" in err
    assert "max length scale:" in err and "min time scale:" in err and " steps" in err
    assert {p.name for p in (tmp_path / "c").iterdir()} >= {"report.json", "tracking.png", "crank_table.csv"}
    rows = list(csv.reader((tmp_path / "c" / "crank_table.csv").open()))
    assert rows[0][0] == "t_s" and len(rows) > 100


def test_fit_tells_its_stages_and_windows(model: Model) -> None:
    stages: list[dict] = []
    windows: list[dict] = []
    iters: list[dict] = []
    res = fit(sine_target(model, 3.0), model, Limits(torque=0.7), progress=windows.append,
              iterations=iters.append, notify=stages.append)  # fmt: skip
    assert [s["stage"] for s in stages] == ["build", "solve", "check"]
    assert stages[0]["n_windows"] == len(windows) == res.stats["n_windows"]
    assert iters and all(i["phase"].startswith("window ") for i in iters)
    line = ProgressLine(_Stream(False))
    fp = cq._FitProgress(line)
    for s in stages[:2]:
        fp.notify(s)
    for w in windows:
        fp.window(w)
    assert "window 1/1" in line.stream.getvalue() and "ETA" in line.stream.getvalue()


def test_bench_quick_runs(capsys: pytest.CaptureFixture) -> None:
    assert main(["bench", "--quick", "--only", "quake"]) == 0
    out = capsys.readouterr().out
    for word in ("quake IK", "quake home pose", "quake min_time_scale", "quake check end to end", "quake fit"):
        assert word in out
