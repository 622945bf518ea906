"""The NLP of the path method: b = sigma_dot^2 at the grid nodes (and sigma_ddot at both ends
of linear-a intervals) as variables, path data and scales as parameters.

Transcription (Verscheure et al.): N grid intervals with a(sigma) constant on each (b
linear; the exact sigma(t) is quadratic in t); with a jerk or torque-rate limit, a(sigma)
linear on each interval instead (continuous a and torque). Next to a stop with
``zero_end_accel`` the interval is a sigma ~ t^3 ramp (a = 0 at the stop). Limits are
imposed on both sides of every node and at every interval midpoint (``constraint_points``).
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from capaman_opt import nlp
from capaman_opt.timing.cache import PATH_NLPS
from capaman_opt.timing.constraints import FAMILY_KIND
from capaman_opt.timing.schedules import CONST, LINEAR, NQ_TIME, RAMP_IN, RAMP_OUT, Grid, gauss01

NQ_TAU = 3  # Gauss points for the torque-squared integral on every interval
# The limit families: a screened NLP may leave out their rows (``Keep``); structure rows are always in.
SCREENED = tuple(FAMILY_KIND)
PARAM_KEYS = {"G": "g", "M": "m", "C": "c", "D1": "d1", "D2": "d2", "D3": "d3", "dG": "dg", "dM": "dm", "dC": "dc"}


@dataclass(frozen=True)
class Points:
    """Evaluation points (interval index, fraction theta) of a grid, with their kinds."""

    ip: np.ndarray
    theta: np.ndarray
    types: np.ndarray
    at_stop: np.ndarray
    side: np.ndarray

    @property
    def n(self) -> int:
        """Number of points."""
        return len(self.ip)


Keep = Mapping[str, np.ndarray]
"""The rows a screened NLP holds: family -> (points of the family, 3) bool, True where the row is in."""


def keep_key(keep: Keep | None) -> tuple | None:
    """A hashable digest of a ``Keep`` (None: every row)."""
    if keep is None:
        return None
    return tuple((fam, hashlib.blake2b(np.packbits(keep[fam]).tobytes(), digest_size=16).hexdigest())
                 for fam in sorted(keep))  # fmt: skip


def constraint_points(grid: Grid) -> Points:
    """Where the limits are imposed: both sides of every node and every interval midpoint
    (the path derivatives vary within an interval, and on linear-a grids b is quadratic).
    ``row_points`` picks the points of each row family.
    """
    n = grid.n
    linear = bool(np.any(grid.types == LINEAR))
    ip = np.concatenate([np.arange(n)] * 3)
    # On linear-a grids the right ends serve the jerk and torque-rate rows (they jump at every node).
    mid_end = (np.full(n, 0.5), np.ones(n)) if linear else (np.ones(n), np.full(n, 0.5))
    th = np.concatenate([np.zeros(n), *mid_end])
    order = np.lexsort((th, ip))
    ip, th = ip[order], th[order]
    at_stop = ((th == 0) & grid.stop[ip]) | ((th == 1) & grid.stop[ip + 1])
    side = np.where(th == 0, 1.0, np.where(th == 1, -1.0, 0.0))
    return Points(ip, th, grid.types[ip], at_stop, side)


def row_points(grid: Grid, pts: Points, family: str) -> np.ndarray:
    """Indices of the points where a row family is imposed (see ``constraint_points``)."""
    if not np.any(grid.types == LINEAR):
        # Constant a: a jumps at every node, so both sides count; the speed limit at the nodes
        # is a bound on b there (``PathMethod.xbounds``), so its rows are the midpoints only.
        return np.flatnonzero(pts.theta == 0.5) if family == "speed" else np.arange(pts.n)
    if family in ("jerk", "torque_rate"):  # they jump at every node, where da/dsigma does
        return np.arange(pts.n)
    # Torque, speed, acceleration are continuous at nodes where a is: one side suffices there.
    return np.flatnonzero((pts.theta != 1) | grid.jump[pts.ip + 1])


def energy_points(grid: Grid) -> tuple[Points, np.ndarray, np.ndarray]:
    """Gauss points of the torque-squared integral.

    Returns the points, the Gauss weight of each, and a mask of the points whose
    parameter is proportional to time (next to stops: sigma ~ t^2 or t^3 there, so the
    substitution removes the 1/sqrt(b) singularity); the others integrate h / sqrt(b) in sigma.
    """
    s, w = gauss01(NQ_TAU)
    n = grid.n
    ip = np.repeat(np.arange(n), NQ_TAU)
    sq = np.tile(s, n)
    typ = grid.types[ip]
    out = (typ == CONST) & grid.stop[ip]
    inn = (typ == CONST) & grid.stop[ip + 1]
    th = np.select(
        [out, inn, typ == RAMP_OUT, typ == RAMP_IN],
        [sq**2, 1 - (1 - sq) ** 2, sq**3, 1 - (1 - sq) ** 3],
        sq,
    )
    timed = out | inn | (typ == RAMP_OUT) | (typ == RAMP_IN)
    return Points(ip, th, typ, np.zeros(len(ip), bool), np.zeros(len(ip))), np.tile(w, n), timed


def _weights(pts: Points) -> dict[str, np.ndarray]:
    """Numeric weights of a(theta), b(theta) in (aL, aR, b_i, b_{i+1}) for every point (see ``b_at``)."""
    th, t = pts.theta, pts.types
    z = np.zeros_like(th)
    cst, lin, ro, ri = (t == k for k in (CONST, LINEAR, RAMP_OUT, RAMP_IN))
    return {
        # a = A1 aL + A2 aR + (A3 b_i + A4 b_{i+1}) / h
        "A1": np.where(lin, 1 - th, np.where(cst, 1.0, z)),
        "A2": np.where(lin, th, z),
        "A3": np.where(ri, -2 / 3 * np.cbrt(1 - th), z),
        "A4": np.where(ro, 2 / 3 * np.cbrt(th), z),
        # b = B3 b_i + B4 b_{i+1} + h (B1 aL + B2 aR)
        "B1": np.where(lin, th * (2 - th), np.where(cst, 2 * th, z)),
        "B2": np.where(lin, th**2, z),
        "B3": np.where(lin | cst, 1.0, np.where(ri, (1 - th) ** (4 / 3), z)),
        "B4": np.where(ro, th ** (4 / 3), z),
        # sqrt(b) of a ramp: sqrt(b_end) * S
        "S3": np.where(ri, (1 - th) ** (2 / 3), z),
        "S4": np.where(ro, th ** (2 / 3), z),
    }


def _gather(x: ca.SX, idx: np.ndarray) -> ca.SX:
    return x[[int(i) for i in idx]]


def _mask(m: np.ndarray) -> ca.DM:
    return ca.DM(np.asarray(m).astype(float))


def _ab_expr(pts: Points, b: ca.SX, aL: ca.SX, aR: ca.SX, h: ca.SX) -> tuple[ca.SX, ca.SX, dict]:
    w = {k: ca.DM(v) for k, v in _weights(pts).items()}
    ip = pts.ip
    aLp, aRp, b0, b1, hp = _gather(aL, ip), _gather(aR, ip), _gather(b, ip), _gather(b, ip + 1), _gather(h, ip)
    a = w["A1"] * aLp + w["A2"] * aRp + (w["A3"] * b0 + w["A4"] * b1) / hp
    bb = w["B3"] * b0 + w["B4"] * b1 + hp * (w["B1"] * aLp + w["B2"] * aRp)
    return a, bb, {"w": w, "aL": aLp, "aR": aRp, "b0": b0, "b1": b1, "h": hp}


def _accelerations(grid: Grid, xb: ca.SX, h: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX, np.ndarray]:
    """sigma_ddot at both ends of every interval: variables on linear-a intervals, derived
    from b elsewhere (constant a = (b_i+1 - b_i) / 2h; ramps 0 at the stop, 2 b / 3h at the other end).

    Returns aL, aR (scaled like b), the variables xaL, xaR of the linear-a intervals, and their indices.
    """
    n, t = grid.n, grid.types
    ilin = np.flatnonzero(t == LINEAR)
    xaL, xaR = ca.SX.sym("aL", len(ilin)), ca.SX.sym("aR", len(ilin))
    b0, b1 = xb[:-1], xb[1:]
    cst, ro, ri = _mask(t == CONST), _mask(t == RAMP_OUT), _mask(t == RAMP_IN)
    aL = cst * (b1 - b0) / (2 * h) + ri * (-2 * b0 / (3 * h))
    aR = cst * (b1 - b0) / (2 * h) + ro * (2 * b1 / (3 * h))
    if ilin.size:
        zL, zR = ca.SX.zeros(n), ca.SX.zeros(n)
        zL[ilin.tolist()] = xaL
        zR[ilin.tolist()] = xaR
        aL, aR = aL + zL, aR + zR
    return aL, aR, xaL, xaR, ilin


def _interval_times(grid: Grid, b: ca.SX, aL: ca.SX, aR: ca.SX, h: ca.SX) -> ca.SX:
    """Duration of every interval (s): closed form for constant a and ramps, Gauss rule on linear a."""
    n, t = grid.n, grid.types
    dt = ca.SX.zeros(n)
    left, right = grid.stop[:-1], grid.stop[1:]
    groups = [
        ((t == CONST) & left, lambda b0, b1, hh: 2 * hh / ca.sqrt(b1)),  # no sqrt(0) at a stop
        ((t == CONST) & right, lambda b0, b1, hh: 2 * hh / ca.sqrt(b0)),
        ((t == CONST) & ~left & ~right, lambda b0, b1, hh: 2 * hh / (ca.sqrt(b0) + ca.sqrt(b1))),
        (t == RAMP_OUT, lambda b0, b1, hh: 3 * hh / ca.sqrt(b1)),
        (t == RAMP_IN, lambda b0, b1, hh: 3 * hh / ca.sqrt(b0)),
    ]
    for mask, fn in groups:
        idx = np.flatnonzero(mask)
        if idx.size:
            dt[idx.tolist()] = fn(_gather(b, idx), _gather(b, idx + 1), _gather(h, idx))
    ilin = np.flatnonzero(t == LINEAR)
    if ilin.size:
        s, wq = gauss01(NQ_TIME)
        b0n, aLn, aRn, hn = _gather(b, ilin), _gather(aL, ilin), _gather(aR, ilin), _gather(h, ilin)
        acc = 0
        for sq, wv in zip(s, wq, strict=True):
            acc = acc + wv / ca.sqrt(b0n + hn * sq * (2 - sq) * aLn + hn * sq**2 * aRn)
        dt[ilin.tolist()] = hn * acc
    return dt


@dataclass
class PathNLP:
    """The built NLP of one grid structure, with the layout its data must follow.

    Attributes
    ----------
    nlp : the solver (rows named and explained, see ``capaman_opt.nlp``); a ``Layout`` in ``RowValues``.
    param_names : path-data parameter blocks, in order (keys of ``PARAM_KEYS``).
    ilin : linear-a intervals (they have sigma_ddot variables).
    speed_bound : the speed limit at the nodes is a bound on b (constant-a grids).
    energy : the parameters include the torque-squared Gauss points' data.
    selected : screened family -> the indices of its rows in the family's whole (crank-major) layout.
    hess : the Lagrangian's Hessian (``derivatives``' ``hess_lag``), for a screened NLP of more
        rows to start from (None in a ``RowValues`` layout).
    """

    nlp: nlp.NLP | Layout
    param_names: list = field(default_factory=list)
    ilin: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    speed_bound: bool = False
    energy: bool = False
    selected: dict = field(default_factory=dict)
    hess: ca.Function | None = None

    def index_in(self, rows: nlp.Rows) -> np.ndarray:
        """The index of each of its rows among ``rows`` (the whole structure's, same families in the same order)."""
        parts = []
        for fam in self.nlp.rows.families():
            s = rows.slice(fam)
            sel = self.selected.get(fam)
            parts.append(np.arange(s.start, s.stop) if sel is None else s.start + sel)
        return np.concatenate(parts) if parts else np.zeros(0, int)


class _Builder:
    """Symbols and rows of one path NLP, built family by family."""

    def __init__(self, grid: Grid, kind: str, flags: frozenset) -> None:
        self.grid, self.kind, self.flags = grid, kind, flags
        n = grid.n
        self.pts = constraint_points(grid)
        P = self.pts.n
        self.xb, self.h = ca.SX.sym("b", n + 1), ca.SX.sym("h", n)
        self.scale = ca.SX.sym("scale", 4)  # b scale, torque-speed ratio stall/no_load, weight_time, weight_torque
        self.bs = self.scale[0]
        self.xaLs, self.xaRs, self.xaL, self.xaR, self.ilin = _accelerations(grid, self.xb, self.h)
        self.xs = [self.xb, self.xaL, self.xaR]
        self.peak = kind == "min_peak_torque"
        if self.peak:
            # One copy of the peak per interval, chained by equalities: a single peak variable
            # would be a dense column in every torque row and fill the KKT factorisation.
            self.xP = ca.SX.sym("peak", n)
            self.xs.append(self.xP)
        self.b, self.aL, self.aR = self.bs * self.xb, self.bs * self.xaLs, self.bs * self.xaRs
        self.rates = bool(flags & {"jerk", "torque_rate"})
        self.names = ["G", "M", "C", "D1", "D2"] + (["D3", "dG", "dM", "dC"] if self.rates else [])
        self.par = {nm: ca.SX.sym(nm, P, 3) for nm in self.names}
        self.plist = [self.h, self.scale] + [ca.vec(self.par[nm]) for nm in self.names]
        self.a_p, self.b_p, self.parts = _ab_expr(self.pts, self.b, self.aL, self.aR, self.h)
        self.tau = self.par["M"] * self._rep(self.a_p) + self.par["C"] * self._rep(self.b_p) + self.par["G"]
        # family -> (expression, point of each row): (points, 3) per crank, or a vector
        self.families: dict[str, tuple[ca.SX, np.ndarray | None]] = {}

    @staticmethod
    def _rep(v: ca.SX) -> ca.SX:
        return ca.repmat(v, 1, 3)

    def add(self, family: str, expr: ca.SX, points: np.ndarray | None = None) -> None:
        """A limit family at the constraint points (P x 3, only the family's points kept), or a vector."""
        if expr.size1() == self.pts.n and expr.size2() == 3:
            idx = row_points(self.grid, self.pts, family)
            self.families[family] = (expr[[int(i) for i in idx], :], idx)
        else:
            self.families[family] = (expr, points)

    def rows(self, keep: Keep | None = None) -> tuple[nlp.Rows, dict[str, np.ndarray]]:
        """The rows of every family, those ``keep`` marks False left out; and, for each screened
        family, the indices of its kept rows in its whole (crank-major) layout."""
        rows, selected = nlp.Rows(), {}
        for family, (expr, idx) in self.families.items():
            if keep is None or family not in keep:
                rows.add(family, expr, points=idx)
                continue
            # Screened: the kept rows of the crank-major layout, each explained by its own crank and point.
            sel = np.flatnonzero(np.asarray(keep[family], bool).ravel(order="F"))
            selected[family] = sel
            crank, point = sel // len(idx) + 1, idx[sel % len(idx)]
            rows.add(family, ca.vec(expr)[[int(i) for i in sel]],
                     explainer=lambda j, f=family, c=crank, q=point: nlp.RowInfo(f, int(c[j]), int(q[j])))  # fmt: skip
        return rows, selected

    def sigma_dot(self) -> ca.SX:
        """sigma_dot at the points, never differentiating sqrt at 0 (b = 0 at stops exactly)."""
        pts, parts = self.pts, self.parts
        w = parts["w"]
        ro, ri = _mask(pts.types == RAMP_OUT), _mask(pts.types == RAMP_IN)
        plain = _mask(~pts.at_stop & np.isin(pts.types, (CONST, LINEAR)))
        return (
            plain * ca.sqrt(self.b_p * plain + (1 - plain))
            + ri * w["S3"] * ca.sqrt(parts["b0"] * ri + (1 - ri))
            + ro * w["S4"] * ca.sqrt(parts["b1"] * ro + (1 - ro))
        )

    def limit_rows(self) -> None:
        """Torque, speed, acceleration and torque-speed rows, then jerk and torque rate."""
        par, rep, flags = self.par, self._rep, self.flags
        sd = self.sigma_dot() if flags & {"torque_speed", "jerk", "torque_rate"} else None
        self.add("torque", self.tau)
        if "speed" in flags:
            self.add("speed", par["D1"] ** 2 * rep(self.b_p))
        if "accel" in flags:
            self.add("accel", par["D1"] * rep(self.a_p) + par["D2"] * rep(self.b_p))
        if "torque_speed" in flags:
            spd = self.scale[1] * ca.fabs(par["D1"]) * rep(sd)
            self.add("torque_speed_pos", self.tau + spd)
            self.add("torque_speed_neg", -self.tau + spd)
        if self.rates:
            self.rate_rows(sd)

    def rate_rows(self, sd: ca.SX) -> None:
        """Jerk and torque-rate rows, from sigma_dddot: (da/dsigma) sigma_dot on linear-a intervals,
        constant (2/9) b^1.5 / h^2 on ramps."""
        par, rep, parts, pts = self.par, self._rep, self.parts, self.pts
        lin = _mask(pts.types == LINEAR)
        ro, ri = _mask(pts.types == RAMP_OUT), _mask(pts.types == RAMP_IN)
        hp = parts["h"]
        s3 = (
            lin * sd * (parts["aR"] - parts["aL"]) / hp
            + 2 / 9 * (ro * parts["b1"] ** 1.5 + ri * parts["b0"] ** 1.5) / hp**2
        )
        a_p, b_p = self.a_p, self.b_p
        if "jerk" in self.flags:
            self.add("jerk", par["D1"] * rep(s3) + 3 * par["D2"] * rep(sd * a_p) + par["D3"] * rep(sd**3))
        if "torque_rate" in self.flags:
            self.add(
                "torque_rate",
                par["dM"] * rep(sd * a_p) + par["M"] * rep(s3) + par["dC"] * rep(sd * b_p)
                + 2 * par["C"] * rep(sd * a_p) + par["dG"] * rep(sd),
            )  # fmt: skip

    def structure_rows(self) -> None:
        """The peak copies (min_peak_torque), b >= 0 between nodes and the dynamics of linear-a grids."""
        grid, n = self.grid, self.grid.n
        if self.peak:
            pk = self._rep(_gather(self.xP, self.pts.ip))
            self.add("peak_pos", self.tau - pk)
            self.add("peak_neg", -self.tau - pk)
            self.add("peak_chain", self.xP[1:] - self.xP[:-1])
        if not np.any(grid.types == LINEAR):
            return
        mid = np.flatnonzero((self.pts.types == LINEAR) & (self.pts.theta == 0.5))
        self.add("b_mid", _gather(self.b_p, mid) / self.bs, points=mid)  # b is quadratic on linear-a intervals
        ilin = self.ilin
        dyn = [_gather(self.xb, ilin + 1) - _gather(self.xb, ilin) - _gather(self.h, ilin) * (self.xaL + self.xaR)]
        nodes = np.array([j for j in range(1, n) if not grid.stop[j]], dtype=int)
        if nodes.size:  # a continuous at every node that is not a stop
            dyn.append(_gather(self.xaRs, nodes - 1) - _gather(self.xaLs, nodes))
        self.add("dynamics", ca.vertcat(*dyn))

    def objective(self, T: ca.SX, dt: ca.SX) -> ca.SX:
        """Time, the peak copy, or the torque-squared integral (alone or weighted with time)."""
        if self.kind == "min_time":
            return T
        if self.peak:
            return self.xP[0]
        epts, ew, timed = energy_points(self.grid)
        q = {nm: ca.SX.sym(nm, epts.n, 3) for nm in ("Gq", "Mq", "Cq")}
        self.plist += [ca.vec(q[nm]) for nm in ("Gq", "Mq", "Cq")]
        aq, bq, _ = _ab_expr(epts, self.b, self.aL, self.aR, self.h)
        tq = q["Mq"] * self._rep(aq) + q["Cq"] * self._rep(bq) + q["Gq"]
        sg = _mask(~timed)
        hq = _gather(self.h, epts.ip)
        wgt = ca.DM(ew) * (sg * hq / ca.sqrt(bq * sg + (1 - sg)) + (1 - sg) * _gather(dt, epts.ip))
        E = ca.sum1(wgt * ca.sum2(tq**2))
        return E if self.kind == "min_torque_squared" else self.scale[2] * T + self.scale[3] * E


# Row families linear in the variables: they add nothing to the Hessian of the Lagrangian.
LINEAR_FAMILIES = frozenset({"torque", "speed", "accel", "peak_pos", "peak_neg", "peak_chain", "b_mid", "dynamics"})


@dataclass
class HessianBase:
    """A built Hessian of the Lagrangian to extend (``derivatives``): ``hess`` of an NLP of the same
    structure whose rows are a subset of the new one's, ``within[k]`` the new row that its row k
    is, ``added`` (family -> positions in the family's block) the new NLP's rows it lacks."""

    hess: ca.Function
    within: np.ndarray
    added: dict[str, np.ndarray]


def derivatives(x: ca.SX, p: ca.SX, f: ca.SX, rows: nlp.Rows, linear_f: bool, base: HessianBase | None = None) -> dict:
    """``nlpsol`` options with the constraint Jacobian and the Lagrangian's Hessian built here.

    CasADi's own would differentiate the whole graph: the Jacobian by forward sweeps, as many
    as there are variables because of the dense duration row; the Hessian through every row,
    although most are linear. Here each family's Jacobian is its own (the duration row a
    gradient, by one reverse sweep), and the Hessian takes the nonlinear rows and the
    objective only: the same matrices, built several times faster. No multipliers of the
    parameters are needed (``calc_lam_p``).

    ``base``: the Hessian of a screened NLP with fewer rows (the previous screening round's).
    The Hessian is linear in the multipliers, so this one is that one's (of the rows they
    share, and the objective) plus the Hessian of the rows added only: 0.1 s less to build.
    """
    g = rows.g()
    n = x.numel()
    lam_f, lam_g = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", g.numel())
    jac, lag = [], ca.SX(1, 1) if linear_f or base is not None else lam_f * f
    for fam in rows.families():
        s = rows.slice(fam)
        e = g[s.start : s.stop]
        jac.append(ca.gradient(e, x).T if e.numel() == 1 else ca.jacobian(e, x))
        if fam in LINEAR_FAMILIES:
            continue
        if base is None:
            lag = lag + ca.dot(lam_g[s.start : s.stop], e)
        elif fam in base.added and base.added[fam].size:
            k = [int(i) for i in base.added[fam]]
            lag = lag + ca.dot(lam_g[s.start : s.stop][k], e[k])
    hess = ca.triu(ca.hessian(lag, x)[0]) if lag.nnz() else ca.SX(n, n)
    if base is not None:
        hess = hess + base.hess(x, p, lam_f, lam_g[[int(i) for i in base.within]])
    names = ["x", "p", "lam_f", "lam_g"]
    return {
        "calc_lam_p": False,
        "no_nlp_grad": True,
        "jac_g": ca.Function("nlp_jac_g", [x, p], [g, ca.vertcat(*jac)], ["x", "p"], ["g", "jac_g_x"]),
        "hess_lag": ca.Function("nlp_hess_l", [x, p, lam_f, lam_g], [hess], names, ["triu_hess_gamma_x_x"]),
    }


@dataclass
class _Structure:
    """The symbols of one structure: builder (every row family), variables, parameters, objective."""

    bld: _Builder
    x: ca.SX
    p: ca.SX
    f: ca.SX


def _structure(grid: Grid, kind: str, flags: frozenset, duration_row: bool) -> _Structure:
    """The symbols of a structure, built once (bounded cache): its NLPs, screened or whole, and its
    ``RowValues`` select their rows from them."""

    def build() -> _Structure:
        bld = _Builder(grid, kind, flags)
        bld.limit_rows()
        bld.structure_rows()
        dt = _interval_times(grid, bld.b, bld.aL, bld.aR, bld.h)
        T = ca.sum1(dt)
        if duration_row:
            bld.add("duration", T)
        f = bld.objective(T, dt)
        return _Structure(bld, ca.vertcat(*bld.xs), ca.vertcat(*bld.plist), f)

    return PATH_NLPS.get(("symbols", grid.key(), kind, flags, duration_row), build)


def _build(grid: Grid, kind: str, flags: frozenset, duration_row: bool, ipopt: dict, keep: Keep | None,
           base: PathNLP | None = None) -> PathNLP:  # fmt: skip
    st = _structure(grid, kind, flags, duration_row)
    bld, x, p, f = st.bld, st.x, st.p, st.f
    rows, selected = bld.rows(keep)
    opts = derivatives(x, p, f, rows, kind == "min_peak_torque", _hessian_base(base, rows, selected))
    solver = nlp.NLP("timing", x, f, p, rows, ipopt, opts)
    linear = bool(np.any(grid.types == LINEAR))
    energy = kind in ("min_torque_squared", "weighted")
    return PathNLP(solver, bld.names, bld.ilin, speed_bound=not linear, energy=energy, selected=selected,
                   hess=opts["hess_lag"])  # fmt: skip


def _hessian_base(base: PathNLP | None, rows: nlp.Rows, selected: dict) -> HessianBase | None:
    """``base``'s Hessian as a start for an NLP of ``rows`` (its screened families' rows
    ``selected``), when every row of ``base`` is one of them (else None: built from scratch)."""
    if base is None or base.hess is None or list(base.nlp.rows.families()) != list(rows.families()):
        return None
    within, added = [], {}
    for fam in rows.families():
        s, old = rows.slice(fam), base.nlp.rows.slice(fam)
        new_sel, old_sel = selected.get(fam), base.selected.get(fam)
        if new_sel is None or old_sel is None:  # a family not screened: the same rows in both
            if (new_sel is None) != (old_sel is None) or s.stop - s.start != old.stop - old.start:
                return None
            within.append(np.arange(s.start, s.stop))
            added[fam] = np.zeros(0, int)
            continue
        pos = np.searchsorted(new_sel, old_sel)
        if np.any(pos >= new_sel.size) or np.any(new_sel[np.minimum(pos, new_sel.size - 1)] != old_sel):
            return None  # base has a row this NLP lacks
        within.append(s.start + pos)
        added[fam] = np.setdiff1d(np.arange(new_sel.size), pos, assume_unique=True)
    return HessianBase(base.hess, np.concatenate(within) if within else np.zeros(0, int), added)


@dataclass
class Layout:
    """The variables and rows of a structure, without a solver (``RowValues.layout``)."""

    nx: int
    rows: nlp.Rows


@dataclass
class RowValues:
    """Every row of a grid structure as a Function of the NLP's variables and parameters, without
    derivatives: what a screened NLP's solution is checked against.

    Attributes
    ----------
    fn : (x, p) -> every row.
    rows : the rows (they explain themselves).
    layout : the structure's ``PathNLP`` layout (variables, parameters), with a ``Layout`` for the solver.
    """

    fn: ca.Function
    rows: nlp.Rows
    layout: PathNLP


def row_values(grid: Grid, kind: str, flags: frozenset, duration_row: bool) -> RowValues:
    """The ``RowValues`` of a structure, built once (bounded cache)."""

    def build() -> RowValues:
        st = _structure(grid, kind, flags, duration_row)
        rows, _ = st.bld.rows()
        linear = bool(np.any(grid.types == LINEAR))
        layout = PathNLP(Layout(int(st.x.numel()), rows), st.bld.names, st.bld.ilin, speed_bound=not linear,
                         energy=kind in ("min_torque_squared", "weighted"))  # fmt: skip
        return RowValues(ca.Function("timing_rows", [st.x, st.p], [rows.g()]), rows, layout)

    return PATH_NLPS.get(("rows", grid.key(), kind, flags, duration_row), build)


def path_nlp(
    grid: Grid, kind: str, flags: frozenset, duration_row: bool, ipopt: dict, keep: Keep | None = None,
    base: PathNLP | None = None,
) -> PathNLP:  # fmt: skip
    """The path-retiming NLP of a grid structure, built once (bounded cache).

    Decision variables (scaled by the parameter ``scale[0]`` so that they are O(1)): b at
    the nodes, then sigma_ddot at both ends of each linear-a interval, then the peak
    torque copies (min_peak_torque). Limits are bounds on the constraint rows (``lbg``,
    ``ubg``) and on b (the speed limit on constant-a grids), so they change without a rebuild.
    ``keep`` (a ``Keep``) leaves out the limit rows it marks False (a screened NLP); ``base``, a
    screened NLP of the same structure with a subset of its rows (the previous screening round),
    lends its Hessian (the same NLP either way: the cache does not tell them apart).
    """
    key = (grid.key(), kind, flags, duration_row, tuple(sorted(ipopt.items())), keep_key(keep))
    return PATH_NLPS.get(key, lambda: _build(grid, kind, flags, duration_row, ipopt, keep, base))
