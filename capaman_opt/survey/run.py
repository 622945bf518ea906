"""A whole ``quake survey`` as library calls: parsed inputs in, rows and the survey document out.

``prepare`` resolves the record sets, the run's key, the limits and the output's name, and reads
the first readable set as a task would (a bad option or problem table stops there);
``compute`` runs the missing sets on Dask (``engine``), each row stored as it arrives;
``finish`` builds the document (``survey.json``) with the motor sizing (``sizing``). The engine
itself stays in ``engine``; the files are written by the verb (``io.catalogue``).
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from capaman_opt.errors import InputError
from capaman_opt.io import catalogue as cat
from capaman_opt.io.survey_problem import SurveyProblem
from capaman_opt.limits import Limits
from capaman_opt.survey.sets import COLUMNS, Component, FileInfo, RecordSet, RunSpec, group_sets, set_name, unique_id


@dataclass(frozen=True)
class SurveyInputs:
    """What the verb parsed: RECORDS, --catalogue, --group, --units, the record options, the problem."""

    records: list[str]
    catalogue: str | None
    group: str | None
    options: dict
    problem: SurveyProblem | None = None
    workers: int | None = None
    scheduler: str | None = None


@dataclass
class Survey:
    """A prepared survey: its sets and run key, the limits checked, and the rows found or computed.

    ``rows[i]`` is set ``i``'s row (None until computed), ``reused[i]`` whether it came from the
    store; ``engine`` and ``wall_s`` describe the computation (none when every row was reused).
    """

    inputs: SurveyInputs
    sets: list[RecordSet]
    spec: RunSpec
    limits: Limits
    problem: dict | None
    name: str
    store: cat.RowStore | None = None
    keys: list[str] = field(default_factory=list)
    rows: list[dict | None] = field(default_factory=list)
    reused: list[bool] = field(default_factory=list)
    engine: dict = field(default_factory=lambda: {"kind": None, "workers": 0, "address": None})
    wall_s: float = 0.0
    computed: int = 0
    found: dict = field(default_factory=dict)  # PEER reports, companions (VT2/DT2) and skipped files
    hashes: dict[str, str] = field(default_factory=dict)  # file -> SHA-256, read once (sets, row keys)

    @property
    def todo(self) -> list[int]:
        """The sets whose rows are still missing."""
        return [i for i, r in enumerate(self.rows) if r is None]

    def attach(self, d: Path) -> None:
        """Open the row store in ``d``: the rows of an earlier run with the same key and files are reused."""
        self.store = cat.RowStore(d)
        hashes = {f: self.hashes.get(f) or cat.file_hash(f) for s in self.sets for f in s.files}
        self.keys = [cat.row_key(self.spec, s, hashes) for s in self.sets]
        self.rows = [self.store.load(k, self.spec.key) for k in self.keys]
        self.reused = [r is not None for r in self.rows]


def _sets(inp: SurveyInputs, hashes: dict[str, str]) -> tuple[list[RecordSet], cat.Download]:
    """The record sets: RECORDS or --catalogue, else the problem's [survey] catalogue / records, [quake] records."""
    prob = inp.problem
    group = inp.group or (prob.group if prob else None) or "station"
    sets: list[RecordSet] = []
    if inp.catalogue:
        sets += cat.read_catalogue(inp.catalogue)
    dl = cat.expand(inp.records) if inp.records else cat.Download()
    if not inp.catalogue and not inp.records and prob is not None:
        if prob.catalogue is not None:
            sets += cat.read_catalogue(prob.catalogue)
        elif prob.records or prob.quake_records:
            dl = cat.expand(prob.records or prob.quake_records)
    sets += _download_sets(dl, group, inp.options["units"], hashes)
    if not sets:
        where = " ".join(inp.records) if inp.records else "the problem's [survey] / [quake] records"
        raise InputError(
            f"no record files found in {where}" if (inp.records or prob) else
            "no RECORDS given: name record files, folders or globs, or give --catalogue or --problem"
        )  # fmt: skip
    ids = [s.id for s in sets]
    dup = next((i for i in ids if ids.count(i) > 1), None)
    if dup is not None:
        raise InputError(f"set id {dup!r} is declared twice (a catalogue and files, or two catalogues)")
    return sets, dl


def _download_sets(dl: cat.Download, group: str, units: str | None, hashes: dict[str, str]) -> list[RecordSet]:
    """The record sets of what the paths held: PEER's sets as its search reports list them (each file the
    one beside its report), then the other records grouped by header (``group_sets``); a set found twice
    (two downloads merged, the same files) is one set. ``hashes`` gains each file's SHA-256."""
    from capaman_opt.io.peer_search import read_search_results

    by_name: dict[str, list[tuple[str, str]]] = {}
    for rec in sorted(dl.records):
        by_name.setdefault(Path(rec[0]).name, []).append(rec)
    taken: set[str] = set()
    sets, claimed = [], set()
    for full, shown in sorted(dl.reports):
        for e in read_search_results(full):
            files, notes = [], [f"PEER lists no {m} component" for m in e.missing]
            for f in e.files:
                cands = by_name.get(f, [])
                near = [c for c in cands if Path(c[0]).parent == Path(full).parent]
                files.append((near or cands or [(str(Path(full).parent / f), str(Path(shown).parent / f))])[0])
            claimed.update(files)
            name = unique_id(set_name([s_ for _, s_ in files]), taken)
            meta = tuple((k, v) for k, v in e.meta.items() if v is not None)
            comps = tuple(Component(f, s_) for f, s_ in files)
            sets.append(RecordSet(name, comps, origin=f"{shown}:{e.line}", meta=meta, notes=tuple(notes)))
    rest = [r for r in dl.records if r not in claimed]
    if rest:
        # grouping by station reads each file's header on the client; one set per file needs no reading
        infos = cat.file_infos(rest, units) if group == "station" else [FileInfo(f, s_) for f, s_ in rest]
        sets += group_sets(infos, group, taken)
    for f in {f for st in sets for f in st.files} - hashes.keys():
        hashes[f] = cat.file_hash(f)
    seen: set[tuple[str, ...]] = set()
    out = []
    for st in sets:  # the same files (by content) twice: one set, the first
        key = tuple(sorted(hashes[f] for f in st.files))
        if key in seen and "missing" not in key:
            continue
        seen.add(key)
        out.append(st)
    return out


def _spec(inp: SurveyInputs) -> RunSpec:
    from capaman_opt import __version__
    from capaman_opt.quake import ground

    opts, prob = inp.options, inp.problem
    if opts["axes"]:
        items = [a.strip() for a in opts["axes"].split(",")]
        ground.parse_axes(items, len(items))  # a malformed --axes is everyone's error, not a row's
    key = cat.run_key({**opts, "problem_text": prob.text if prob else None}, __version__)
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
            own = e.file in s.files or any(c.file in msg or c.shown in msg for c in s.components)
            if own or e.key in ("axes", "--axes"):
                continue  # this set's own files, or --axes that do not fit this set: its row will say so
            setup = survey_task.worker_setup(spec)
            raise InputError(survey_task.relabel(msg, setup, spec, s)) from None


def prepare(inp: SurveyInputs) -> Survey:
    """Resolve and validate a survey (raises InputError for exit 2); no row is read or computed yet."""
    if inp.workers is not None and inp.workers < 0:
        raise InputError(f"--workers: expected 0 (this process) or a number of worker processes, got {inp.workers}")
    hashes: dict[str, str] = {}
    sets, dl = _sets(inp, hashes)
    spec = _spec(inp)
    limits, problem, pname = _problem(spec)
    _validate(spec, sets)
    name = f"{pname}" if pname else re.sub(r"[^A-Za-z0-9_.\-]+", "_", f"{sets[0].id}_survey")
    found = {"reports": [sh for _, sh in dl.reports], "companions": len(dl.companions), "skipped": dl.skipped}
    return Survey(inp, sets, spec, limits, problem, name, found=found, hashes=hashes)


def _engine(client: Any, inp: SurveyInputs) -> dict:
    try:
        n = len(client.scheduler_info().get("workers", {}))
    except Exception:  # informational only
        n = None
    kind = "scheduler" if inp.scheduler else ("in-process" if inp.workers == 0 else "LocalCluster")
    return {"kind": kind, "address": inp.scheduler or str(getattr(client.scheduler, "address", "")), "workers": n}


def compute(sv_: Survey, progress: Callable[[Any], None], say: Callable[[str], None]) -> None:
    """Run the missing sets on Dask; each row is stored as it arrives. ``say`` hears the engine's
    one-line summaries (and, on Ctrl-C, where the saved rows are), ``progress`` the engine's progress events."""
    from capaman_opt.survey import engine as sv

    todo = sv_.todo
    if not todo:
        say(f"survey: all {len(sv_.sets)} rows found in {sv_.store.dir} (same arguments and files)")
        return
    reused_errors = sum(r is not None and r.get("status") != "ok" for r in sv_.rows)
    t0 = time.perf_counter()

    def on_row(i: int, row: dict) -> None:
        sv_.rows[i] = row
        if row.get("status") in ("ok", "failed", "killed"):
            sv_.store.save(sv_.keys[i], sv_.spec.key, row)

    with sv.dask_client(sv_.inputs.workers, sv_.inputs.scheduler) as client:
        sv_.engine = _engine(client, sv_.inputs)
        say(f"survey: {len(sv_.sets)} sets, {len(sv_.sets) - len(todo)} reused, {len(todo)} to check on "
            f"{sv_.engine['workers']} worker(s) ({sv_.engine['kind']})")  # fmt: skip
        try:
            sv.run_survey(client, sv_.spec, sv_.sets, todo, on_row, progress, reused_errors=reused_errors)
        except KeyboardInterrupt:
            done = sum(r is not None for r in sv_.rows)
            say(f"\nsurvey interrupted: {done} of {len(sv_.sets)} rows are saved in {sv_.store.dir}; the same "
                "command computes the rest")  # fmt: skip
            raise
    sv_.wall_s, sv_.computed = time.perf_counter() - t0, len(todo)


@dataclass
class SurveyResult:
    """The finished survey: its rows (in set order) and the document of ``survey.json``."""

    rows: list[dict]
    doc: dict
    limits: Limits

    @property
    def exit_code(self) -> int:
        """0 when a set could be checked, 3 when every row is an error."""
        return 0 if self.doc["totals"]["checked"] else 3

    @property
    def title(self) -> str:
        """The figures' title."""
        sz = self.doc["sizing"]
        return f"{len(self.rows)} record sets, L = {_g(sz['length_scale'])}, T = {_g(sz['time_scale'])}"

    def lines(self, d: Path) -> list[str]:
        """The summary printed on stdout: totals, one line per set, the least motor, what was written."""
        t, sz = self.doc["totals"], self.doc["sizing"]
        out = [f"survey: {t['sets']} sets, {t['checked']} checked ({t['feasible']} feasible), {t['failed']} failed, "
               f"{t['killed']} killed; {t['reused']} reused, {t['computed']} computed",
               f"  checked: {self.limits.summary()}",  # fmt: skip
               f"  {'set':<28}{'feasible':>9}{'max L':>9}{'binding':>13}{'min T':>9}{'peak tau':>10}  error"]
        for r in self.rows:
            feas = "-" if r.get("feasible") is None else ("yes" if r["feasible"] else "no")
            ml = _g(r.get("max_length_scale"))
            ml = f"≥ {ml}" if r.get("max_length_scale_is_bound") else ml  # the search's bound, not an answer
            out.append(f"  {r['set'][:27]:<28}{feas:>9}{ml:>9}"
                       f"{(r.get('binding_limit') or '-'):>13}{_g(r.get('min_time_scale')):>9}"
                       f"{_g(r.get('peak_torque_Nm')):>10}  {(r.get('error') or '')[:70]}")  # fmt: skip
        labels = (("torque_Nm", "motor torque (N m)"), ("continuous_torque_Nm", "continuous torque (N m)"),
                  ("speed_degps", "crank speed (deg/s)"), ("stall_torque_Nm", "stall torque (N m)"))  # fmt: skip
        for key, label in labels:
            e = sz.get(key)
            if e is None:
                continue
            least = ", ".join(f"{k} {_g(v)}" for k, v in e["least"].items())
            out.append(f"  least {label} for a share feasible at L = {_g(sz['length_scale'])}: {least} "
                       f"({'now ' + _g(e['limit_now']) if e['limit_now'] is not None else 'none set now'}; "
                       f"{e['candidates']} of {sz['sets_checked']} sets need only this)")
        if any(r.get("max_length_scale_is_bound") for r in self.rows):
            out.append("  ≥: feasible at the search's bound (max L 10): the record allows at least this scale")
        return [*out, f"  wrote {d}/: {', '.join(self.doc['files'])}"]


def _g(v: Any) -> str:
    return "-" if v is None else (f"{v:.4g}" if isinstance(v, float) else str(v))


def _row_entry(r: dict, key: str, reused: bool) -> dict:
    return {"set": r["set"], "record": r["record"], "status": r.get("status"), "error": r.get("error"),
            "feasible": r.get("feasible"), "elapsed_s": r.get("elapsed_s"), "worker": r.get("worker"),
            "reused": reused, "row_file": f"rows/{key}.json", "details": r.get("details")}  # fmt: skip


def _totals(sv_: Survey, rows: list[dict], reused: list[bool]) -> dict:
    ok = [r for r in rows if r.get("status") == "ok"]
    wall, computed = sv_.wall_s, sv_.computed
    return {
        "sets": len(rows), "checked": len(ok),
        "failed": sum(r.get("status") == "failed" for r in rows),
        "killed": sum(r.get("status") == "killed" for r in rows),
        "feasible": sum(r.get("feasible") is True for r in ok),
        "feasible_any_motor": sum(r.get("feasible_any_motor") is True for r in ok),
        "reused": sum(reused), "computed": computed, "compute_wall_s": wall,
        "task_s": sum(float(r.get("elapsed_s") or 0.0) for r, re_ in zip(rows, reused, strict=True) if not re_),
        "sets_per_min": 60.0 * computed / wall if wall > 0 and computed else None,
    }  # fmt: skip


def finish(sv_: Survey, t_start: float) -> SurveyResult:
    """The survey document of the rows found (problem, versions, rows, totals, motor sizing)."""
    from capaman_opt.io import export
    from capaman_opt.survey import sizing

    done = [(r, k, re_) for r, k, re_ in zip(sv_.rows, sv_.keys, sv_.reused, strict=True) if r is not None]
    rows, keys, reused = [x[0] for x in done], [x[1] for x in done], [x[2] for x in done]
    first = next((r for r in rows if r.get("status") == "ok"), {})
    inp, spec = sv_.inputs, sv_.spec
    doc = {
        "survey": {"problem_file": spec.problem_file, "catalogue": inp.catalogue, "records": list(inp.records),
                   "options": dict(spec.cli), "run_key": spec.key, "sets": len(sv_.sets), "engine": sv_.engine,
                   "found": sv_.found},
        "problem": sv_.problem,
        "limits_used": sv_.limits.to_file_dict(),
        "versions": export.versions(),
        "columns": COLUMNS,
        "rows": [_row_entry(r, k, re_) for r, k, re_ in zip(rows, keys, reused, strict=True)],
        "totals": _totals(sv_, rows, reused),
        "sizing": sizing.motor_sizing(rows, sv_.limits, first.get("length_scale"), first.get("time_scale")),
    }  # fmt: skip
    doc["totals"]["elapsed_s"] = time.perf_counter() - t_start
    return SurveyResult(rows, doc, sv_.limits)


def found_lines(sv_: Survey) -> list[str]:
    """What the paths held besides the records, said once: PEER's reports, companions, skipped files."""
    f, out = sv_.found, []
    if f.get("reports"):
        out.append(f"survey: PEER's search report(s) {', '.join(f['reports'])}: its record sets and catalogue columns")
    if f.get("companions"):
        out.append(f"survey: {f['companions']} PEER velocity/displacement files (VT2, DT2) beside the records: "
                   "companions, not rows")  # fmt: skip
    if f.get("skipped"):
        names = ", ".join(f["skipped"][:5]) + (f" and {len(f['skipped']) - 5} more" if len(f["skipped"]) > 5 else "")
        out.append(f"survey: skipped {len(f['skipped'])} file(s) that are not records: {names}")
    return out
