"""The scale searches reuse what they say they reuse (the record's IK, the run's own check) and give the
numbers of the plain walk; the check chooses its home once."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from capaman_opt import Model
from capaman_opt import quake as q
from capaman_opt.io.records import read_record
from capaman_opt.quake import feasibility, home, runs, search
from capaman_opt.quake.similitude import Similitude


@pytest.fixture(scope="module")
def model() -> Model:
    return Model()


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
