"""A home pose does not depend on what the process chose before: after any sequence of other sets, through
the check's own path (rooms in a bounded memory cache and on disk), the home of a set is the one a fresh
process chooses, bit for bit. The reference is a fresh process's ``choose_home`` with nothing solved before.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from testdata import ROOT

from capaman_opt.caching import PerModel
from capaman_opt.io import rooms
from capaman_opt.model.model import Model
from capaman_opt.quake import home
from capaman_opt.quake.defaults import DEFAULT_LIMITS

SETS = [
    (("x",), {"x": 0.3}),
    (("z",), {"z": 0.02}),
    (("y",), {"y": 0.1}),
    (("x", "y"), {"x": 0.2, "y": 0.05}),
    (("x", "z"), {"x": 0.1, "z": 0.04}),
    (("x", "y", "z"), {"x": 0.11, "y": 0.25, "z": 0.03}),
    (("x", "y", "z"), {"x": 0.5, "y": 0.02, "z": 0.01}),
    (("y", "z"), {"y": 0.07, "z": 0.07}),
]

_FRESH = """
import json, sys
from capaman_opt.caching import PerModel
from capaman_opt.model.model import Model
from capaman_opt.quake import home
from capaman_opt.quake.defaults import DEFAULT_LIMITS
sets = json.loads(sys.argv[1])
out = []
for axes, demand in sets:  # each in a process of its own would be slower and no fresher: nothing is cached yet
    home._ROOMS = PerModel(home.ROOM_CACHE_SIZE)
    h = home.choose_home(Model(), DEFAULT_LIMITS, axes, demand)
    out.append({"alpha": [a.hex() for a in h.alpha.tolist()],
                "room": {a: {k: v.hex() for k, v in r.items()} for a, r in h.room.items()}})
print(json.dumps(out))
"""


@pytest.fixture(scope="module")
def fresh_homes() -> list[dict]:
    """The home of each of SETS chosen in a fresh process, with nothing solved before it."""
    res = subprocess.run([sys.executable, "-c", _FRESH, json.dumps(SETS)], capture_output=True, text=True,
                         check=True, cwd=ROOT)  # fmt: skip
    return json.loads(res.stdout.strip().splitlines()[-1])


class _Motion:
    """What ``resolve_home`` asks of a record: its axes and its peak displacements."""

    def __init__(self, axes: tuple[str, ...], demand: dict[str, float]) -> None:
        self.axes = list(axes)
        self._demand = demand

    def peaks(self) -> dict[str, dict[str, float]]:
        return {a: {"disp_m": self._demand[a], "vel_mps": 1.0, "accel_mps2": 1.0} for a in self.axes}


@pytest.fixture(scope="module")
def shared_model() -> Model:
    """A model whose Functions are compiled (and loaded) now, in the session's cache: the tests below move
    the disk cache to a folder of their own, where they would otherwise be compiled again."""
    m = Model()
    home.choose_home(m, DEFAULT_LIMITS, ["x", "y", "z"], {"x": 0.1, "y": 0.1, "z": 0.1})
    home._ROOMS.of(m).clear()
    return m


@pytest.fixture(scope="module")
def rooms_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One disk cache for every example: what earlier examples stored there meets the later ones."""
    return tmp_path_factory.mktemp("rooms_seq")


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(before=st.lists(st.integers(0, len(SETS) - 1), min_size=1, max_size=5), which=st.integers(0, len(SETS) - 1),
       room_cache=st.sampled_from([16, 64, 300, 2048]))  # fmt: skip
def test_a_home_does_not_depend_on_the_sets_chosen_before(
    before: list[int], which: int, room_cache: int, fresh_homes: list[dict], shared_model: Model,
    rooms_folder: Path, monkeypatch: pytest.MonkeyPatch,
) -> None:  # fmt: skip
    """Any sequence of other sets, through the check's own path (rooms in memory, bounded, and on
    disk), with a cache small enough to evict what a search is using: the same home, bit for bit."""
    monkeypatch.setattr(home, "_ROOMS", PerModel(room_cache))
    monkeypatch.setenv("CAPAMAN_OPT_CACHE", str(rooms_folder))
    for i in [*before, which]:
        axes, demand = SETS[i]
        h = rooms.resolve_home(_Motion(axes, demand), shared_model, DEFAULT_LIMITS, None)
    ref = fresh_homes[which]
    assert [a.hex() for a in h.alpha.tolist()] == ref["alpha"]
    assert {a: {k: v.hex() for k, v in r.items()} for a, r in h.room.items()} == ref["room"]


def test_rooms_found_in_the_cache_stay_the_answer_when_new_rooms_evict_them(
    shared_model: Model, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The bug the property test found first: a full cache, one known ray and one new ray in a call."""
    monkeypatch.setattr(home, "_ROOMS", PerModel(4))
    r1, r2 = (home.Ray((a, a, a), "x", 1.0) for a in (math.radians(60), math.radians(61)))
    alone = home.axis_rooms(shared_model, DEFAULT_LIMITS, [r1, r2])
    home._ROOMS.of(shared_model).clear()
    first = home.axis_rooms(shared_model, DEFAULT_LIMITS, [r1])
    fill = [home.Ray((a, a, a), "x", 1.0) for a in np.radians([40.0, 41.0, 42.0])]
    home.axis_rooms(shared_model, DEFAULT_LIMITS, fill)  # r1 is now the least recently used of a full cache
    both = home.axis_rooms(shared_model, DEFAULT_LIMITS, [r1, r2])
    assert np.all(np.isfinite(both))
    assert both.tolist() == alone.tolist() and both[0] == first[0]
