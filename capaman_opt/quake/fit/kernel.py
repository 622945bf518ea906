"""The per-node kernel of the fit's NLP: cost and constraints of one stage with exact derivatives.

Built once per model and grid (SX, compiled to C when a compiler is there, the libraries
cached on disk by ``model.compiled`` so that a later process loads them instead of
compiling again); the window NLPs (``window``) map it over their nodes. ``build_counts()`` says how many
kernels and NLPs this process has built.
"""

from __future__ import annotations

import time

import casadi as ca

from capaman_opt.caching import PerModel
from capaman_opt.model import compiled
from capaman_opt.model.kinematics import direct_kinematics
from capaman_opt.model.model import Model
from capaman_opt.quake.fit.nodes import phi_gamma

CM = 100.0  # strokes and drifts enter the NLP in cm: O(1) constraint values
# Rows of the per-node constraint vector g_i (see _Kernel); tau_rate(_end) only when that limit is set.
NODE_ROWS = (("tau", 3), ("ts_plus", 3), ("ts_minus", 3), ("stroke", 3), ("r22", 1), ("margin", 2), ("drift", 3))
N_GLOBAL = 12  # w_a (3), w_d (3), home (3), 1/stall_torque, 1/no_load_speed, 1/n_samples

CACHE_PER_MODEL = 8  # kernels (and window NLPs) kept per model, least recently used dropped first

_COUNTS = {"nlp": 0, "kernel": 0}


def build_counts() -> dict[str, int]:
    """NLPs (``nlpsol`` instances, one per window shape) and per-node kernels built since import."""
    return dict(_COUNTS)


def count_build(what: str) -> None:
    """Count one build of ``what`` ("nlp" or "kernel")."""
    _COUNTS[what] += 1


class Kernel:
    """Everything the NLP evaluates at one node, with its exact derivatives: SX, built once per model.

    A stage i holds z_i = (x_i, u_i) scaled: x = (alpha, alpha_dot / S_v, alpha_ddot / S_a) (9,)
    and u = jerk / S_j (3,). Its cost is the tracking error of the k target samples in
    [t_i, t_i + h) (exact states from x_i and u_i) plus the jerk penalty; its constraints
    are the node limits (``NODE_ROWS``). The NLP is block-separable in these stages
    apart from linear equalities, so its Jacobian and Hessian are assembled from the
    mapped per-stage blocks (``window.WindowNLP``): a few small compiled kernels serve
    every window length instead of AD through an N-node graph.
    """

    def __init__(self, model: Model, k: int, dt: float, torque_rate: bool, jit: bool) -> None:
        z = ca.SX.sym("z", 12)
        sc = ca.SX.sym("scale", 3)  # S_v, S_a, S_j
        nq = 7 * k + 1
        q = ca.SX.sym("q", nq)  # stage: a_t (3, k), d_t (3, k), w_s (k), w_j
        c = ca.SX.sym("c", N_GLOBAL)
        a_t, d_t = ca.reshape(q[0 : 3 * k], 3, k), ca.reshape(q[3 * k : 6 * k], 3, k)
        w_s, w_j = q[6 * k : 7 * k], q[7 * k]
        w_a, w_d, home, inv_ts, inv_ns = c[0:3], c[3:6], c[6:9], c[9:11], c[11]
        x = ca.vertcat(z[0:3], sc[0] * z[3:6], sc[1] * z[6:9])
        u = sc[2] * z[9:12]
        alpha, ad, add = x[0:3], x[3:6], x[6:9]

        xk = ca.SX.sym("x", 9)
        dk = direct_kinematics(model.robot, xk[0:3])
        pk = dk["pose"][0:3]
        acc_k = ca.jtimes(ca.jtimes(pk, xk[0:3], xk[3:6]), xk[0:6], xk[3:9])  # d2/dt2 of the DK, by AD
        kin = ca.Function("kin", [xk], [pk, acc_k, dk["s"], dk["R"][2, 2], dk["margin"]])
        pos, acc, stroke, r22, margin = kin(x)
        f = 0
        for m in range(k):
            if m == 0:
                pm, am = pos, acc
            else:
                phi, gam = phi_gamma(m * dt)
                pm, am = kin(ca.DM(phi) @ x + ca.DM(gam) @ u)[0:2]
            f += w_s[m] * (ca.dot(w_a, (am - a_t[:, m]) ** 2) + ca.dot(w_d, (pm - home - d_t[:, m]) ** 2))
        f = f * inv_ns + w_j * ca.sumsqr(z[9:12])
        tau = model.tau_fun(alpha, ad, add)
        rows = [
            tau,
            tau * inv_ts[0] + ad * inv_ts[1],  # |a| + |b| <= 1  <=>  |a + b| <= 1 and |a - b| <= 1
            tau * inv_ts[0] - ad * inv_ts[1],
            stroke * CM,
            r22,  # cos of the cone angle
            margin,
            (pos - home - d_t[:, 0]) * CM,
        ]
        self.rows = list(NODE_ROWS)
        if torque_rate:
            # The jerk jumps at nodes, so d tau / dt does too: bound it at both ends of the interval
            # (the end state is exact: x(t + h) = Phi x + Gam u).
            uk = ca.SX.sym("u", 3)
            tau_k = model.tau_fun(xk[0:3], xk[3:6], xk[6:9])
            rate = ca.Function("tau_rate", [xk, uk], [ca.jtimes(tau_k, xk, ca.vertcat(xk[3:9], uk))])
            phi_h, gam_h = phi_gamma(k * dt)
            rows.append(rate(x, u))
            rows.append(rate(ca.DM(phi_h) @ x + ca.DM(gam_h) @ u, u))
            self.rows += [("tau_rate", 3), ("tau_rate_end", 3)]
        g = ca.vertcat(*rows)
        self.ng, self.nq, self.k = g.shape[0], nq, k
        self._compile([z, sc, q, c], f, g, 6 if torque_rate else 0, jit)

    def _compile(self, ins: list, f: ca.SX, g: ca.SX, n_inexact: int, jit: bool) -> None:
        """The cost, gradient, Jacobian and Hessian Functions (C when ``jit`` and a compiler work).

        ``ins`` = (z, scale, q, c); the last ``n_inexact`` rows of ``g`` are left out of the Hessian.
        """
        lam = ca.SX.sym("lam", self.ng)
        sigma = ca.SX.sym("sigma")
        # The torque-rate rows' curvature (third derivatives of the inverse dynamics) would make the
        # Hessian kernel 10x larger (680k instructions, minutes to compile): it is left out, so IPOPT
        # sees an inexact Hessian only where a torque-rate bound is active.
        n_exact = self.ng - n_inexact
        hess = ca.triu(ca.hessian(sigma * f + ca.dot(lam[:n_exact], g[:n_exact]), ins[0])[0])
        jac = ca.jacobian(g, ins[0])
        t0 = time.perf_counter()
        names = ["z", "scale", "q", "c"]
        funs = [
            ca.Function("quake_fit_fg", ins, [f, g], names, ["f", "g"]),
            ca.Function("quake_fit_fgrad", ins, [f, ca.gradient(f, ins[0])], names, ["f", "grad_f"]),
            ca.Function("quake_fit_gjac", ins, [g, jac], names, ["g", "jac_g"]),
            ca.Function("quake_fit_hess", [*ins, sigma, lam], [hess], [*names, "sigma", "lam"], ["hess"]),
        ]
        self.jit_error = ""
        if jit and compiled.enabled():
            funs, self.jit_error = _compiled(funs)
        self.fg, self.fgrad, self.gjac, self.hess = funs
        self.build_time_s = time.perf_counter() - t0
        self.jit = jit and not self.jit_error and compiled.enabled()
        self.jac_sp, self.hess_sp = jac.sparsity(), hess.sparsity()


BETTER_OPT = "-O1"  # the Hessian kernel at -O1 runs 2-2.5x faster than at -O0, after about a minute of gcc
_BACKGROUND = [False]


def allow_background_compile(on: bool = True) -> None:
    """Let a fit start compiling the Hessian kernel at -O1 in the background for later runs.

    The command line turns this on (a user runs fits again); a library user or a test run
    keeps it off, so that no compiler outlives the process unasked. With no disk cache
    (``CAPAMAN_OPT_CACHE=off``) nothing is built in the background (``compiled.compile_later``).

    Parameters
    ----------
    on : allow it (True) or not.
    """
    _BACKGROUND[0] = bool(on)


def _compiled(funs: list[ca.Function]) -> tuple[list[ca.Function], str]:
    """(fg, fgrad, gjac, hess) compiled to C, and an error note ("" when all four were compiled).

    Compiled once per machine into the model's disk cache (a later process loads them at
    once), all four at the same time; the optimisation level falls with the graph's size,
    since gcc's time grows faster than the graph: the 70k-instruction Hessian takes 2 s at
    -O0 and a minute at -O1, so it is built at -O0 and, when allowed, at -O1 in the
    background for the next runs, which then load that. fg carries its reverse derivative:
    nlpsol differentiates the objective and constraints it is given (the other three only
    stand in for derivatives).
    """
    levels = [_opt_level(fn.n_instructions()) for fn in funs]
    better = compiled.cached(funs[3], BETTER_OPT) if levels[3] != BETTER_OPT else None
    todo = funs if better is None else funs[:3]
    built = compiled.compile_functions(todo, levels[: len(todo)], [True, False, False, False][: len(todo)])
    if better is not None:
        built.append(better)
    elif _BACKGROUND[0] and built[3] is not funs[3] and levels[3] != BETTER_OPT:
        compiled.compile_later(funs[3], BETTER_OPT)
    failed = any(b is fn for b, fn in zip(built, funs, strict=True))
    return built, "a kernel could not be compiled (see the warning); CasADi's virtual machine is used" if failed else ""


def _opt_level(n_instructions: int) -> str:
    """gcc's optimisation level for a kernel of this size (compile time vs run time, see ``Kernel``)."""
    if n_instructions <= 5_000:
        return "-O2"
    return "-O1" if n_instructions <= 30_000 else "-O0"


_KERNELS = PerModel(CACHE_PER_MODEL)


def _build_kernel(model: Model, k: int, dt: float, torque_rate: bool, jit: bool) -> Kernel:
    kern = Kernel(model, k, dt, torque_rate, jit)
    count_build("kernel")
    return kern


def kernel(model: Model, k: int, dt: float, torque_rate: bool, jit: bool) -> Kernel:
    """The per-node kernel for this model and grid (built on first use)."""
    key = (k, round(dt, 12) if k > 1 or torque_rate else None, torque_rate, jit)
    return _KERNELS.get(model, key, lambda: _build_kernel(model, k, dt, torque_rate, jit))
