"""Earthquake reproduction (see ``_core`` until the split lands)."""

from __future__ import annotations

from capaman_opt.quake._core import *  # noqa: F403
from capaman_opt.quake._core import (  # noqa: F401
    DEFAULT_LIMITS,
    HomeChoice,
    QuakeCheck,
    RecordMotion,
    ScaleSearch,
    Violation,
    check,
    check_report,
    choose_home,
    default_axes,
    max_length_scale,
    min_time_scale,
    parse_axes,
    prepare,
    to_platform,
)
