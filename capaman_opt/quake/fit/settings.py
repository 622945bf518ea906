"""Settings of the best-feasible fit (the ``[quake.fit]`` table; read by ``io.quake_problem``)."""

from __future__ import annotations

import math
import numbers
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from capaman_opt.errors import InputError
from capaman_opt.nlp import ipopt_table

TABLE = "quake.fit"


@dataclass(frozen=True)
class Bound:
    """The range of one numeric setting: ``lo <= v`` (``lo < v`` when ``lo_open``), and ``v <= hi``
    (``v < hi`` when ``hi_open``); None: no bound on that side."""

    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False

    def holds(self, v: float) -> bool:
        """True when ``v`` is in the range."""
        above = self.lo is None or (v > self.lo if self.lo_open else v >= self.lo)
        below = self.hi is None or (v < self.hi if self.hi_open else v <= self.hi)
        return above and below

    def words(self, key: str) -> str:
        """The range for the user ("a number > 0", "0 <= backoff_rel < 0.1")."""
        lo = "" if self.lo is None else f"{self.lo:g} {'<' if self.lo_open else '<='} "
        hi = "" if self.hi is None else f" {'<' if self.hi_open else '<='} {self.hi:g}"
        if self.hi is None:
            return f"a number {'>' if self.lo_open else '>='} {self.lo:g}"
        return f"{lo}{key}{hi}"


#: The range of every numeric setting, declared once: ``FitSettings`` checks them, the
#: problem-file reader (``io.quake_problem.fit_settings``) relies on that check.
BOUNDS: dict[str, Bound] = {
    "window_s": Bound(0.0, lo_open=True),
    "overlap_s": Bound(0.0),
    "control_dt_s": Bound(0.0, lo_open=True),
    "accel_weight": Bound(0.0, lo_open=True),  # the fit tracks acceleration: its weight cannot be 0
    "disp_weight": Bound(0.0),
    "unmapped_weight": Bound(0.0),
    "drift_bound_m": Bound(0.0, lo_open=True),
    "jerk_weight": Bound(0.0),
    "backoff_rel": Bound(0.0, 0.1, hi_open=True),
    "max_iter": Bound(1),
    "tol": Bound(0.0, lo_open=True),
}


def finite(v: Any) -> bool:
    """A finite real number (not a bool)."""
    return isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_)) and math.isfinite(v)


@dataclass(frozen=True)
class FitSettings:
    """Settings of the best-feasible fit (the ``[quake.fit]`` table).

    Attributes
    ----------
    window_s : table-time length of a window solved at once (s), default 4.
    overlap_s : overlap of consecutive windows (s), default 1; each window keeps its
        first ``window_s - overlap_s`` and the next one starts from its state there.
    control_dt_s : wanted control step (s), or None (default) for the target's own step;
        the step used is the nearest integer multiple of the target's step. A coarser
        step is cheaper but cannot follow content above about 1 / (4 control_dt_s) Hz
        (the crank acceleration is linear between nodes).
    accel_weight : weight of the platform-acceleration error (per axis, normalised by
        the target's peak acceleration), default 1.
    disp_weight : weight of the displacement error (normalised by ``drift_bound_m``,
        or 0.01 m without a bound), default 1e-2: a small pull against drift (a 1 cm error
        costs as much as an RMS acceleration error of 10 % of the PGA); it also conditions the slow drift
        direction, which acceleration tracking alone hardly sees.
    unmapped_weight : factor on both weights for the translation axes the target does
        not map (their target is home, at rest), default 1.
    drift_bound_m : bound on |displacement - target displacement| on every
        translation axis at every node (m); None for no bound. Default 0.01.
    jerk_weight : regularisation of the crank jerk (normalised by the peak crank jerk
        of the exact reproduction), default 1e-6.
    backoff_rel : fraction each bound is tightened by at the nodes, default 0.005.
    periods_s : (shortest, longest) period of the response-spectrum comparison in
        record time (s), default (0.05, 2.0); scaled by the target's time scale.
    max_iter : IPOPT iteration limit per window, default 500.
    tol : IPOPT convergence tolerance, default 1e-8.
    end_at_rest : the motion ends at home at rest (alpha_dot = alpha_ddot = 0) at
        the target's last sample, so the table can stop. Default True.
    jit : compile the NLP's per-node kernels to C with the system compiler (seconds, once
        per model; about 7x faster iterations); without a compiler, CasADi's virtual
        machine is used. Default True.
    ipopt : extra IPOPT options passed through (e.g. ``{"print_level": 5}``).
    """

    window_s: float = 4.0
    overlap_s: float = 1.0
    control_dt_s: float | None = None
    accel_weight: float = 1.0
    disp_weight: float = 1e-2
    unmapped_weight: float = 1.0
    drift_bound_m: float | None = 0.01
    jerk_weight: float = 1e-6
    backoff_rel: float = 0.005
    periods_s: tuple[float, float] = (0.05, 2.0)
    max_iter: int = 500
    tol: float = 1e-8
    end_at_rest: bool = True
    jit: bool = True
    ipopt: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        def bad(key: str, what: str) -> InputError:
            return InputError(f"{what}, got {getattr(self, key)!r}", table=TABLE, key=key)

        if isinstance(self.max_iter, bool) or not isinstance(self.max_iter, int):
            raise bad("max_iter", "expected a whole number")
        for key, b in BOUNDS.items():
            v = getattr(self, key)
            if v is None and key in ("control_dt_s", "drift_bound_m"):  # None: chosen from the record, no bound
                continue
            if not finite(v) or not b.holds(v):
                raise bad(key, f"expected {b.words(key)}")
        if self.overlap_s >= self.window_s:
            raise InputError(
                f"must be shorter than window_s = {self.window_s:g} s, got {self.overlap_s:g}",
                table=TABLE,
                key="overlap_s",
            )
        p = tuple(self.periods_s)
        if len(p) != 2 or not all(finite(x) for x in p) or not 0 < p[0] < p[1]:
            raise bad("periods_s", "expected [shortest, longest] with 0 < shortest < longest (s)")
        for key in ("end_at_rest", "jit"):
            if not isinstance(getattr(self, key), bool):
                raise bad(key, "expected true or false")
        try:
            ipopt_table(self.ipopt)
        except InputError as e:
            raise e.located(table=TABLE) from None

    def to_dict(self) -> dict:
        """JSON-friendly dictionary of the settings (file keys)."""
        d = asdict(self)
        d["periods_s"] = list(self.periods_s)
        return d
