"""Home-pose rooms cached on disk: a check does not solve again the rays an earlier run solved.

The default home (``quake.home.choose_home``) scores level poses by the room they leave
along each mapped axis, one IK ray per pose, axis and sign: 0.15-0.25 s of every check.
A room depends only on the robot's geometry, the limits, the IK bound and the ray, so
:func:`resolve_home` keeps the rooms of every run in one file per (robot, limits, IK
bound, whether the model is compiled), keyed also by the package version and the source
of the modules that compute them (``cache_entries.code_key``), beside the compiled model
libraries, in ``caching.cache_root()/rooms`` (``CAPAMAN_OPT_CACHE`` moves the folder;
``off``: nothing is kept). A file is written atomically and holds at
most ``MAX_ROOMS`` rays; one that cannot be read is ignored and replaced; the oldest
beyond ``MAX_FILES`` are removed.
"""

from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from capaman_opt import limits as limits_mod
from capaman_opt.caching import cache_root
from capaman_opt.io.cache_entries import code_key, load_entry, store_entry
from capaman_opt.limits import Limits
from capaman_opt.model import compiled, dynamics, kinematics, params
from capaman_opt.model import model as model_mod
from capaman_opt.model.model import Model
from capaman_opt.quake import defaults, home, target
from capaman_opt.quake.defaults import IK_COND_MAX
from capaman_opt.quake.ground import RecordMotion
from capaman_opt.quake.home import HomeChoice, Ray

MAX_ROOMS = 4096  # rays per file (~100 per set of axes and demand ratios): ~200 KB at most
MAX_FILES = 64  # files kept (robots, limits, IK bounds, versions), the most recently used


def _canonical(obj: Any) -> Any:
    """A value whose repr is the same in every process (sets sorted: their order follows string hashing)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return (type(obj).__name__, *((f.name, _canonical(getattr(obj, f.name))) for f in dataclasses.fields(obj)))
    if isinstance(obj, (set, frozenset)):
        return tuple(sorted(repr(_canonical(v)) for v in obj))
    if isinstance(obj, (tuple, list)):
        return tuple(_canonical(v) for v in obj)
    return obj


def path_of(model: Model, limits: Limits, ik_cond_max: float) -> Path | None:
    """The file of the rooms of this robot, limits and IK bound; None when there is no disk cache."""
    root = cache_root()
    if root is None:
        return None
    # CasADi's version and the source of every module a room depends on
    code = code_key(ca, home, defaults, target, limits_mod, model_mod, kinematics, dynamics, params, compiled)
    h = hashlib.sha256(code.encode())
    h.update(repr(_canonical((model.robot, limits, float(ik_cond_max), bool(model.compiled)))).encode())
    return root / "rooms" / f"{h.hexdigest()}.pkl"


def _load(path: Path) -> dict[Ray, float]:
    rooms = load_entry(path)
    if not isinstance(rooms, dict) or not all(isinstance(k, Ray) for k in rooms):
        return {}
    return {k: float(v) for k, v in rooms.items() if np.isfinite(v)}


def resolve_home(
    motion: RecordMotion, model: Model, limits: Limits, home_alpha: np.ndarray | None,
    ik_cond_max: float = IK_COND_MAX, allow_singular: bool = False,
) -> HomeChoice:  # fmt: skip
    """``quake.home.resolve_home``, with the rooms of earlier runs read from disk and the new ones written back.

    Parameters and result as ``quake.home.resolve_home`` (a user's home solves no rays).
    """
    path = None if home_alpha is not None else path_of(model, limits, ik_cond_max)
    if path is None:  # a user's home, or no disk cache
        return home.resolve_home(motion, model, limits, home_alpha, ik_cond_max, allow_singular)
    known = _load(path)
    home.add_rooms(model, limits, known, ik_cond_max)
    choice = home.resolve_home(motion, model, limits, None, ik_cond_max, allow_singular)
    now = home.known_rooms(model, limits, ik_cond_max)
    if now.keys() - known.keys():
        store_entry(path, dict(list({**known, **now}.items())[-MAX_ROOMS:]), MAX_FILES)
    return choice
