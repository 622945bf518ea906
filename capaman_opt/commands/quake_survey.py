"""``capaman-opt quake survey RECORDS... [--catalogue FILE.csv] [--problem P.toml] [--out DIR] [--workers N]``.

Which records of a catalogue can the table reproduce, at what scale, what binds, what
motor would widen the set: every record set is one ``quake check`` (at the given scales,
plus the max_length_scale / min_time_scale searches), run as Dask tasks on a
``LocalCluster`` of ``--workers`` processes (default: the machine's cores; 0: in this
process) or on a running cluster (``--scheduler tcp://HOST:8786``).

Writes ``DIR/rows/<key>.json`` as each set finishes (a run again with the same arguments
computes only the missing rows), then ``DIR/survey.csv``, ``DIR/survey.json`` (problem,
versions, per-row status and timing, totals, motor sizing) and the plots
``survey_scale.png``, ``survey_demands.png``, ``survey_motor.png``.

Exit 0 when the survey completed (error rows and infeasible sets included: the answer is
the table), 2 bad input (no record found, a malformed catalogue or problem, a bad
option, an unreachable scheduler), 3 when no set could be checked at all (every row an
error).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from . import out_dir
from .progress import ProgressLine
from .quake_options import add_record_options, option_values

if TYPE_CHECKING:  # the survey's libraries (Dask, the catalogue, the record processing) load in ``run`` only,
    # so that ``quake check --help`` and every other quake verb's parser start without them
    from capaman_opt.survey import run as survey

FIGURES = ("survey_scale.png", "survey_demands.png", "survey_motor.png")


def add_parser(qs: argparse._SubParsersAction) -> None:
    """Declare ``quake survey`` under the ``quake`` verb's sub-parsers."""
    p = qs.add_parser("survey", help="many records on Dask: which are feasible, at what scale, with which motor")
    p.add_argument("records", nargs="*", metavar="RECORDS", help="record files, folders or globs (AT2, V2, CSV)")
    p.add_argument("--catalogue", metavar="FILE.csv", help="catalogue CSV: set,file,axis[,component]")
    p.add_argument("--problem", metavar="P.toml", help="problem file: [limits], [processing], [quake], [survey] ...")
    add_record_options(p)
    p.add_argument("--no-search", action="store_true", help="skip the max_length_scale / min_time_scale searches")
    p.add_argument("--group", choices=("station", "file"), help="sets from files: by station and event "
                   "(default) or one per file")  # fmt: skip
    p.add_argument(
        "--out", metavar="DIR", help="output folder (default results/<problem name>/, or results/<first set>_survey/)"
    )
    p.add_argument("--workers", metavar="N", type=int, help="local worker processes (default: the cores; 0: run "
                   "the tasks in this process; ignored with --scheduler)")  # fmt: skip
    p.add_argument("--scheduler", metavar="ADDRESS", help="a running Dask scheduler, e.g. tcp://host:8786")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """``quake survey``: parse -> ``survey.run`` (sets, rows reused or computed on Dask, the document) -> write."""
    from capaman_opt.io import survey_problem
    from capaman_opt.survey import run as survey
    from capaman_opt.survey.engine import progress_text

    t_start = time.perf_counter()
    prob = survey_problem.read(args.problem) if args.problem else None
    inp = survey.SurveyInputs(list(args.records or []), args.catalogue, args.group, option_values(args), prob,
                              args.workers, args.scheduler)  # fmt: skip
    sv = survey.prepare(inp)
    for text in survey.found_lines(sv):
        print(text, file=sys.stderr)
    d = out_dir(args.out, sv.name)
    sv.attach(d)
    line = ProgressLine(sys.stderr)
    try:
        survey.compute(sv, lambda p: line.show("survey", progress_text(p), final=p["done"] == p["total"]),
                       lambda text: print(text, file=sys.stderr))  # fmt: skip
    finally:
        line.close()
    res = survey.finish(sv, t_start)
    _write(d, res)
    print("\n".join(res.lines(d)))
    return res.exit_code


def _write(d: Path, res: survey.SurveyResult) -> None:
    from capaman_opt.io import catalogue as cat
    from capaman_opt.io import export
    from capaman_opt.io.result_dir import result_dir
    from capaman_opt.plots import survey as plots

    rows, sz, title = res.rows, res.doc["sizing"], res.title
    figs = {
        "survey_scale.png": lambda: plots.scale_vs_peaks(rows, title),
        "survey_demands.png": lambda: plots.demands(rows, res.limits, title),
        "survey_motor.png": lambda: plots.share_vs_torque(sz, title),
    }
    by_catalogue = plots.scale_vs_catalogue(rows, title)  # magnitude, Rrup, D5-95: None when no row has them
    if by_catalogue is not None:
        figs["survey_catalogue.png"] = lambda: by_catalogue
    # The final files are one result; rows/ (the resume store, written as each set finished) stays outside it.
    with result_dir(d) as staged:
        for fname, draw in figs.items():
            export.save_figure(staged / fname, draw)
        cat.write_survey_csv(staged / "survey.csv", rows)
        res.doc["files"] = ["survey.csv", "survey.json", *figs, "rows/"]
        cat.write_survey_json(staged / "survey.json", res.doc)
