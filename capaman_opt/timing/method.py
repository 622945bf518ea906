"""The protocol of a timing method (the path method, the cubic-times method), and the
solution of one of its NLP solves. ``driver.run`` drives any method the same way."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from capaman_opt import nlp
from capaman_opt.nlp import Progress, RowInfo
from capaman_opt.timing.paths import CrankPath
from capaman_opt.timing.problem import Transcription
from capaman_opt.timing.schedules import Schedule


class RowTable:
    """The constraint rows of a solve without an NLP (the reachability pass), explained as an NLP's.

    Parameters
    ----------
    rows : the rows (``nlp.Rows``, in the layout the NLP would have).
    build_s : what it took to make the solver ready (s).
    """

    def __init__(self, rows: nlp.Rows, build_s: float = 0.0) -> None:
        self.rows = rows
        self.ng = rows.n
        self.build_s = build_s

    def explain(self, row: int) -> RowInfo:
        """The family, crank and point of one row."""
        return self.rows.explain(row)


@dataclass
class Solution:
    """One NLP solve of a method: the outcome, the bounds it had, and the timing it gives.

    Attributes
    ----------
    outcome : what IPOPT returned (``capaman_opt.nlp.Outcome``).
    lbg, ubg : the row bounds of the solve.
    nlp : the solver, or the rows of a solve without one (they explain themselves).
    schedule : the timing of the solution, None when it has none (non-finite, zero duration).
    kind : the objective solved for ("min_time", ...).
    build_s : time it took to build the solver (once per structure).
    solver : "IPOPT" or "reachability pass".
    words : why a solve without IPOPT failed, in the user's terms (None: from the rows).
    """

    outcome: nlp.Outcome
    lbg: np.ndarray
    ubg: np.ndarray
    nlp: nlp.NLP | RowTable
    schedule: Schedule | None
    kind: str
    build_s: float
    solver: str = "IPOPT"
    words: list[str] | None = None

    @property
    def success(self) -> bool:
        """IPOPT converged."""
        return self.outcome.success

    @property
    def return_status(self) -> str:
        """IPOPT's return status."""
        return self.outcome.status

    @property
    def iterations(self) -> int:
        """IPOPT iterations."""
        return self.outcome.iterations

    @property
    def solve_s(self) -> float:
        """The solver's wall time (s)."""
        return float(self.outcome.stats.get("t_wall_total", self.outcome.solve_s))

    @property
    def f(self) -> float:
        """The NLP's objective value."""
        return self.outcome.f

    @property
    def x(self) -> np.ndarray:
        """The NLP's solution."""
        return self.outcome.x

    @property
    def g(self) -> np.ndarray:
        """The rows at the solution."""
        return self.outcome.g

    def stats(self, **extra: Any) -> dict:
        """The solver statistics of a result, with ``extra`` after them."""
        d = {
            "return_status": self.return_status,
            "success": self.success,
            "iterations": self.iterations,
            "solve_s": self.solve_s,
            "build_s": self.build_s,
            "solver_objective": self.f,
            "solver": self.solver,
        }
        d.update(extra)
        return d


class Method(Protocol):
    """What the driver needs of a timing method.

    Attributes
    ----------
    problem : the problem (``TimingProblem`` or ``CubicTimesProblem``).
    tr : the transcription.
    tight : limit kind -> fraction by which it is tightened in the NLP (raised by the refinement).
    initial_label : words for the initial timing ("the paper's cubic timing").
    too_short_words : how the least feasible duration was found, for the too-short message.
    binding_families : the row families reported as binding.
    path : the crank-space path of the phase plane, or None (per-crank times have none).
    """

    problem: Any
    tr: Transcription
    tight: dict[str, float]
    initial_label: str
    too_short_words: str
    binding_families: tuple[str, ...]
    path: CrankPath | None

    def reasons(self) -> list[str]:
        """Why no timing can work (geometry, static torque, ...), before any solve; [] if none."""

    def precheck_stats(self) -> dict:
        """The statistics of a result refused by ``reasons``."""

    def base_schedule(self) -> Schedule:
        """The initial timing's law at duration 1 s (stretched to a duration by ``initial``)."""

    def initial(self, duration: float) -> tuple[Schedule, Any]:
        """The initial timing at ``duration`` and the NLP's start from it."""

    def needs_start(self) -> bool:
        """Whether ``solve`` needs the start ``initial`` gives (False: it takes a function that makes it,
        called only if needed; the driver then makes the initial timing when it is first read)."""

    def extra(self) -> dict:
        """Statistics every result of this method carries (grid points, segments, ...)."""

    def solve(self, kind: str, dur: tuple[float, float] | None, start: Any, progress: Progress | None,
              phase: str) -> Solution:  # fmt: skip
        """Solve the NLP of objective ``kind`` under the duration bounds ``dur`` from ``start``."""

    def restart(self, sol: Solution) -> Any:
        """A start from a solution (to solve again after tightening)."""

    def stretched(self, sol: Solution, duration: float) -> Any | None:
        """A start from a (least-time) solution stretched to ``duration``, or None."""

    def describe_row(self, info: RowInfo, sol: Solution) -> str:
        """Words for one constraint row ("torque of crank 2 at waypoint 3")."""

    def place(self, family: str, points: np.ndarray, sol: Solution) -> str:
        """Where rows of a family bind (" at the limit for t = ...", " in segment 2")."""

    def result_stats(self, sol: Solution) -> dict:
        """Method statistics of the final solution (e.g. the segment times)."""
