"""The NLP of one window of the fit (``capaman_opt.nlp``), built once per window shape, and its bounds.

Variables (scaled): X (9, N+1) node states, U (3, N) jerks, stacked column-major.
Parameters: scales (3), global weights and data (``kernel.N_GLOBAL``), per-stage target
samples and weights (nq, N+1), and the end time inside the last interval. The limits
and the fixed initial state are bounds, set per call. Constraint rows: "dynamics"
(exact triple-integrator steps, 9N), "node" (the node limits, node-major: each node's
``kernel.NODE_ROWS`` in turn) and "end" (the end state, 9).
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from capaman_opt.caching import PerModel
from capaman_opt.limits import Limits
from capaman_opt.model.model import Model
from capaman_opt.nlp import NLP, RowInfo, Rows
from capaman_opt.quake.fit.kernel import CACHE_PER_MODEL, CM, N_GLOBAL, Kernel, count_build, kernel
from capaman_opt.quake.fit.nodes import phi_gamma
from capaman_opt.quake.fit.settings import FitSettings


def block_matrix(
    blocks: ca.MX, sp: ca.Sparsity, n_stages: int, nrow: int, row0: int, row_step: int, n: int,
    keep: np.ndarray | None = None,
) -> tuple[ca.MX, int]:  # fmt: skip
    """Scatter mapped per-stage blocks (local columns z_i = (x_i, u_i)) into the NLP's variable order.

    ``blocks`` is the (r, 12 n_stages) output of a mapped kernel, each block with sparsity
    ``sp``; stage i's rows go to ``row0 + i row_step`` (row_step = 0: the Hessian, whose
    rows are variables too). The terminal stage n has no u: its u columns are dropped.
    ``keep`` (Jacobian only): the local rows kept, in order (the others are left out of the NLP).
    """
    lr, lc = (np.array(v) for v in sp.get_triplet())
    nnz = lr.size
    nx = 9 * (n + 1) + 3 * n
    kept = np.ones(nnz, bool)
    if keep is not None:
        new_row = np.full(sp.size1(), -1)
        new_row[keep] = np.arange(len(keep))
        kept, lr = new_row[lr] >= 0, new_row[lr]
    rows, cols, src = [], [], []
    for i in range(n_stages):
        sel = kept & (np.ones(nnz, bool) if i < n else (lc < 9) & (lr < 9 if row_step == 0 else True))

        def glob(local: np.ndarray, i: int = i) -> np.ndarray:
            return np.where(local < 9, 9 * i + local, 9 * (n + 1) + 3 * i + (local - 9))

        r = glob(lr) if row_step == 0 else row0 + i * row_step + lr
        rows.append(r[sel])
        cols.append(glob(lc)[sel])
        src.append(i * nnz + np.flatnonzero(sel))
    rows, cols, src = np.concatenate(rows), np.concatenate(cols), np.concatenate(src)
    order = np.lexsort((rows, cols))  # CasADi stores nonzeros column by column
    spg = ca.Sparsity.triplet(nrow, nx, rows[order].tolist(), cols[order].tolist())
    return ca.MX(spg, blocks.nz[src[order].tolist()]), nx


def active_rows(kern: Kernel, lim: Limits, st: FitSettings) -> tuple[str, ...]:
    """The node-row families that bound something with these limits and settings.

    A family with no bound (e.g. the motor line without a torque-speed limit) would only
    add rows, slacks and Jacobian entries to every IPOPT iteration: it is left out.
    """
    free = {
        "tau": lim.torque is None,
        "ts_plus": lim.stall_torque is None,
        "ts_minus": lim.stall_torque is None,
        "stroke": lim.stroke is None,
        "r22": lim.cone is None,
        "drift": st.drift_bound_m is None,
    }
    return tuple(name for name, _ in kern.rows if not free.get(name, False))


class WindowNLP:
    """The NLP of one window of N control intervals (see the module notes), wrapping an ``nlp.NLP``."""

    def __init__(self, kern: Kernel, n: int, h: float, ipopt: dict, active: tuple[str, ...] | None = None) -> None:
        self.n, self.k, self.h, self.kern = n, kern.k, h, kern
        self.rows = [(name, size) for name, size in kern.rows if active is None or name in active]
        offsets, i0 = {}, 0
        for name, size in kern.rows:
            offsets[name], i0 = i0, i0 + size
        self.keep = np.concatenate([offsets[name] + np.arange(size) for name, size in self.rows])
        ng, nq = len(self.keep), kern.nq
        nx = 9 * (n + 1) + 3 * n
        w = ca.MX.sym("w", nx)
        p = ca.MX.sym("p", 3 + N_GLOBAL + nq * (n + 1) + 1)
        sc, c = p[0:3], p[3 : 3 + N_GLOBAL]
        q = ca.reshape(p[3 + N_GLOBAL : 3 + N_GLOBAL + nq * (n + 1)], nq, n + 1)
        xs = ca.reshape(w[: 9 * (n + 1)], 9, n + 1)
        us = ca.reshape(w[9 * (n + 1) :], 3, n)
        z = ca.vertcat(xs, ca.horzcat(us, ca.MX.zeros(3, 1)))  # the terminal stage has no jerk
        dyn, end = self._linear(xs, us, sc, p[-1])
        lin = ca.vertcat(dyn, end)

        mode = ("thread", 2) if n >= 64 else ("serial",)  # two threads: the kernels dominate an iteration
        fv, gv = kern.fg.map(n + 1, *mode)(z, sc, q, c)
        rows = Rows()
        rows.add("dynamics", dyn, per_crank=False)
        rows.add("node", ca.vec(self._kept(gv)), per_crank=False, explainer=self._explain_node)
        rows.add("end", end, per_crank=False)
        self.ng_node, self.nq, self.nx, self.ng = ng, nq, nx, rows.n
        custom = self._derivatives(w, p, z, sc, q, c, dyn, end, ca.jacobian(lin, w), mode)
        # lam_p would need AD through the compiled kernels; the fit does not use it.
        self.nlp = NLP(f"quake_fit_N{n}", w, ca.sum2(fv), p, rows, ipopt, {**custom, "calc_lam_p": False})
        self.build_time_s = self.nlp.build_s

    def _linear(self, xs: ca.MX, us: ca.MX, sc: ca.MX, t_end: ca.MX) -> tuple[ca.MX, ca.MX]:
        """The exact integration steps between nodes and the state where the target ends (scaled)."""
        n = self.n
        dsc = ca.vertcat(ca.MX.ones(3), sc[0] * ca.MX.ones(3), sc[1] * ca.MX.ones(3))
        xp, up = xs * ca.repmat(dsc, 1, n + 1), us * sc[2]
        phi, gam = phi_gamma(self.h)
        dyn = ca.vec((ca.DM(phi) @ xp[:, :-1] + ca.DM(gam) @ up) / ca.repmat(dsc, 1, n) - xs[:, 1:])
        phe, gae = phi_gamma(t_end)
        return dyn, (phe @ xp[:, n - 1] + gae @ up[:, n - 1]) / dsc

    def _derivatives(
        self, w: ca.MX, p: ca.MX, z: ca.MX, sc: ca.MX, q: ca.MX, c: ca.MX, dyn: ca.MX, end: ca.MX, j_lin: ca.MX,
        mode: tuple,
    ) -> dict:  # fmt: skip
        """Gradient, Jacobian and Hessian of the Lagrangian assembled from the mapped per-stage blocks."""
        n, kern, ng, nx = self.n, self.kern, self.ng_node, self.nx
        fv2, gf = kern.fgrad.map(n + 1, *mode)(z, sc, q, c)
        gv2, jg = kern.gjac.map(n + 1, *mode)(z, sc, q, c)
        grad = ca.vertcat(ca.vec(gf[0:9, :]), ca.vec(gf[9:12, 0:n]))
        j_node, _ = block_matrix(jg, kern.jac_sp, n + 1, ng * (n + 1), 0, ng, n, keep=self.keep)
        jac = ca.vertcat(j_lin[0 : 9 * n, :], j_node, j_lin[9 * n :, :])
        g2 = ca.vertcat(dyn, ca.vec(self._kept(gv2)), end)
        lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", self.ng)
        lam = ca.reshape(lam_g[9 * n : 9 * n + ng * (n + 1)], ng, n + 1)
        if ng < kern.ng:  # the rows left out have no multiplier: zero in the kernel's Hessian
            scatter = ca.DM(ca.Sparsity.triplet(kern.ng, ng, self.keep.tolist(), list(range(ng))), 1.0)
            lam = ca.mtimes(scatter, lam)
        hb = kern.hess.map(n + 1, *mode)(z, sc, q, c, lam_f, lam)
        hess, _ = block_matrix(hb, kern.hess_sp, n + 1, nx, 0, 0, n)
        return {
            "grad_f": ca.Function("grad_f", [w, p], [ca.sum2(fv2), grad], ["x", "p"], ["f", "grad_f_x"]),
            "jac_g": ca.Function("jac_g", [w, p], [g2, jac], ["x", "p"], ["g", "jac_g_x"]),
            "hess_lag": ca.Function(
                "hess_lag", [w, p, lam_f, lam_g], [hess], ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"]
            ),
        }

    def _kept(self, gv: ca.MX) -> ca.MX:
        """The kept rows of the mapped node constraints (all of them when none is left out)."""
        return gv if len(self.keep) == self.kern.ng else gv[self.keep.tolist(), :]

    def _explain_node(self, j: int) -> RowInfo:
        """Row j of the node family: its limit row, crank (per-crank rows) and node."""
        node, r = divmod(j, self.ng_node)
        for name, size in self.rows:
            if r < size:
                return RowInfo(name, r + 1 if size == 3 else None, node)
            r -= size
        raise IndexError(j)

    def pack(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """(9, N+1), (3, N) scaled -> the NLP's variable vector (column-major)."""
        return np.concatenate([x.ravel(order="F"), u.ravel(order="F")])

    def unpack(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The NLP's variable vector -> X (9, N+1), U (3, N), scaled."""
        nxs = 9 * (self.n + 1)
        return w[:nxs].reshape(9, self.n + 1, order="F"), w[nxs:].reshape(3, self.n, order="F")

    def node_slice(self, row: str) -> np.ndarray:
        """Indices in g of one kind of node row (all nodes)."""
        i0 = 0
        for name, size in self.rows:
            if name == row:
                base = self.nlp.rows.slice("node").start + i0
                return (base + np.arange(self.n + 1)[:, None] * self.ng_node + np.arange(size)).ravel()
            i0 += size
        raise KeyError(row)

    @property
    def end_slice(self) -> slice:
        """The rows of the end-state constraint in g."""
        return self.nlp.rows.slice("end")


_NLPS = PerModel(CACHE_PER_MODEL)


def window_nlp(
    model: Model, n: int, k: int, dt: float, torque_rate: bool, jit: bool, ipopt: dict,
    lim: Limits | None = None, st: FitSettings | None = None,
) -> WindowNLP:  # fmt: skip
    """The cached NLP for this window shape (built on first use); with ``lim`` and ``st``, only
    the node rows that bound something (``active_rows``)."""
    kern = kernel(model, k, dt, torque_rate, jit)
    active = active_rows(kern, lim, st) if lim is not None and st is not None else None
    key = (n, k, round(dt, 12), torque_rate, jit, repr(sorted(ipopt.items())), active)

    def build() -> WindowNLP:
        nlp = WindowNLP(kern, n, k * dt, ipopt, active)
        count_build("nlp")
        return nlp

    return _NLPS.get(model, key, build)


def inv(v: float | None) -> list[float]:
    return [1.0 / v if v else 0.0]


def stage_params(a_t: np.ndarray, d_t: np.ndarray, w_s: np.ndarray, s: int, n: int, k: int, w_j: float) -> np.ndarray:
    """(7k + 1, N + 1) stage parameters of the window starting at node s (see ``kernel.Kernel``)."""
    idx = (s + np.arange(n + 1))[:, None] * k + np.arange(k)  # (N+1, k) sample indices
    valid = idx < len(w_s)
    idx_c = np.minimum(idx, len(w_s) - 1)
    ws = np.where(valid, w_s[idx_c], 0.0)
    ws[n, 1:] = 0.0  # the terminal node has only its own sample
    q = np.concatenate(
        [
            a_t[idx_c].reshape(n + 1, 3 * k),  # per stage: sample by sample, x y z (CasADi's column-major (3, k))
            d_t[idx_c].reshape(n + 1, 3 * k),
            ws,
            np.full((n + 1, 1), w_j),
        ],
        axis=1,
    )
    q[n, -1] = 0.0  # no jerk at the terminal node
    return q.T



def bounds(nlp: WindowNLP, lim: Limits, st: FitSettings, scale: np.ndarray) -> tuple[np.ndarray, ...]:
    """Variable and constraint bounds (scaled) from the limits, tightened by the back-off."""
    b = st.backoff_rel
    n = nlp.n
    inf = np.inf

    def up(v: float | None) -> float:
        return inf if v is None else v * (1.0 - b)

    lo_a = -inf if lim.alpha_min is None else lim.alpha_min + b * abs(lim.alpha_min)
    hi_a = inf if lim.alpha_max is None else lim.alpha_max - b * abs(lim.alpha_max)
    xl = np.concatenate(
        [np.full(3, lo_a), np.full(3, -up(lim.speed) / scale[0]), np.full(3, -up(lim.accel) / scale[1])]
    )
    lbX = np.tile(xl[:, None], (1, n + 1))
    ubX = -lbX
    ubX[0:3] = hi_a
    uj = inf if lim.jerk is None else lim.jerk / scale[2]  # exact between nodes: no back-off needed
    lbx = nlp.pack(lbX, np.full((3, n), -uj))
    ubx = nlp.pack(ubX, np.full((3, n), uj))

    lbg = np.full(nlp.ng, -inf)
    ubg = np.full(nlp.ng, inf)

    kept = {name for name, _ in nlp.rows}

    def sym(row: str, v: float) -> None:
        if row not in kept:  # left out of this NLP: it bounds nothing
            return
        i = nlp.node_slice(row)
        lbg[i], ubg[i] = -v, v

    lbg[: 9 * n], ubg[: 9 * n] = 0.0, 0.0  # exact integration steps
    sym("tau", up(lim.torque))
    if lim.stall_torque is not None:
        sym("ts_plus", 1.0 - b)
        sym("ts_minus", 1.0 - b)
    sym("stroke", up(lim.stroke) * CM)
    if lim.cone is not None and "r22" in kept:
        lbg[nlp.node_slice("r22")] = math.cos(lim.cone * (1.0 - b))
    # The DK must stay real whatever the limits say.
    lbg[nlp.node_slice("margin")] = 0.0 if lim.dk_margin is None else lim.dk_margin * (1.0 + b)
    if st.drift_bound_m is not None:
        sym("drift", st.drift_bound_m * CM)
    if lim.torque_rate is not None:
        for row in ("tau_rate", "tau_rate_end"):
            sym(row, up(lim.torque_rate))
            i = nlp.node_slice(row)[-3:]  # the terminal node has no interval of its own
            lbg[i], ubg[i] = -inf, inf
    return lbx, ubx, lbg, ubg

