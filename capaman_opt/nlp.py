"""The one NLP helper behind every IPOPT solve of the package (timing and quake fit).

Three pieces, each written once:

- ``Rows``: a registry of named constraint rows. A family of rows is added with its
  expression (points x cranks, or a plain vector) and the indices of the points it is
  imposed at; any row of ``g`` then explains itself as ``RowInfo(family, crank, point)``.
- ``NLP``: ``nlpsol`` with IPOPT, built once, with an iteration callback that forwards
  ``{"phase", "iter", "objective", "inf_pr"}`` to a Python function while it solves.
- ``NLP.solve`` -> ``Outcome``: status, success, iterations, times, the solution and its
  multipliers, and the rows that bind or are violated, by name.

IPOPT and compilation options have one home here as well: ``ipopt_options`` and
``jit_options``.
"""

from __future__ import annotations

import logging
import os
import shutil
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from capaman_opt.errors import InputError

Progress = Callable[[dict], None]
log = logging.getLogger(__name__)  # ``capaman-opt --verbose`` shows these lines


# ---------------------------------------------------------------------- options
def ipopt_options(
    max_iter: int, tol: float, extra: dict | None = None, *, mu_strategy: str = "adaptive", **more: Any
) -> dict:
    """IPOPT options, quiet (progress comes from the iteration callback).

    Parameters
    ----------
    max_iter, tol : iteration limit and convergence tolerance.
    extra : the user's ``ipopt`` table, applied last (passed to IPOPT as is).
    mu_strategy : barrier-parameter rule.
    **more : further IPOPT options of the caller (e.g. ``mu_init``), before ``extra``.
    """
    opts: dict[str, Any] = {
        "print_level": 0,
        "sb": "yes",
        "max_iter": int(max_iter),
        "tol": float(tol),
        "mu_strategy": mu_strategy,
        # MUMPS's automatic choice is a weighted matching (MC64, ``permuting_scaling`` 5) before
        # the AMF ordering: its analysis took 2 of a 10 s fit window's 5 s of IPOPT, and a fifth of
        # a timing solve. Without it (the ordering, and MUMPS's own scaling, as MUMPS chose them)
        # the same iterations reach the same optimum.
        "mumps_permuting_scaling": 0,
        "mumps_pivot_order": 2,
    }
    opts.update(more)
    opts.update(dict(extra or {}))
    return opts


def ipopt_table(v: Any) -> dict:
    """The one check of a user's IPOPT options table (``[solver] ipopt``, ``[quake.fit] ipopt``).

    Returns a copy; raises InputError (key ``ipopt``) unless ``v`` is a table of option
    names to numbers or strings. A boolean is refused: TOML's ``true`` is no IPOPT value
    (IPOPT's switches are "yes"/"no"), and Python would pass it on as the number 1.
    """
    ok = isinstance(v, dict) and all(
        isinstance(k, str) and isinstance(x, (int, float, str)) and not isinstance(x, bool) for k, x in v.items()
    )
    if not ok:
        raise InputError(f"expected a table of IPOPT options (name = number or string), got {v!r}", key="ipopt")
    return dict(v)


def compiler_available() -> bool:
    """True when a C compiler is on the PATH (CasADi's JIT needs one)."""
    return shutil.which("gcc") is not None or shutil.which("cc") is not None


def jit_options(jit: bool, flags: Sequence[str] = ("-O0",)) -> dict:
    """CasADi JIT options for a Function (C compiled by the system compiler), or none.

    ``-O0`` builds in seconds and runs ~7x faster than CasADi's virtual machine on the
    model's graphs. ``jit_temp_suffix`` keeps concurrent processes off each other's files.
    Returns ``{}`` when ``jit`` is false or no compiler is found.
    """
    if not jit or not compiler_available():
        return {}
    return {
        "jit": True,
        "compiler": "shell",
        "jit_temp_suffix": True,
        "jit_options": {"flags": list(flags), "verbose": False, "directory": tempfile.gettempdir() + os.sep},
    }


# ---------------------------------------------------------------------- rows
@dataclass(frozen=True)
class RowInfo:
    """What one constraint row is: its family, crank (1..3 or None) and point (index or None)."""

    family: str
    crank: int | None
    point: int | None


@dataclass
class _Family:
    start: int
    count: int
    cranks: int  # columns of the expression (1 for plain vectors)
    points: np.ndarray | None  # point index of each row of a column, or None
    explainer: Callable[[int], RowInfo] | None = None  # custom layouts: local row -> RowInfo


class Rows:
    """Named constraint rows, in the order they are added.

    A family added as a (P, 3) matrix is stored crank-major (``ca.vec``: all points of
    crank 1, then crank 2, then crank 3).
    """

    def __init__(self) -> None:
        self._families: dict[str, _Family] = {}
        self._exprs: list[Any] = []
        self.n = 0

    def add(
        self,
        family: str,
        expr: Any,
        points: np.ndarray | None = None,
        per_crank: bool | None = None,
        explainer: Callable[[int], RowInfo] | None = None,
    ) -> slice:
        """Add a family of rows and return its slice in ``g``.

        Parameters
        ----------
        family : its name (unique).
        expr : SX/MX expression, (P, 3) for a per-crank family or a vector.
        points : (P,) the point index of each row (of each crank's column), for ``explain``.
        per_crank : whether the columns are cranks (default: three columns).
        explainer : for other layouts, a function of the row's index within the family
            giving its ``RowInfo``.
        """
        if family in self._families:
            raise ValueError(f"constraint family {family!r} added twice")
        cols = int(expr.size2())
        cranks = cols if (per_crank if per_crank is not None else cols == 3) else 1
        vec = ca.vec(expr)
        count = int(vec.numel())
        pts = None if points is None else np.asarray(points, dtype=int)
        self._families[family] = _Family(self.n, count, cranks, pts, explainer)
        self._exprs.append(vec)
        self.n += count
        return slice(self.n - count, self.n)

    def __contains__(self, family: str) -> bool:
        return family in self._families

    def families(self) -> list[str]:
        """Family names in order."""
        return list(self._families)

    def slice(self, family: str) -> slice:
        """The rows of one family in ``g``."""
        f = self._families[family]
        return slice(f.start, f.start + f.count)

    def size(self, family: str) -> int:
        """Number of rows of one family (0 if absent)."""
        f = self._families.get(family)
        return 0 if f is None else f.count

    def g(self) -> Any:
        """All rows stacked (the ``g`` of the NLP)."""
        if not self._exprs:
            return ca.SX(0, 1)
        return ca.vertcat(*self._exprs)

    def locate(self, family: str, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Crank (1..3, 0 for a family without cranks; -1 where unknown) and point of several rows of one
        family (indices within it), as ``explain`` gives them one by one."""
        f = self._families[family]
        rows = np.asarray(rows, dtype=int)
        if f.explainer is not None:
            infos = [f.explainer(int(j)) for j in rows]
            return (np.array([-1 if i.crank is None else i.crank for i in infos], dtype=int),
                    np.array([-1 if i.point is None else i.point for i in infos], dtype=int))  # fmt: skip
        per = f.count // f.cranks
        crank = rows // per + 1 if f.cranks > 1 else np.zeros(len(rows), int)
        i = rows % per
        if f.points is None:
            return crank, i
        pts, point = np.asarray(f.points, dtype=int), i.copy()
        inside = i < len(pts)
        point[inside] = pts[i[inside]]
        return crank, point

    def explain(self, row: int) -> RowInfo:
        """The family, crank and point of one row of ``g``."""
        for name, f in self._families.items():
            if f.start <= row < f.start + f.count:
                j = row - f.start
                if f.explainer is not None:
                    return f.explainer(j)
                crank, point = self.locate(name, np.array([j]))
                return RowInfo(name, int(crank[0]) if f.cranks > 1 else None, int(point[0]))
        raise IndexError(f"row {row} is beyond the {self.n} constraint rows")


# ---------------------------------------------------------------------- progress
class _IterationCallback(ca.Callback):
    """IPOPT iteration callback: forwards (phase, iteration, objective, primal infeasibility)."""

    def __init__(self, name: str, nx: int, ng: int, np_: int) -> None:
        ca.Callback.__init__(self)
        self.nx, self.ng, self.np_ = nx, ng, np_
        self.fn: Progress | None = None
        self.lbg = np.zeros(ng)
        self.ubg = np.zeros(ng)
        self.phase = ""
        self.iter = 0
        self.construct(name, {})

    def get_n_in(self) -> int:
        return ca.nlpsol_n_out()

    def get_n_out(self) -> int:
        return 1

    def get_name_in(self, i: int) -> str:
        return ca.nlpsol_out(i)

    def get_name_out(self, i: int) -> str:
        return "ret"

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        n = ca.nlpsol_out(i)
        size = {"f": 1, "x": self.nx, "lam_x": self.nx, "g": self.ng, "lam_g": self.ng, "lam_p": self.np_}[n]
        return ca.Sparsity.dense(size, 1)

    def eval(self, arg: list) -> list:
        if self.fn is not None:
            g = np.array(arg[2]).ravel()
            inf = float(np.max(np.maximum(self.lbg - g, 0) + np.maximum(g - self.ubg, 0), initial=0.0))
            self.fn({"phase": self.phase, "iter": self.iter, "objective": float(arg[1]), "inf_pr": inf})
        self.iter += 1
        return [0]


# ---------------------------------------------------------------------- outcome
SUCCESS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


@dataclass
class Outcome:
    """What one IPOPT solve returned.

    Attributes
    ----------
    status : IPOPT's return status (e.g. "Solve_Succeeded", "Infeasible_Problem_Detected").
    success : the solve converged (to the tolerance or an acceptable level).
    x, f, g, lam_g, lam_x : solution, objective, constraint values and multipliers.
    iterations : IPOPT iterations.
    solve_s : wall time of the solve (s).
    stats : CasADi's solver statistics (as returned, minus the iteration arrays).
    """

    status: str
    success: bool
    x: np.ndarray
    f: float
    g: np.ndarray
    lam_g: np.ndarray
    lam_x: np.ndarray
    iterations: int
    solve_s: float
    stats: dict = field(default_factory=dict)

    def violated(self, lbg: np.ndarray, ubg: np.ndarray, tol: float = 1e-6) -> np.ndarray:
        """Rows outside their bounds by more than ``tol`` (relative to max(1, |bound|)), worst first."""
        lo = (lbg - self.g) / np.maximum(1.0, np.abs(np.where(np.isfinite(lbg), lbg, 0.0)))
        hi = (self.g - ubg) / np.maximum(1.0, np.abs(np.where(np.isfinite(ubg), ubg, 0.0)))
        over = np.maximum(lo, hi)
        idx = np.flatnonzero(over > tol)
        return idx[np.argsort(-over[idx])]

    def binding(self, rel: float = 1e-8) -> np.ndarray:
        """Rows whose multiplier is non-negligible (active constraints), largest first."""
        lam = np.abs(self.lam_g)
        if lam.size == 0:
            return np.zeros(0, int)
        idx = np.flatnonzero(lam > rel * max(1.0, float(lam.max())))
        return idx[np.argsort(-lam[idx])]


# ---------------------------------------------------------------------- the NLP
class NLP:
    """An IPOPT problem built once (``nlpsol``), solved many times with new bounds and parameters.

    Parameters
    ----------
    name : the solver's name.
    x, f, p : variables, objective and parameters (SX or MX).
    rows : the constraint rows.
    ipopt : IPOPT options (see ``ipopt_options``).
    options : further ``nlpsol`` options (e.g. custom derivative Functions, ``calc_lam_p``).
    """

    def __init__(self, name: str, x: Any, f: Any, p: Any, rows: Rows, ipopt: dict, options: dict | None = None):
        t0 = time.perf_counter()
        g = rows.g()
        self.rows = rows
        self.nx, self.ng, self.np = int(x.numel()), int(g.numel()), int(p.numel())
        self.callback = _IterationCallback(f"{name}_progress", self.nx, self.ng, self.np)
        opts = {
            "ipopt": dict(ipopt),
            "print_time": False,
            "error_on_fail": False,
            "show_eval_warnings": False,
            "iteration_callback": self.callback,
        }
        opts.update(options or {})
        self.name = name
        self.solver = ca.nlpsol(name, "ipopt", {"x": x, "f": f, "g": g, "p": p}, opts)
        self.build_s = time.perf_counter() - t0
        log.info("%s: built (%d variables, %d constraints, %d parameters) in %.3f s", name, self.nx, self.ng, self.np,
                 self.build_s)  # fmt: skip

    def solve(
        self,
        x0: np.ndarray,
        p: np.ndarray,
        lbx: np.ndarray,
        ubx: np.ndarray,
        lbg: np.ndarray,
        ubg: np.ndarray,
        *,
        progress: Progress | None = None,
        phase: str = "",
        lam_x0: np.ndarray | None = None,
        lam_g0: np.ndarray | None = None,
        iter0: int = 0,
    ) -> Outcome:
        """Solve once; progress (if given) is called at every IPOPT iteration (counted from ``iter0``)."""
        cb = self.callback
        cb.fn, cb.phase, cb.iter = progress, phase, iter0
        cb.lbg, cb.ubg = np.asarray(lbg, float), np.asarray(ubg, float)
        args: dict[str, Any] = {"x0": x0, "p": p, "lbx": lbx, "ubx": ubx, "lbg": lbg, "ubg": ubg}
        if lam_x0 is not None:
            args["lam_x0"] = lam_x0
        if lam_g0 is not None:
            args["lam_g0"] = lam_g0
        t0 = time.perf_counter()
        try:
            out = self.solver(**args)
        finally:
            cb.fn = None
        solve_s = time.perf_counter() - t0
        st = self.solver.stats()
        status = str(st.get("return_status", "unknown"))
        log.info("%s%s: %s after %d iterations, objective %.6g, %.3f s", self.name, f" ({phase})" if phase else "",
                 status, int(st.get("iter_count", 0)), float(out["f"]), solve_s)  # fmt: skip
        return Outcome(
            status=status,
            success=bool(st.get("success", False)) or status in SUCCESS,
            x=np.array(out["x"]).ravel(),
            f=float(out["f"]),
            g=np.array(out["g"]).ravel(),
            lam_g=np.array(out["lam_g"]).ravel(),
            lam_x=np.array(out["lam_x"]).ravel(),
            iterations=int(st.get("iter_count", 0)),
            solve_s=solve_s,
            stats={k: v for k, v in st.items() if k != "iterations"},
        )

    def explain(self, row: int) -> RowInfo:
        """The family, crank and point of one constraint row."""
        return self.rows.explain(row)
