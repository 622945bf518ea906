"""The fast paths of quake check and fit give the numbers of the plain ones, reuse what they say they
reuse, and tell their progress.

References are independent of the code under test: CasADi's virtual machine for the compiled
IK, LAPACK's SVD for the closed-form condition number, SciPy's ``BPoly`` for the quintic
Hermite upsampling, the same rays solved one at a time for the batched home search.
Speed itself is measured by ``capaman-opt bench``, not asserted here.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.interpolate import BPoly

from capaman_opt import Model
from capaman_opt import quake as q
from capaman_opt.cli import main
from capaman_opt.commands import quake as cq
from capaman_opt.commands.progress import ProgressLine
from capaman_opt.io.records import read_record
from capaman_opt.limits import Limits
from capaman_opt.model.model import condition_3x3
from capaman_opt.quake import feasibility, home, runs, search
from capaman_opt.quake.fit import fit
from capaman_opt.quake.mapping import _upsampled
from capaman_opt.quake.similitude import Similitude
from capaman_opt.quake.target import PlatformTarget

DEG = math.pi / 180.0
HOME = np.full(3, 69.0 * DEG)


@pytest.fixture(scope="module")
def model() -> Model:
    return Model()


def _ray_target(model: Model, n: int = 300) -> np.ndarray:
    p0 = model.direct(HOME)["pose"][0, :3]
    tgt = np.tile(p0, (n, 1))
    s = np.linspace(0.0, 6.0, n)
    tgt[:, 0] += 0.02 * np.sin(2.1 * s)
    tgt[:, 1] += 0.008 * np.sin(1.3 * s)
    tgt[:, 2] -= 0.003 * np.sin(0.7 * s)
    return tgt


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


# ---------------------------------------------------------------- the compiled IK
def test_compiled_ik_matches_the_virtual_machine(model: Model) -> None:
    tgt = _ray_target(model)
    fast, vm = model.inverse(tgt, alpha0=HOME), Model(compiled=False).inverse(tgt, alpha0=HOME)
    assert fast.converged.all() and vm.converged.all()
    np.testing.assert_allclose(fast.alpha, vm.alpha, rtol=0, atol=1e-13)
    np.testing.assert_allclose(fast.cond, vm.cond, rtol=1e-12)
    # and the angles reproduce the target through the direct kinematics
    np.testing.assert_allclose(model.direct(fast.alpha)["pose"][:, :3], tgt, rtol=0, atol=1e-11)


def test_independent_sequences_in_one_call(model: Model) -> None:
    """``starts``: each sequence warm-started from its own guess, as if solved alone."""
    a, b = _ray_target(model, 40), _ray_target(model, 25)[::-1]
    g1, g2 = HOME, HOME + 0.02
    both = model.inverse(np.vstack([a, b]), alpha0=np.vstack([g1, g2]), starts=np.array([0, 40]))
    np.testing.assert_array_equal(both.alpha[:40], model.inverse(a, alpha0=g1).alpha)
    np.testing.assert_array_equal(both.alpha[40:], model.inverse(b, alpha0=g2).alpha)


def test_ik_failure_is_reported_not_hidden(model: Model) -> None:
    tgt = _ray_target(model, 50)
    tgt[30:, 0] += 0.5  # far out of the workspace
    r = model.inverse(tgt, alpha0=HOME)
    assert r.converged[:30].all() and not r.converged[30:].any()
    assert np.all(r.residual[30:] > 1e-6)


def test_closed_form_condition_number_matches_the_svd() -> None:
    rng = np.random.default_rng(4)
    u, _, vt = np.linalg.svd(rng.normal(size=(500, 3, 3)))
    s = np.column_stack([np.ones(500), rng.uniform(0.1, 1, 500), np.geomspace(1, 1e-6, 500)])
    m = np.einsum("nij,nj,njk->nik", u, s, vt)
    ref = np.linalg.cond(m)
    np.testing.assert_allclose(condition_3x3(m.reshape(-1, 9)), ref, rtol=1e-8)
    assert np.isinf(condition_3x3(np.zeros((1, 9))))[0] and np.isinf(condition_3x3(np.full((1, 9), np.nan)))[0]


# ---------------------------------------------------------------- the home pose
def test_batched_rooms_equal_one_ray_at_a_time(model: Model) -> None:
    lim = q.DEFAULT_LIMITS
    rays = [home.Ray(tuple(np.full(3, a * DEG)), ax, sg) for a in (58.0, 66.5) for ax in "xyz" for sg in (1.0, -1.0)]
    together = home._ray_rooms(model, lim, rays, home.IK_COND_MAX)
    alone = [home._ray_rooms(model, lim, [r], home.IK_COND_MAX)[0] for r in rays]
    np.testing.assert_array_equal(together, alone)
    assert np.all(together > 0)


def test_home_choice_is_cached(model: Model, monkeypatch: pytest.MonkeyPatch) -> None:
    lim = Limits(**{**vars(q.DEFAULT_LIMITS), "stroke": 0.037})  # limits of their own: a cold cache
    first = q.choose_home(model, lim, ["x", "z"], {"x": 0.1, "z": 0.03})
    calls: list[int] = []
    orig = Model.inverse
    monkeypatch.setattr(Model, "inverse", lambda self, *a, **k: calls.append(1) or orig(self, *a, **k))
    again = q.choose_home(model, lim, ["x", "z"], {"x": 0.1, "z": 0.03})
    assert calls == [] and again.room == first.room
    np.testing.assert_array_equal(again.alpha, first.alpha)


# ---------------------------------------------------------------- what the search steps reuse
@pytest.fixture(scope="module")
def elcentro(model: Model) -> tuple[q.RecordMotion, q.HomeChoice]:
    from testdata import RECORDS

    motion = q.prepare(read_record(RECORDS / "RSN6_IMPVALL.I_I-ELC180.AT2"), ["x"], window_s=(0.0, 8.0))
    return motion, q.resolve_home(motion, model, q.DEFAULT_LIMITS, None)


def test_time_scale_steps_do_not_solve_the_ik_again(model: Model, elcentro, monkeypatch) -> None:
    motion, h = elcentro
    target = q.to_platform(motion, Similitude(0.25), h)
    qc = q.check(target, model, q.DEFAULT_LIMITS)
    plain = q.min_time_scale(motion, model, q.DEFAULT_LIMITS, h, length_scale=0.25)
    solved: list[int] = []
    orig = feasibility._chunked_ik
    monkeypatch.setattr(feasibility, "_chunked_ik", lambda *a, **k: solved.append(1) or orig(*a, **k))
    fast = q.min_time_scale(motion, model, q.DEFAULT_LIMITS, h, length_scale=0.25,
                            reuse=feasibility.IKBase.of(qc))  # fmt: skip
    # every step with the check's platform positions started from its IK; only the slowest time
    # scales, where the record's end counts as at rest and no return ramp is added, solve again
    n = len(target.t)
    other = [t["scale"] for t in fast.trials if len(q.to_platform(motion, Similitude(0.25, t["scale"]), h).t) != n]
    assert len(solved) == len(other) < len(fast.trials) / 2
    assert fast.value == pytest.approx(plain.value, rel=1e-12)
    assert [t["feasible"] for t in fast.trials] == [t["feasible"] for t in plain.trials]


def test_searches_started_at_the_run_s_scale_agree_with_the_full_walk(model: Model, elcentro) -> None:
    """Starting at a feasible scale skips the easy end of the grid, never the answer: the same bracket
    to the search's tolerance, in fewer steps, from both ends (length up, time down)."""
    motion, h = elcentro
    lim, tol = q.DEFAULT_LIMITS, 1e-3
    full = q.max_length_scale(motion, model, lim, h, tol=tol)
    fast = q.max_length_scale(motion, model, lim, h, tol=tol, start=0.25)
    assert fast.trials[0]["scale"] == 0.25 and fast.trials[0]["feasible"]
    assert len(fast.trials) < len(full.trials)
    for s in (full, fast):  # each brackets the largest feasible L to tol: the two brackets overlap
        assert s.infeasible_at / s.value <= 1 + tol * (1 + 1e-9)
    assert fast.value < full.infeasible_at and full.value < fast.infeasible_at
    full_t = q.min_time_scale(motion, model, lim, h, length_scale=0.25, tol=tol)
    fast_t = q.min_time_scale(motion, model, lim, h, length_scale=0.25, tol=tol, start=0.5)
    assert len(fast_t.trials) < len(full_t.trials)
    assert fast_t.value > full_t.infeasible_at and full_t.value > fast_t.infeasible_at


def test_a_far_infeasible_end_does_not_make_the_search_creep(model: Model) -> None:
    """El Centro UP on z, time scale down from 0.5: the first infeasible scale (0.1) breaks the torque
    limit many times over, so plain regula falsi creeps up from the feasible side. The search must
    close the bracket in fewer steps than bisection from [0.1, 0.5] would, and the bracket must hold:
    the value feasible, the scale just below it not, by the check itself."""
    from testdata import RECORDS

    motion = q.prepare(read_record(RECORDS / "RSN6_IMPVALL.I_I-ELC-UP.AT2"), ["z"], window_s=(0.0, 8.0))
    lim, tol = q.DEFAULT_LIMITS, 1e-3
    h = q.resolve_home(motion, model, lim, None)
    res = q.min_time_scale(motion, model, lim, h, length_scale=0.25, tol=tol, start=0.5)
    assert [t["scale"] for t in res.trials[:2]] == [0.5, 0.1] and not res.trials[1]["feasible"]
    assert res.trials[1]["worst"].startswith("torque") and "%" in res.trials[1]["worst"]
    bisection = math.ceil(math.log2(math.log(0.5 / 0.1) / math.log(1 + tol)))
    assert len(res.trials) - 2 < bisection

    def feasible(T: float) -> bool:
        return q.check(q.to_platform(motion, Similitude(0.25, T), h), model, lim).feasible

    assert res.value / res.infeasible_at <= 1 + tol
    assert feasible(res.value) and not feasible(res.infeasible_at)


def test_the_run_s_own_check_stands_for_the_first_step(model: Model, elcentro, monkeypatch) -> None:
    """A search started at the run's feasible scale, with the run's check: that step is not evaluated
    again, and every later step is the one the search takes when it evaluates it (same scales, verdicts)."""
    motion, h = elcentro
    lim = q.DEFAULT_LIMITS
    qc = q.check(q.to_platform(motion, Similitude(0.25), h), model, lim)
    assert qc.feasible
    for run, kw in ((q.max_length_scale, {"start": 0.25}), (q.min_time_scale, {"length_scale": 0.25, "start": 0.5})):
        evaluated = run(motion, model, lim, h, **kw)
        calls: list[float] = []
        orig = search._Feasibility.__call__
        monkeypatch.setattr(search._Feasibility, "__call__",
                            lambda self, x, c=calls, o=orig: c.append(x) or o(self, x))  # fmt: skip
        reused = run(motion, model, lim, h, start_check=qc, **kw)
        monkeypatch.undo()
        assert kw["start"] not in calls and len(calls) == len(reused.trials) - 1
        assert [(t["scale"], t["feasible"]) for t in reused.trials] == [
            (t["scale"], t["feasible"]) for t in evaluated.trials
        ]
        assert reused.value == evaluated.value and reused.infeasible_at == evaluated.infeasible_at


def test_a_violation_at_the_export_rate_reaches_the_verdict(
    model: Model, elcentro, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The export grid's check (here with a planted violation at the export rate) makes the run
    infeasible, its verdict says so, and the table's check is the run's ``table``."""
    import dataclasses

    from testdata import RECORDS

    from capaman_opt.io import quake_problem

    motion, h = elcentro
    planted = q.check(q.to_platform(motion, Similitude(1.0), h), model, q.DEFAULT_LIMITS).violations[:1]
    assert planted
    real = runs.QuakeJob.ramped

    def ramped(self, motion, home, rate_hz, mode, start=0, progress=None):
        rc = real(self, motion, home, rate_hz, mode, start, progress)
        if rate_hz == self.export_rate_hz and mode == "check":
            rc.check = dataclasses.replace(rc.check, violations=planted)
        return rc

    monkeypatch.setattr(runs.QuakeJob, "ramped", ramped)
    job = quake_problem.read(quake_problem.Options(
        records=[str(RECORDS / "RSN6_IMPVALL.I_I-ELC180.AT2")], axes="x", length_scale="0.25", record_window="0,8",
    ))  # fmt: skip
    assert job.rate_hz is None  # the record's own samples: the table is checked again at the export rate
    run = runs.run_check(job)
    assert run.check.feasible and run.table is not None and not run.table.feasible
    assert run.report["feasible"] is False and run.report["verdict"][0].startswith("at the export rate")
    assert runs.table_report(run.table, job.export_rate_hz)["limits_ok"] is False
    assert run.report["max_length_scale"] is not None and run.report["min_time_scale"] is not None


def test_a_check_chooses_the_home_once(model: Model, monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    from testdata import RECORDS

    from capaman_opt.io import quake_problem
    from capaman_opt.quake import home

    chosen: list[int] = []
    orig = home.resolve_home  # what the job's home_resolver (io.rooms.resolve_home) calls
    monkeypatch.setattr(home, "resolve_home", lambda *a, **k: chosen.append(1) or orig(*a, **k))
    job = quake_problem.read(quake_problem.Options(
        records=[str(RECORDS / "RSN6_IMPVALL.I_I-ELC180.AT2")], axes="x", length_scale="0.25", record_window="0,8",
    ))  # fmt: skip
    seen: list[dict] = []
    run = runs.run_check(job, progress=seen.append)
    assert chosen == [1]
    assert run.report["max_length_scale"] is not None and run.report["min_time_scale"] is not None
    steps = [s for s in seen if s.get("phase") == "length_scale" and not s.get("final")]
    assert len(steps) == run.report["max_length_scale_search"]["evaluations"]
    brackets = [s["bracket"] for s in steps if s["bracket"]]
    assert brackets and all(lo < hi for lo, hi in brackets)
    ratios = [hi / lo for lo, hi in brackets]
    assert all(later <= earlier + 1e-12 for earlier, later in zip(ratios, ratios[1:], strict=False))  # it shrinks


# ---------------------------------------------------------------- the exported table's upsampling
def test_vectorised_quintic_hermite_matches_scipy() -> None:
    rng = np.random.default_rng(2)
    t = 0.005 * np.arange(400)
    d, v, a = (rng.normal(size=(400, 2)) for _ in range(3))
    tn, *outs = _upsampled(t, d, v, a, 1000.0)
    for j in range(2):
        ref = BPoly.from_derivatives(t, np.column_stack([d[:, j], v[:, j], a[:, j]]))
        for k, out in enumerate(outs):
            want = ref(tn, nu=k) if k else ref(tn)
            np.testing.assert_allclose(out[:, j], want, rtol=0, atol=1e-13 * np.max(np.abs(want)))


# ---------------------------------------------------------------- the fit's warm start
@pytest.mark.parametrize("n", [4, 5, 9, 1201])
def test_not_a_knot_derivatives_match_scipy(n: int) -> None:
    from scipy.interpolate import CubicSpline

    from capaman_opt.quake.fit.nodes import not_a_knot

    rng = np.random.default_rng(n)
    for t in (0.002 * np.arange(n), np.cumsum(rng.uniform(0.3, 3.0, n))):  # uniform knots, and uneven ones
        y = np.cumsum(rng.normal(size=(n, 3)), axis=0)
        ref = CubicSpline(t, y, axis=0)
        for got, want in zip(not_a_knot(t, y), (ref(t, 1), ref(t, 2), 6.0 * ref.c[0]), strict=True):
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * np.max(np.abs(want)))
    with pytest.raises(ValueError, match="at least 4 knots"):
        not_a_knot(np.arange(3.0), np.zeros((3, 1)))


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
