"""Every problem file in ``problems/`` runs through its verb from a clean clone.

The files are globbed, not listed: a new problem is tested the day it is added. The
verb follows from the tables a problem holds; a problem that names no verb fails.
Each run must end as the verb documents (exit 0 with its outputs, or exit 3 with the
reason recorded), never as malformed input (2) or an uncaught exception.
"""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import pytest
from testdata import PROBLEMS

from capaman_opt.cli import main

FILES = sorted(PROBLEMS.glob("*.toml"))


def _verb(doc: dict) -> list[str]:
    """The command that runs a problem, from the tables it holds (most specific first)."""
    if "survey" in doc:
        return ["quake", "survey"]
    if "playback" in doc:
        return ["playback"]
    if "quake" in doc:
        return ["quake", "fit"] if "fit" in doc["quake"] else ["quake", "check"]
    if "path" in doc or "objective" in doc:
        return ["optimise"]
    if "motion" in doc:
        return ["simulate"]
    raise AssertionError("no table that names a verb ([motion], [path]/[objective], [quake], [survey], [playback])")


def _no_nan(obj: object, where: str) -> None:
    if isinstance(obj, float):
        assert math.isfinite(obj), f"non-finite number in {where}"
    elif isinstance(obj, dict):
        for k, v in obj.items():
            _no_nan(v, f"{where}.{k}")
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            _no_nan(v, f"{where}[{i}]")


_MADE: dict[str, Path] = {}  # crank tables the optimise problems above wrote, by problem name


def _made_table(doc: dict, path: Path, tmp_path: Path) -> list[str]:
    """A playback problem's table when another shipped problem makes it (results/<name>/, git-ignored):
    the table that problem's own run here wrote (made now if it has not run), given on the command line."""
    table = (path.parent / doc["playback"].get("table", "")).resolve()
    if not doc["playback"].get("table") or table.is_file():
        return []
    maker = table.parent.name
    if maker not in _MADE:
        src = next(f for f in FILES if tomllib.loads(f.read_text()).get("name", f.stem) == maker)
        assert main(["optimise", str(src), "--out", str(tmp_path / maker)]) == 0
        _MADE[maker] = tmp_path / maker / "crank_table.csv"
    return [str(_MADE[maker])]


def test_problems_are_found() -> None:
    # The shipped problems: the paper's example, the timing problems and the quake problems.
    names = {f.stem for f in FILES}
    assert {"paper_fig4", "min_peak_vertical", "quake_elcentro_horizontal"} <= names


@pytest.mark.parametrize("path", FILES, ids=[f.stem for f in FILES])
def test_problem_runs_through_its_verb(path: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    doc = tomllib.loads(path.read_text())
    verb = _verb(doc)
    out = tmp_path / "out"
    args = [*verb, str(path)] if verb[0] in ("simulate", "optimise") else [*verb, "--problem", str(path)]
    if verb == ["playback"]:
        args += _made_table(doc, path, tmp_path)
    code = main([*args, "--out", str(out)])
    if code == 0 and verb == ["optimise"]:
        _MADE[doc.get("name", path.stem)] = out / "crank_table.csv"
    err = capsys.readouterr().err
    assert code in (0, 3), f"{' '.join(verb)} {path.name} exited {code}: {err}"
    if verb == ["simulate"]:
        assert code == 0
        summary = json.loads((out / "summary.json").read_text())
        assert summary["samples"] > 1 and (out / "trajectory.csv").is_file()
        _no_nan(summary, "summary.json")
    elif verb == ["optimise"]:
        record = json.loads((out / "crank_table.json").read_text()) if code == 0 else None
        if code == 0:
            assert record["optimal"] is True and (out / "crank_table.csv").is_file()
            _no_nan(record, "crank_table.json")
        else:  # infeasible or not converged: said, and no table exported as if optimal
            assert not (out / "crank_table.csv").exists() and "error" in err
    elif verb == ["quake", "survey"]:  # a survey completes (exit 0) with a row per set, none lost
        assert code == 0
        survey = json.loads((out / "survey.json").read_text())
        assert (out / "survey.csv").is_file() and survey["totals"]["checked"] == survey["totals"]["sets"]
        _no_nan(survey, "survey.json")
    elif verb[0] == "quake":
        report = json.loads((out / "report.json").read_text())
        if verb[1] == "check":
            assert report["feasible"] is (code == 0)
            assert (out / "crank_table.csv").is_file() is (code == 0)
        else:  # a fit exits 0 only with an optimal reproduction within every limit
            assert (report["optimal"] and report["within_limits"]) is (code == 0)
    else:  # playback
        assert (out / "playback.json").is_file()
