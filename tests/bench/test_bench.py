"""The benchmark runs (figures are printed, never asserted), and its NumPy twin is right."""

from __future__ import annotations

import numpy as np

from capaman_opt import Model, Robot
from capaman_opt.bench.model import numpy_tau, random_states
from capaman_opt.cli import main


def test_numpy_twin_matches_the_paper_method() -> None:
    # The twin takes its derivatives by finite differences: agreement is limited to ~1e-8 N m.
    a, ad, add = random_states(500, seed=4)
    ref = Model().torques(a, ad, add)
    assert np.abs(numpy_tau(Robot(), a, ad, add) - ref).max() < 1e-6


def test_bench_model_section_runs(capsys) -> None:
    assert main(["bench", "--quick", "--only", "model"]) == 0
    out = capsys.readouterr().out
    assert "SX instructions" in out and "samples" in out
    rows = [line for line in out.splitlines() if line.strip().startswith(("1000 ", "10000 "))]
    assert len(rows) == 2


def test_bench_rejects_unknown_section(capsys) -> None:
    assert main(["bench", "--only", "modle"]) == 2
    assert "unknown section" in capsys.readouterr().err
