"""The disk cache of home-pose rooms (``io.rooms``): the same home as solving every ray again, no ray
solved twice across runs, a file per robot, limits and IK bound whose name is the same in every
process; a broken file is solved again and replaced."""

from __future__ import annotations

import dataclasses
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from testdata import private_cache

from capaman_opt.io import rooms
from capaman_opt.model.model import Model
from capaman_opt.model.params import Robot
from capaman_opt.quake import home
from capaman_opt.quake.defaults import DEFAULT_LIMITS, IK_COND_MAX


class _Motion:
    """What ``resolve_home`` reads of a processed record: its axes and peak displacements."""

    def __init__(self, axes: list[str], disp: dict[str, float]) -> None:
        self.axes, self._disp = axes, disp

    def peaks(self) -> dict[str, dict[str, float]]:
        return {a: {"disp_m": self._disp[a]} for a in self.axes}


@pytest.fixture
def solved(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """A private cache folder, and the number of rays solved by IK."""
    return private_cache(monkeypatch, tmp_path, home, "_ray_rooms", count=lambda m, lim, rays, c: len(rays))


MOTION = _Motion(["x", "z"], {"x": 0.02, "z": 0.01})


def _fresh_home(limits=DEFAULT_LIMITS) -> home.HomeChoice:
    """The home solved from scratch: a new model (no rooms in memory), no disk cache."""
    return home.resolve_home(MOTION, Model(Robot()), limits, None, IK_COND_MAX)


def _same(a: home.HomeChoice, b: home.HomeChoice) -> None:
    assert a.to_dict() == b.to_dict()
    np.testing.assert_array_equal(a.alpha, b.alpha)


def test_a_second_run_solves_no_ray_and_chooses_the_same_home(solved: list[int], tmp_path: Path) -> None:
    first = rooms.resolve_home(MOTION, Model(Robot()), DEFAULT_LIMITS, None, IK_COND_MAX)
    n_first = sum(solved)
    assert n_first > 20 and len(list((tmp_path / "rooms").glob("*.pkl"))) == 1
    # a new model (no rooms in memory), as in a new process
    again = rooms.resolve_home(MOTION, Model(Robot()), DEFAULT_LIMITS, None, IK_COND_MAX)
    assert sum(solved) == n_first  # every ray came from the file
    _same(first, again)
    _same(again, _fresh_home())


def test_other_demand_ratios_solve_only_the_rays_they_add(solved: list[int]) -> None:
    rooms.resolve_home(MOTION, Model(Robot()), DEFAULT_LIMITS, None, IK_COND_MAX)
    n_first = sum(solved)
    other = _Motion(["x", "z"], {"x": 0.01, "z": 0.02})
    got = rooms.resolve_home(other, Model(Robot()), DEFAULT_LIMITS, None, IK_COND_MAX)
    assert 0 < sum(solved) - n_first < n_first  # the 3 deg grid is shared; the golden-section points differ
    _same(got, home.resolve_home(other, Model(Robot()), DEFAULT_LIMITS, None, IK_COND_MAX))


def test_other_limits_have_their_own_file(solved: list[int], tmp_path: Path) -> None:
    tight = dataclasses.replace(DEFAULT_LIMITS, cone=math.radians(12.0))
    a = rooms.resolve_home(MOTION, Model(Robot()), DEFAULT_LIMITS, None, IK_COND_MAX)
    n_first = sum(solved)
    b = rooms.resolve_home(MOTION, Model(Robot()), tight, None, IK_COND_MAX)
    assert sum(solved) >= 2 * n_first - 10 and len(list((tmp_path / "rooms").glob("*.pkl"))) == 2
    _same(a, _fresh_home())
    _same(b, _fresh_home(tight))


def test_a_broken_file_is_solved_again_and_replaced(solved: list[int], tmp_path: Path) -> None:
    first = rooms.resolve_home(MOTION, Model(Robot()), DEFAULT_LIMITS, None, IK_COND_MAX)
    (entry,) = (tmp_path / "rooms").glob("*.pkl")
    entry.write_bytes(entry.read_bytes()[:50])  # truncated, as by a crash of another process
    n_first = sum(solved)
    again = rooms.resolve_home(MOTION, Model(Robot()), DEFAULT_LIMITS, None, IK_COND_MAX)
    assert sum(solved) == 2 * n_first
    _same(first, again)
    rooms.resolve_home(MOTION, Model(Robot()), DEFAULT_LIMITS, None, IK_COND_MAX)
    assert sum(solved) == 2 * n_first  # the file was written again, whole


def test_with_the_cache_off_nothing_is_written(solved: list[int], tmp_path: Path,
                                               monkeypatch: pytest.MonkeyPatch) -> None:  # fmt: skip
    monkeypatch.chdir(tmp_path)  # nothing may land in the working folder either
    monkeypatch.setenv("CAPAMAN_OPT_CACHE", "off")
    assert rooms.path_of(Model(Robot()), DEFAULT_LIMITS, IK_COND_MAX) is None
    rooms.resolve_home(MOTION, Model(Robot()), DEFAULT_LIMITS, None, IK_COND_MAX)
    n_first = sum(solved)
    rooms.resolve_home(MOTION, Model(Robot()), DEFAULT_LIMITS, None, IK_COND_MAX)
    assert sum(solved) == 2 * n_first and not list(tmp_path.iterdir())


def test_the_file_name_is_the_same_in_every_process() -> None:
    """The limits hold a set (which were defaulted): its repr's order follows string hashing."""
    code = (
        "from capaman_opt.io import rooms; from capaman_opt.model.model import Model; "
        "from capaman_opt.model.params import Robot; from capaman_opt.quake.defaults import DEFAULT_LIMITS; "
        "print(rooms.path_of(Model(Robot()), DEFAULT_LIMITS, 1e4).name)"
    )
    names = {
        subprocess.run([sys.executable, "-c", code], env={**os.environ, "PYTHONHASHSEED": str(seed)},
                       capture_output=True, text=True, check=True).stdout.strip()
        for seed in (1, 2, 3)
    }  # fmt: skip
    assert len(names) == 1 and len(DEFAULT_LIMITS.defaulted) > 1


def test_the_oldest_files_beyond_the_bound_are_removed(solved: list[int], tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:  # fmt: skip
    monkeypatch.setattr(rooms, "MAX_FILES", 2)
    folder = tmp_path / "rooms"
    folder.mkdir()
    for k in range(3):  # older files of other robots or versions
        (folder / f"old{k}.pkl").write_bytes(b"")
        os.utime(folder / f"old{k}.pkl", (1e9 + k, 1e9 + k))
    rooms.resolve_home(MOTION, Model(Robot()), DEFAULT_LIMITS, None, IK_COND_MAX)
    left = sorted(p.name for p in folder.glob("*.pkl"))
    ours = rooms.path_of(Model(Robot()), DEFAULT_LIMITS, IK_COND_MAX).name
    assert len(left) == 2 and "old2.pkl" in left and ours in left
