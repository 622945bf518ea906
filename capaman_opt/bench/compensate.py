"""Compensation: time per iteration (correction step, then the play of the corrected table) for a 40 s table.

The table is El Centro UP's quake check table (the shipped vertical problem) at time scale
0.74, so that the 53.8 s record plays in 40 s; played at a 4 ms servo on a plant 20 % heavier
than the table's model (``mass_error = 0.2``), the case of the issue.
"""

from __future__ import annotations

import contextlib
import io
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from capaman_opt.bench.quake import _problem_path
from capaman_opt.io import playback_problem, problem_file
from capaman_opt.io.crank_table import read_crank_table
from capaman_opt.model.model import Model
from capaman_opt.playback.compensate import compensate
from capaman_opt.playback.drives import PlaybackSettings

TIME_SCALE = 0.74  # 53.8 s of record in 40 s of table
ITERATIONS = 2


def run(print_line: Callable[[str], None] = print, quick: bool = False) -> None:
    """Print the compensation line (``quick``: the record's first 10 s)."""
    from capaman_opt.cli import main

    path = _problem_path("quake_elcentro_vertical")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "q"
        args = ["quake", "check", "--problem", str(path), "--no-search", "--time-scale", str(TIME_SCALE),
                "--out", str(out)] + (["--record-window", "0,10"] if quick else [])  # fmt: skip
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            code = main(args)  # the check's own lines are not the benchmark's
        if code != 0:
            print_line(f"compensate: the quake check of {path.name} exited {code}; no table to compensate")
            return
        table = read_crank_table(out / "crank_table.csv")
    problem = problem_file.load(path)
    limits, _ = playback_problem.limits_for(problem, None)
    model = Model(problem.robot, problem.payload, problem.load)
    st = PlaybackSettings(servo_period_s=0.004, mass_error=0.2)
    t0 = time.perf_counter()
    comp = compensate(table, model, st, limits, ITERATIONS)
    total = time.perf_counter() - t0
    per = np.array(comp.correction_s) + np.array(comp.play_s[1:])
    last = comp.iterations[-1]
    print_line(
        f"compensate: {table.t[-1] - table.t[0]:.1f} s table ({table.t.size} rows), 4 ms servo, mass_error 0.2: "
        f"{per.mean():.2f} s per iteration (correction {np.mean(comp.correction_s):.2f} s + play "
        f"{np.mean(comp.play_s[1:]):.2f} s; first play {comp.play_s[0]:.2f} s; {ITERATIONS} iterations "
        f"{total:.1f} s); PGA ratio {comp.iterations[0]['pga_ratio']:.3f} -> {last['pga_ratio']:.3f}, "
        f"Sa within 10 % {100 * comp.iterations[0]['sa_within_10pct']:.0f} -> {100 * last['sa_within_10pct']:.0f} %"
    )
