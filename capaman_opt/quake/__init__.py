"""Earthquake reproduction on CaPaMan: records -> platform target -> feasibility, limit by limit.

Pure core (no printing, no files). The pipeline, one module per step:

1. ``ground``: :func:`prepare` processes each record component in record time
   (``processing``) and maps it to a translation axis of H.
2. ``home``: :func:`choose_home` (or the user's home) and the room it leaves per axis.
3. ``mapping``: :func:`to_platform`: similitude to table time, optional resampling,
   return ramp to rest at home: a ``target.PlatformTarget``.
4. ``feasibility``: :func:`check`: IK, crank rates, inverse dynamics, every limit;
   ``verdict``: violation intervals and sentences.
5. ``search``: :func:`max_length_scale`, :func:`min_time_scale`.
6. ``report``: the report dictionaries; ``runs``: a whole ``quake check`` / ``quake fit``.
7. ``fit``: the best feasible reproduction (optimal control); ``spectra``: fidelity.

Defaults and tolerances are in ``defaults`` (:data:`DEFAULT_LIMITS`: the package's
default limits, ``limits.DEFAULTS``; a ``[limits]`` table sets the keys it gives).
"""

from __future__ import annotations

from capaman_opt.quake.defaults import (
    DEFAULT_LIMITS,
    IK_CHUNK,
    IK_COND_MAX,
    IK_RESIDUAL_MAX,
    IK_TOL,
    L_RANGE,
    MAX_IK_FAILURES,
    QUAKE_PROCESSING,
    SCALE_TOL,
    T_RANGE,
)
from capaman_opt.quake.feasibility import QuakeCheck, check
from capaman_opt.quake.ground import RecordMotion, default_axes, is_vertical, parse_axes, prepare, quake_processing
from capaman_opt.quake.home import HomeChoice, axis_room, choose_home, home_from_alpha, resolve_home
from capaman_opt.quake.mapping import to_platform
from capaman_opt.quake.report import check_report, limits_report, parasitic
from capaman_opt.quake.search import ScaleSearch, max_length_scale, min_time_scale
from capaman_opt.quake.target import AXES, PlatformTarget
from capaman_opt.quake.verdict import Violation, evaluation_violations

__all__ = [
    "AXES", "DEFAULT_LIMITS", "IK_CHUNK", "IK_COND_MAX", "IK_RESIDUAL_MAX", "IK_TOL", "L_RANGE", "MAX_IK_FAILURES",
    "QUAKE_PROCESSING", "SCALE_TOL", "T_RANGE", "HomeChoice", "PlatformTarget", "QuakeCheck", "RecordMotion",
    "ScaleSearch", "Violation", "axis_room", "check", "check_report", "choose_home", "default_axes",
    "evaluation_violations", "home_from_alpha", "is_vertical", "limits_report", "max_length_scale", "min_time_scale",
    "parasitic", "parse_axes", "prepare", "quake_processing", "resolve_home", "to_platform",
]  # fmt: skip
