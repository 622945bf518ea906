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
import math
import re
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

from capaman_opt.errors import InputError

from . import out_dir
from .quake_options import add_record_options, option_values

if TYPE_CHECKING:  # the survey's libraries (Dask, the catalogue, the record processing) load in ``run`` only,
    # so that ``quake check --help`` and every other quake verb's parser start without them
    from capaman_opt.io import catalogue as cat
    from capaman_opt.io.survey_problem import SurveyProblem
    from capaman_opt.limits import Limits
    from capaman_opt.survey import engine as sv
    from capaman_opt.survey.sets import RecordSet, RunSpec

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


# --------------------------------------------------------------------------- inputs
def _sets(args: argparse.Namespace, prob: SurveyProblem | None) -> list[RecordSet]:
    """The record sets: RECORDS or --catalogue, else the problem's [survey] catalogue / records, [quake] records."""
    from capaman_opt.io import catalogue as cat
    from capaman_opt.survey.sets import FileInfo, group_sets

    group = args.group or (prob.group if prob else None) or "station"
    sets: list[RecordSet] = []
    if args.catalogue:
        sets += cat.read_catalogue(args.catalogue)
    paths: list[tuple[str, str]] = cat.expand(args.records) if args.records else []
    if not args.catalogue and not args.records and prob is not None:
        if prob.catalogue is not None:
            sets += cat.read_catalogue(prob.catalogue)
        elif prob.records or prob.quake_records:
            paths = cat.expand(prob.records or prob.quake_records)
    if paths:
        # grouping by station reads each file's header on the client; one set per file needs no reading
        infos = cat.file_infos(paths, args.units) if group == "station" else [FileInfo(f, s) for f, s in paths]
        sets += group_sets(infos, group)
    if not sets:
        where = " ".join(args.records) if args.records else "the problem's [survey] / [quake] records"
        raise InputError(
            f"no record files found in {where}" if (args.records or prob) else
            "no RECORDS given: name record files, folders or globs, or give --catalogue or --problem"
        )  # fmt: skip
    ids = [s.id for s in sets]
    dup = next((i for i in ids if ids.count(i) > 1), None)
    if dup is not None:
        raise InputError(f"set id {dup!r} is declared twice (a catalogue and files, or two catalogues)")
    return sets


def _spec(args: argparse.Namespace, prob: SurveyProblem | None) -> RunSpec:
    from capaman_opt import __version__
    from capaman_opt.io import catalogue as cat
    from capaman_opt.quake import ground
    from capaman_opt.survey.sets import RunSpec

    opts = option_values(args)
    if opts["axes"]:
        items = [a.strip() for a in opts["axes"].split(",")]
        ground.parse_axes(items, len(items))  # a malformed --axes is everyone's error, not a row's
    fields = {**opts, "problem_text": prob.text if prob else None}
    key = cat.run_key(fields, __version__)
    return RunSpec(key=key, problem_text=prob.text if prob else None,
                      problem_file=str(prob.path) if prob else None, cli=tuple(opts.items()))  # fmt: skip


def _problem(spec: RunSpec) -> tuple[Limits, dict | None, str | None]:
    """The limits the survey checks, the problem as parsed, its name (the file's, without [survey])."""
    from capaman_opt.io import problem_file
    from capaman_opt.quake.defaults import DEFAULT_LIMITS

    if spec.problem_text is None:
        return DEFAULT_LIMITS, None, None
    p = problem_file.loads(spec.problem_text, Path(spec.problem_file))
    return p.limits, p.to_dict(), p.name


def _validate(spec: RunSpec, sets: list[RecordSet]) -> None:
    """Read the first readable set as a task would: a bad option or problem table stops here (exit 2)."""
    from capaman_opt.survey import task as survey_task

    for s in sets:
        try:
            survey_task.read_job(spec, s)
            return
        except InputError as e:
            msg = str(e)
            if e.file in s.files or any(c.file in msg or c.shown in msg for c in s.components):
                continue  # this set's own files: its row will say so
            setup = survey_task.worker_setup(spec)
            raise InputError(survey_task.relabel(msg, setup, spec, s)) from None


# --------------------------------------------------------------------------- progress
def _clock(s: float | None) -> str:
    if s is None or not math.isfinite(s):
        return "-"
    s = int(round(s))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"


class ProgressLine:
    """The survey's progress on stderr: one updating line on a terminal, else a plain line every 5 s and at the end."""

    def __init__(self, stream: TextIO | None = None, every_s: float = 5.0) -> None:
        # sys.stderr as it is now (a default argument would keep the one of import time)
        self.stream, self.every, self.last = stream or sys.stderr, every_s, -math.inf
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.width = 0

    def __call__(self, p: sv.Progress) -> None:
        text = (
            f"survey: {p.done}/{p.total} sets ({p.reused} reused), {p.errors} error{'s' if p.errors != 1 else ''}, "
            f"{_clock(p.elapsed_s)} elapsed, ETA {_clock(p.eta_s)} [{p.last}]"
        )
        now = time.monotonic()
        if self.tty:
            self.stream.write("\r" + text.ljust(self.width))
            self.width = len(text)
            if p.done == p.total:
                self.stream.write("\n")
        elif now - self.last >= self.every or p.done == p.total:
            self.stream.write(text + "\n")
            self.last = now
        self.stream.flush()


# --------------------------------------------------------------------------- run
def _engine(client: Any, args: argparse.Namespace) -> dict:
    try:
        n = len(client.scheduler_info().get("workers", {}))
    except Exception:  # informational only
        n = None
    kind = "scheduler" if args.scheduler else ("in-process" if args.workers == 0 else "LocalCluster")
    return {"kind": kind, "address": args.scheduler or str(getattr(client.scheduler, "address", "")), "workers": n}


def _compute(args: argparse.Namespace, spec: RunSpec, sets: list, todo: list[int], keys: list[str],
             rows: list, store: cat.RowStore, reused_errors: int) -> tuple[dict, float]:  # fmt: skip
    """Run the missing sets on Dask; each row is stored as it arrives. Returns the engine and the wall time."""
    from capaman_opt.survey import engine as sv

    t0 = time.perf_counter()

    def on_row(i: int, row: dict) -> None:
        rows[i] = row
        if row.get("status") in ("ok", "failed", "killed"):
            store.save(keys[i], spec.key, row)

    with sv.dask_client(args.workers, args.scheduler) as client:
        engine = _engine(client, args)
        print(f"survey: {len(sets)} sets, {len(sets) - len(todo)} reused, {len(todo)} to check on "
              f"{engine['workers']} worker(s) ({engine['kind']})", file=sys.stderr)  # fmt: skip
        try:
            sv.run_survey(client, spec, sets, todo, on_row, ProgressLine(), reused_errors=reused_errors)
        except KeyboardInterrupt:
            done = sum(r is not None for r in rows)
            print(f"\nsurvey interrupted: {done} of {len(sets)} rows are saved in {store.dir}; the same command "
                  "computes the rest", file=sys.stderr)  # fmt: skip
            raise
    return engine, time.perf_counter() - t0


def run(args: argparse.Namespace) -> int:
    """``quake survey``: sets -> rows (reused or computed on Dask) -> survey.csv, survey.json, plots."""
    from capaman_opt.io import catalogue as cat
    from capaman_opt.io import survey_problem

    t_start = time.perf_counter()
    if args.workers is not None and args.workers < 0:
        raise InputError(f"--workers: expected 0 (this process) or a number of worker processes, got {args.workers}")
    prob = survey_problem.read(args.problem) if args.problem else None
    sets = _sets(args, prob)
    spec = _spec(args, prob)
    limits, problem_dict, pname = _problem(spec)
    _validate(spec, sets)
    name = f"{pname}" if pname else re.sub(r"[^A-Za-z0-9_.\-]+", "_", f"{sets[0].id}_survey")
    d = out_dir(args.out, name)
    store = cat.RowStore(d)
    hashes = {f: cat.file_hash(f) for s in sets for f in s.files}
    keys = [cat.row_key(spec, s, hashes) for s in sets]
    rows: list[dict | None] = [store.load(k, spec.key) for k in keys]
    reused = [r is not None for r in rows]
    todo = [i for i, r in enumerate(rows) if r is None]
    engine: dict = {"kind": None, "workers": 0, "address": None}
    wall = 0.0
    if todo:
        engine, wall = _compute(args, spec, sets, todo, keys, rows, store,
                                sum(r is not None and r.get("status") != "ok" for r in rows))  # fmt: skip
    else:
        print(f"survey: all {len(sets)} rows found in {store.dir} (same arguments and files)", file=sys.stderr)
    done = [r for r in rows if r is not None]
    doc = _document(args, spec, sets, done, keys, reused, limits, problem_dict, engine, wall, len(todo))
    doc["totals"]["elapsed_s"] = time.perf_counter() - t_start
    _write(d, done, doc, limits)
    _print(done, doc, d)
    return 0 if doc["totals"]["checked"] else 3


def _document(args: argparse.Namespace, spec: RunSpec, sets: list, rows: list[dict], keys: list[str],
              reused: list[bool], limits: Limits, problem: dict | None, engine: dict, wall: float,
              computed: int) -> dict:  # fmt: skip
    from capaman_opt.io import export
    from capaman_opt.survey import sizing
    from capaman_opt.survey.sets import COLUMNS

    ok = [r for r in rows if r.get("status") == "ok"]
    first = ok[0] if ok else {}
    comp_s = sum(float(r.get("elapsed_s") or 0.0) for r, re_ in zip(rows, reused, strict=True) if not re_)
    return {
        "survey": {
            "problem_file": spec.problem_file,
            "catalogue": args.catalogue,
            "records": list(args.records or []),
            "options": dict(spec.cli),
            "run_key": spec.key,
            "sets": len(sets),
            "engine": engine,
        },
        "problem": problem,
        "limits_used": limits.to_file_dict(),
        "versions": export.versions(),
        "columns": COLUMNS,
        "rows": [
            {
                "set": r["set"],
                "record": r["record"],
                "status": r.get("status"),
                "error": r.get("error"),
                "feasible": r.get("feasible"),
                "elapsed_s": r.get("elapsed_s"),
                "worker": r.get("worker"),
                "reused": re_,
                "row_file": f"rows/{k}.json",
                "details": r.get("details"),
            }  # fmt: skip
            for r, k, re_ in zip(rows, keys, reused, strict=True)
        ],
        "totals": {
            "sets": len(rows),
            "checked": len(ok),
            "failed": sum(r.get("status") == "failed" for r in rows),
            "killed": sum(r.get("status") == "killed" for r in rows),
            "feasible": sum(r.get("feasible") is True for r in ok),
            "feasible_any_motor": sum(r.get("feasible_any_motor") is True for r in ok),
            "reused": sum(reused),
            "computed": computed,
            "compute_wall_s": wall,
            "task_s": comp_s,
            "sets_per_min": 60.0 * computed / wall if wall > 0 and computed else None,
        },
        "sizing": sizing.motor_sizing(rows, limits, first.get("length_scale"), first.get("time_scale")),
    }


def _write(d: Path, rows: list[dict], doc: dict, limits: Limits) -> None:
    from capaman_opt.io import catalogue as cat
    from capaman_opt.io import export
    from capaman_opt.io.result_dir import result_dir
    from capaman_opt.plots import survey as plots

    sz = doc["sizing"]
    title = f"{len(rows)} sets, L = {_g(sz['length_scale'])}, T = {_g(sz['time_scale'])}"
    figs = {
        "survey_scale.png": lambda: plots.scale_vs_peaks(rows, title),
        "survey_demands.png": lambda: plots.demands(rows, limits, title),
        "survey_motor.png": lambda: plots.share_vs_torque(sz, title),
    }
    # The final files are one result; rows/ (the resume store, written as each set finished) stays outside it.
    with result_dir(d) as staged:
        for fname, draw in figs.items():
            export.save_figure(staged / fname, draw)
        cat.write_survey_csv(staged / "survey.csv", rows)
        doc["files"] = ["survey.csv", "survey.json", *figs, "rows/"]
        cat.write_survey_json(staged / "survey.json", doc)


def _g(v: Any) -> str:
    return "-" if v is None else (f"{v:.4g}" if isinstance(v, float) else str(v))


def _print(rows: list[dict], doc: dict, d: Path) -> None:
    t = doc["totals"]
    print(f"survey: {t['sets']} sets, {t['checked']} checked ({t['feasible']} feasible), {t['failed']} failed, "
          f"{t['killed']} killed; {t['reused']} reused, {t['computed']} computed")  # fmt: skip
    print(f"  {'set':<28}{'feasible':>9}{'max L':>9}{'binding':>13}{'min T':>9}{'peak tau':>10}  error")
    for r in rows:
        feas = "-" if r.get("feasible") is None else ("yes" if r["feasible"] else "no")
        err = (r.get("error") or "")[:70]
        print(f"  {r['set'][:27]:<28}{feas:>9}{_g(r.get('max_length_scale')):>9}{(r.get('binding_limit') or '-'):>13}"
              f"{_g(r.get('min_time_scale')):>9}{_g(r.get('peak_torque_Nm')):>10}  {err}")  # fmt: skip
    sz = doc["sizing"]
    for key, label in (("torque_Nm", "motor torque (N m)"), ("speed_degps", "crank speed (deg/s)"),
                       ("stall_torque_Nm", "stall torque (N m)")):  # fmt: skip
        e = sz.get(key)
        if e is None:
            continue
        least = ", ".join(f"{k} {_g(v)}" for k, v in e["least"].items())
        print(
            f"  least {label} for a share feasible at L = {_g(sz['length_scale'])}: {least} "
            f"(now {_g(e['limit_now'])}; {e['candidates']} of {sz['sets_checked']} sets need only this)"
        )
    print(f"  wrote {d}/: {', '.join(doc['files'])}")
