"""Optimal timing of crank motions (see ``_core`` until the split lands)."""

from __future__ import annotations

from capaman_opt.timing._core import *  # noqa: F403
from capaman_opt.timing._core import (  # noqa: F401
    BlendSchedule,
    CubicTimesProblem,
    GridSchedule,
    LinearPath,
    LinearSchedule,
    MotionPath,
    Objective,
    PerCrankSchedule,
    SplinePath,
    Status,
    TimingProblem,
    TimingResult,
    Transcription,
    check_geometry,
    from_problem,
    least_feasible_duration,
    make_grid,
    max_feasible_b,
    path_coefficients,
    solve,
)
