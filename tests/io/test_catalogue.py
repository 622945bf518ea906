"""Survey inputs and files: the catalogue CSV, record paths and sets, run and row keys, the rows folder, survey.csv."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from testdata import PROBLEMS, RECORDS

from capaman_opt.errors import InputError
from capaman_opt.io import catalogue as cat
from capaman_opt.io import problem_file, survey_problem
from capaman_opt.survey.sets import Component, RecordSet, RunSpec, event_station, group_sets

ELC = RECORDS / "RSN6_IMPVALL.I_I-ELC180.AT2"


def _write(p: Path, text: str) -> Path:
    p.write_text(text, encoding="utf-8")
    return p


# --------------------------------------------------------------------------- catalogue
def test_catalogue_sets_in_order_with_paths_relative_to_the_catalogue(tmp_path: Path) -> None:
    rec = tmp_path / "recs"
    rec.mkdir()
    for f in ("RSN6_IMPVALL.I_I-ELC180.AT2", "RSN6_IMPVALL.I_I-ELC-UP.AT2", "ce89486SampleInput.v2"):
        shutil.copy(RECORDS / f, rec / f)
    c = _write(tmp_path / "c.csv", (
        "# a comment\n"
        "Set, File , Axis,component,notes\n"
        "b,recs/RSN6_IMPVALL.I_I-ELC180.AT2,x,,ignored\n"
        "\n"
        "a,recs/RSN6_IMPVALL.I_I-ELC-UP.AT2,,\n"
        "b,recs/RSN6_IMPVALL.I_I-ELC-UP.AT2,z,\n"
        "f,recs/ce89486SampleInput.v2,x;y;-,\n"
        "g,recs/ce89486SampleInput.v2,x,90 Deg\n"
    ))  # fmt: skip
    sets = cat.read_catalogue(c)
    assert [s.id for s in sets] == ["b", "a", "f", "g"]
    b = sets[0]
    assert [Path(x.file) for x in b.components] == [(rec / "RSN6_IMPVALL.I_I-ELC180.AT2").resolve(),
                                                    (rec / "RSN6_IMPVALL.I_I-ELC-UP.AT2").resolve()]  # fmt: skip
    assert [x.axes for x in b.components] == [("x",), ("z",)]
    assert b.record == "recs/RSN6_IMPVALL.I_I-ELC180.AT2;recs/RSN6_IMPVALL.I_I-ELC-UP.AT2"
    assert sets[1].components[0].axes == ()  # default axes by component name
    assert sets[2].components[0].axes == ("x", "y", "-")
    assert sets[3].components[0].channel == "90 Deg"


@pytest.mark.parametrize(
    "body, line, words",
    [
        ("set,file\na,x.AT2\n", 1, "missing column 'axis'"),
        ("set,file,axis\n,x.AT2,x\n", 2, "empty set"),
        ("set,file,axis\na,,x\n", 2, "empty file"),
        ("set,file,axis\na,x.AT2,w\n", 2, "unknown axis 'w'"),
        ("set,file,axis\na,x.AT2,x\na,y.AT2,\n", 3, "some rows and not others"),
        ("set,file,axis\na,x.AT2,x\na,y.AT2,x\n", 3, "two components to x"),
        ("set,file,axis\na,x.AT2,x\na,x.AT2,y\n", 3, "twice"),
        ("set,file,axis\na,x.AT2,-\n", 2, "no component to an axis"),
        ("set,file,axis\n", 1, "lists no record file"),
        ("# only a comment\n", None, "header row"),
    ],
)
def test_a_malformed_catalogue_is_refused_with_file_and_line(tmp_path: Path, body: str, line, words: str) -> None:
    c = _write(tmp_path / "cat.csv", body)
    with pytest.raises(InputError) as e:
        cat.read_catalogue(c)
    assert words in str(e.value)
    assert e.value.file == str(c) and e.value.line == line
    if line:
        assert f"{c}:{line}:" in str(e.value)


def test_a_missing_catalogue_is_an_input_error(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="no such catalogue"):
        cat.read_catalogue(tmp_path / "none.csv")


# --------------------------------------------------------------------------- record paths and sets
def test_folders_and_globs_take_record_files_only_and_files_as_given(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    d = tmp_path / "d"
    d.mkdir()
    for n in ("a.AT2", "b.DT2", "c.v2", "README.md", ".hidden.AT2"):
        (d / n).write_text("x")
    dl = cat.expand(["d"])
    assert [shown for _, shown in dl.records] == ["d/a.AT2", "d/c.v2"]
    assert dl.companions == ["d/b.DT2"] and dl.skipped == ["d/README.md"]  # the DT2: a companion, never a row
    assert [s for _, s in cat.expand(["d/*"]).records] == ["d/a.AT2", "d/c.v2"]
    # a named file is taken whatever its name, a missing one kept (its row will say so), duplicates once
    assert [s for _, s in cat.expand(["d/README.md", "nope.AT2", "d/a.AT2", "d"]).records] == [
        "d/README.md", "nope.AT2", "d/a.AT2", "d/c.v2"]  # fmt: skip


@pytest.mark.parametrize(
    "desc, comp, event, station",
    [
        ("Imperial Valley-02, 5/19/1940, El Centro Array #9, UP", "UP", "Imperial Valley-02", "El Centro Array #9"),
        ("BORREGO MOUNTAIN 04/09/68 0230, EL CENTRO ARRAY #9, 180 (USGS STATION 117)", "180", "BORREGO MOUNTAIN",
         "EL CENTRO ARRAY #9"),
        ("LAZIO-ABRUZZO EQ, 05/07/84, 17:50, ROCCAMONFINA,  NS", "NS", "LAZIO-ABRUZZO EQ", "ROCCAMONFINA"),
        ("Rcrd of Tue Dec 20, 2022 02:34:01.0 PST, Fortuna - 701 S. Fortuna Blvd.", "180 Deg",
         "Tue Dec 20, 2022 02:34:01.0 PST", "Fortuna - 701 S. Fortuna Blvd."),
        ("Data for El Centro 1940 North South Component (Peknold Version)", "NS", "", ""),
        ("Orig PEER filename = IMPVALL/H-EMO_233_FN.acc, Scale factor = 2.4072", "FN", "", ""),
        ("", "", "", ""),
    ],
)  # fmt: skip
def test_event_and_station_from_the_header(desc: str, comp: str, event: str, station: str) -> None:
    assert event_station(desc, comp) == (event, station)


def test_files_group_by_folder_event_and_station() -> None:
    files = cat.expand([str(RECORDS)]).records
    sets = group_sets(cat.file_infos(files))
    by_id = {s.id: s for s in sets}
    # El Centro's three components form one set; the V2's three channels are one file; DT2 files are companions
    assert [Path(c.file).name for c in by_id["RSN6_IMPVALL.I_I-ELC"].components] == [
        "RSN6_IMPVALL.I_I-ELC-UP.AT2", "RSN6_IMPVALL.I_I-ELC180.AT2", "RSN6_IMPVALL.I_I-ELC270.AT2"]  # fmt: skip
    assert {"ce89486SampleInput", "elCentro"} <= set(by_id)
    assert len(sets) == 7 and len({s.id for s in sets}) == 7
    assert len(group_sets(cat.file_infos(files), by="file")) == 9


# --------------------------------------------------------------------------- keys and rows
def test_the_run_key_changes_with_every_argument_and_the_version() -> None:
    base = {"problem_text": "a", "length_scale": "0.1", "time_scale": None, "axes": None, "no_search": False}
    k0 = cat.run_key(base, "1")
    assert cat.run_key(dict(base), "1") == k0
    for change in ({"problem_text": "b"}, {"length_scale": "0.2"}, {"time_scale": "0.5"}, {"axes": "x"},
                   {"no_search": True}):  # fmt: skip
        assert cat.run_key({**base, **change}, "1") != k0, change
    assert cat.run_key(base, "2") != k0


def test_a_row_key_changes_with_the_set_and_the_file_content(tmp_path: Path) -> None:
    f = tmp_path / "r.AT2"
    shutil.copy(ELC, f)
    spec = RunSpec(key="k")
    s = RecordSet("s", (Component(str(f), "r.AT2", None, ("x",)),))
    k0 = cat.row_key(spec, s, {str(f): cat.file_hash(str(f))})
    assert cat.row_key(spec, s, {str(f): cat.file_hash(str(f))}) == k0
    assert cat.row_key(RunSpec(key="k2"), s, {str(f): cat.file_hash(str(f))}) != k0
    assert cat.row_key(spec, RecordSet("s", (Component(str(f), "r.AT2", None, ("y",)),)), {}) != k0
    f.write_bytes(f.read_bytes() + b"\n")
    assert cat.row_key(spec, s, {str(f): cat.file_hash(str(f))}) != k0
    assert cat.file_hash(str(tmp_path / "none")) == "missing"


def test_the_rows_folder_gives_back_only_this_runs_answers(tmp_path: Path) -> None:
    store = cat.RowStore(tmp_path)
    ok = {"set": "a", "status": "ok", "feasible": True}
    store.save("k1", "run", ok)
    assert store.load("k1", "run") == ok
    assert store.load("k1", "other run") is None
    assert store.load("k2", "run") is None
    store.save("k3", "run", {"set": "b", "status": "failed", "error_kind": "input", "error": "bad file"})
    assert store.load("k3", "run")["error"] == "bad file"
    # an exception or a killed worker may not recur: computed again
    store.save("k4", "run", {"set": "c", "status": "failed", "error_kind": "exception"})
    store.save("k5", "run", {"set": "d", "status": "killed", "error_kind": "killed"})
    assert store.load("k4", "run") is None and store.load("k5", "run") is None
    (store.dir / "k6.json").write_text("{ half a row")
    assert store.load("k6", "run") is None
    assert not list(store.dir.glob(".*"))  # atomic writes leave no temporary file behind


def test_survey_csv_cells(tmp_path: Path) -> None:
    rows = [
        {"record": "a.AT2", "set": "a", "feasible": True, "max_length_scale": 0.1 + 0.2, "error": None},
        {"record": "b.AT2", "set": "b", "feasible": False, "max_length_scale": float("nan"), "error": "x, y"},
    ]
    cat.write_survey_csv(tmp_path / "s.csv", rows, ("record", "set", "feasible", "max_length_scale", "error"))
    text = (tmp_path / "s.csv").read_text()
    assert text.splitlines() == ["record,set,feasible,max_length_scale,error", "a.AT2,a,true,0.30000000000000004,",
                                 'b.AT2,b,false,,"x, y"']  # fmt: skip
    back = cat.read_survey_csv(tmp_path / "s.csv")
    assert back[1]["error"] == "x, y" and float(back[0]["max_length_scale"]) == 0.1 + 0.2


# --------------------------------------------------------------------------- the [survey] table
def test_the_survey_table_is_read_and_the_quake_reader_takes_the_rest() -> None:
    p = survey_problem.read(PROBLEMS / "survey_catalogue.toml")
    assert p.catalogue == PROBLEMS / "survey_catalogue.csv"
    assert len(cat.read_catalogue(p.catalogue)) == 5
    # the same file is a valid problem for the quake reader: [survey] is a table of the format
    prob = problem_file.loads(p.text, p.path)
    assert prob.limits is not None and prob.has("survey")


def test_a_bad_survey_table_names_file_line_and_key(tmp_path: Path) -> None:
    p = _write(tmp_path / "p.toml", 'name = "p"\n[survey]\ncatalog = "c.csv"\n[limits]\ntorque_Nm = 1.0\n')
    with pytest.raises(InputError) as e:
        survey_problem.read(p)
    assert "catalog" in str(e.value) and "catalogue" in str(e.value) and e.value.line == 3
    # dotted keys are the same table
    p = _write(tmp_path / "q.toml", 'name = "q"\nsurvey.catalogue = "c.csv"\n')
    assert survey_problem.read(p).catalogue == tmp_path / "c.csv"
