"""Optimal timing of crank motions under actuator limits (pure core: no files, no printing).

Two problems, one result type, one driver (``solve``):

1. **Path retiming** (``TimingProblem``, the path method): a fixed geometric path
   alpha(sigma) in crank space, sigma in [0, 1], retimed by a path parameter sigma(t). With
   b(sigma) = sigma_dot^2 and a(sigma) = sigma_ddot (Verscheure et al., IEEE TAC 54(10),
   2009) the torques are linear in (a, b); torque, speed and acceleration limits are then
   linear, the time and the torque-squared integral convex, so min-time and min-torque
   problems under a duration bound are convex and IPOPT finds their global optimum. Where
   every row is a half-plane in neighbouring (b_i, b_i+1), least time (and least peak torque)
   needs no general NLP solver: ``path_pass`` solves them in O(N) per iteration.
2. **The paper's cubic timing, optimised** (``CubicTimesProblem``, the cubic-times
   method): the cubic law through waypoints with its segment durations (shared or per
   crank) as variables.

Modules, one role each:

``problem``       problems, objective, transcription, result;
``paths``         ``LinearPath``, ``SplinePath``, ``MotionPath`` (``CrankPath`` the base);
``coefficients``  tau = m a + c b + g along a path, the maximum velocity curve;
``schedules``     the grid and the timings (``motion.Motion`` objects, with the third derivative);
``path_nlp``, ``path_method``    the (a, b) transcription and the path method;
``path_pass``     its solves without IPOPT where they are exact: min_time (and min_peak_torque under
                  a duration bound) on constant-a grids under torque, speed, acceleration limits;
``reach``         the reachability pass (TOPP-RA's controllable sets and greedy profile), compiled;
``chain``         the exact least time from that profile: an interior point on tridiagonal systems;
``cubic_nlp``, ``cubic_method``  the cubic-times NLPs and method;
``constraints``   the limit rows both methods share: bounds, failing and binding rows in words;
``method``        the method protocol and one solve's ``Solution``;
``driver``        the one driver: checks, initial timing, min-time, main solve, dense check, refine;
``verify``        the checks before (geometry, static torque) and after (dense) a solve;
``cache``         bounded caches of the built NLPs (``cache_info``).

The problem-file reader is ``capaman_opt.io.timing_problem.from_problem`` (the edge: the core imports no io).
"""

from __future__ import annotations

from capaman_opt.nlp import Progress
from capaman_opt.timing.cache import cache_info
from capaman_opt.timing.coefficients import (
    feasible,
    jerk_and_torque_rate,
    least_feasible_duration,
    max_feasible_b,
    path_coefficients,
)  # fmt: skip
from capaman_opt.timing.cubic_method import CubicMethod
from capaman_opt.timing.driver import method_for, run, solve
from capaman_opt.timing.method import Method, Solution
from capaman_opt.timing.path_method import PathMethod, base_schedule
from capaman_opt.timing.paths import CrankPath, LinearPath, MotionPath, SplinePath
from capaman_opt.timing.problem import (
    OBJECTIVE_UNITS,
    OBJECTIVES,
    CubicTimesProblem,
    Initial,
    Objective,
    PhasePlane,
    Status,
    TimingProblem,
    TimingResult,
    Transcription,
    torque_squared,
)  # fmt: skip
from capaman_opt.timing.schedules import (
    BlendSchedule,
    Grid,
    GridSchedule,
    LinearSchedule,
    PathSchedule,
    PerCrankSchedule,
    Schedule,
    make_grid,
)  # fmt: skip
from capaman_opt.timing.verify import check_geometry

__all__ = [
    "OBJECTIVES", "OBJECTIVE_UNITS", "BlendSchedule", "CrankPath", "CubicMethod", "CubicTimesProblem",
    "Grid", "GridSchedule", "Initial", "LinearPath", "LinearSchedule", "Method", "MotionPath", "Objective",
    "PathMethod", "PathSchedule", "PerCrankSchedule", "PhasePlane", "Progress", "Schedule", "Solution",
    "SplinePath", "Status", "TimingProblem", "TimingResult", "Transcription", "base_schedule", "cache_info",
    "check_geometry", "feasible", "jerk_and_torque_rate", "least_feasible_duration", "make_grid",
    "max_feasible_b", "method_for", "path_coefficients", "run", "solve", "torque_squared",
]  # fmt: skip
