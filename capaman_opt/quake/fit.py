"""Best feasible reproduction of an earthquake target: an optimal-control fit (CasADi/IPOPT).

When the full record cannot be played within the motors' and joints' limits, ``fit``
finds the crank motion whose platform acceleration tracks the target best, with the
displacement drift bounded, subject to every limit of ``limits.Limits``.

Transcription (MODEL.md section 10: the machine is open-loop unstable, so torques are
never integrated forward; they are outputs of the inverse dynamics):

- a uniform control grid of step ``h = k dt`` (``dt`` the target's step, ``k`` integer);
- state per node: crank angle, rate and acceleration (alpha, alpha_dot, alpha_ddot);
  control per interval: a constant crank jerk. The triple integrator is integrated
  exactly between nodes (equality constraints), so the motion between nodes is an
  exact cubic and the dense check evaluates exactly what the table will play;
- the tracking cost is evaluated at every target sample (nodes and, for ``k > 1``,
  the samples between them); platform acceleration of H is the second time
  derivative of the closed-form DK by AD;
- the limits are imposed at the nodes, backed off by ``backoff_rel`` so that the
  motion between nodes stays within the package's 0.1 % tolerance, then verified
  with ``limits.check`` on a dense evaluation (never claimed, always checked);
- long records are solved in overlapping windows; each window starts from the
  previous window's state (alpha, alpha_dot, alpha_ddot continuous at every join)
  and one compiled ``nlpsol`` per window length is reused for every window (the
  varying data are parameters and bounds).

The condition-number guard (``cond_max``) is not smooth and is not an NLP constraint;
it is verified densely like every other limit.

The drift bound applies to every translation axis (an unmapped one is tracked at home,
at rest, with ``unmapped_weight``): within it, the fit may shift the platform slowly
when that buys acceleration, e.g. raise it towards alpha = 90 deg, where the static
torque is lower. Tighten ``drift_bound_m`` or raise ``disp_weight`` to keep it centred.
"""

from __future__ import annotations

import math
import numbers
import os
import shutil
import tempfile
import time
import weakref
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import casadi as ca
import numpy as np
from scipy.interpolate import CubicSpline

from capaman_opt.errors import InputError, SolverError
from capaman_opt.limits import LimitCheck, Limits, check, describe_violation, violations
from capaman_opt.model.kinematics import direct_kinematics
from capaman_opt.model.model import Evaluation, Model
from capaman_opt.motion import Trajectory, uniform_times
from capaman_opt.quake import processing
from capaman_opt.quake.target import PlatformTarget

STATUSES = ("optimal", "not_converged", "limits_violated")
_CM = 100.0  # strokes and drifts enter the NLP in cm: O(1) constraint values


# ---------------------------------------------------------------------- settings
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
            return InputError(f"[quake.fit] {key}: {what}, got {getattr(self, key)!r}")

        for key in ("window_s", "control_dt_s", "tol"):
            v = getattr(self, key)
            if key == "control_dt_s" and v is None:
                continue
            if not _finite(v) or v <= 0:
                raise bad(key, "expected a positive number")
        for key in ("overlap_s", "accel_weight", "disp_weight", "unmapped_weight", "jerk_weight"):
            v = getattr(self, key)
            if not _finite(v) or v < 0:
                raise bad(key, "expected a number >= 0")
        if self.accel_weight == 0:
            raise bad("accel_weight", "expected a positive weight (the fit tracks acceleration)")
        if self.overlap_s >= self.window_s:
            raise InputError(
                f"[quake.fit] overlap_s: must be shorter than window_s = {self.window_s:g} s, got {self.overlap_s:g}"
            )
        if self.drift_bound_m is not None and (not _finite(self.drift_bound_m) or self.drift_bound_m <= 0):
            raise bad("drift_bound_m", "expected a positive bound (m) or None")
        if not _finite(self.backoff_rel) or not 0 <= self.backoff_rel < 0.1:
            raise bad("backoff_rel", "expected a fraction 0 <= backoff_rel < 0.1")
        p = tuple(self.periods_s)
        if len(p) != 2 or not all(_finite(x) for x in p) or not 0 < p[0] < p[1]:
            raise bad("periods_s", "expected [shortest, longest] with 0 < shortest < longest (s)")
        if isinstance(self.max_iter, bool) or not isinstance(self.max_iter, int) or self.max_iter < 1:
            raise bad("max_iter", "expected a whole number >= 1")
        for key in ("end_at_rest", "jit"):
            if not isinstance(getattr(self, key), bool):
                raise bad(key, "expected true or false")
        if not isinstance(self.ipopt, dict) or not all(isinstance(k, str) for k in self.ipopt):
            raise bad("ipopt", "expected a table of IPOPT options")

    # The ``[quake.fit]`` keys: the field names (drift_bound_m = false for no bound).
    @classmethod
    def from_section(cls, sec: Any) -> FitSettings:
        """Read a ``[quake.fit]``-like table through ``problem_file.Section`` getters.

        Every key is optional (defaults above); ``drift_bound_m = false`` removes the
        drift bound; ``[quake.fit.ipopt]`` passes IPOPT options through. Unknown keys
        are refused by ``sec.finish()`` with the nearest valid name.

        Raises
        ------
        InputError naming the file, line and key.
        """
        d = cls()
        kw: dict[str, Any] = {
            "window_s": sec.number("window_s", d.window_s, positive=True),
            "overlap_s": sec.number("overlap_s", d.overlap_s, nonnegative=True),
            "control_dt_s": sec.number("control_dt_s", d.control_dt_s, positive=True),
            "accel_weight": sec.number("accel_weight", d.accel_weight, positive=True),
            "disp_weight": sec.number("disp_weight", d.disp_weight, nonnegative=True),
            "unmapped_weight": sec.number("unmapped_weight", d.unmapped_weight, nonnegative=True),
            "jerk_weight": sec.number("jerk_weight", d.jerk_weight, nonnegative=True),
            "backoff_rel": sec.number("backoff_rel", d.backoff_rel, lo=0.0, hi=0.099),
            "max_iter": sec.number("max_iter", d.max_iter, integer=True, lo=1),
            "tol": sec.number("tol", d.tol, positive=True),
            "end_at_rest": sec.boolean("end_at_rest", d.end_at_rest),
            "jit": sec.boolean("jit", d.jit),
        }
        if "drift_bound_m" in sec and sec.raw("drift_bound_m") is False:
            kw["drift_bound_m"] = None
        elif "drift_bound_m" in sec and isinstance(sec.raw("drift_bound_m"), bool):
            raise sec.error("drift_bound_m", "expected a positive bound (m), or false for no bound, got true")
        else:
            kw["drift_bound_m"] = sec.number("drift_bound_m", d.drift_bound_m, positive=True)
        per = sec.array("periods_s", None, shape=(2,))
        if per is not None:
            if not 0 < per[0] < per[1]:
                raise sec.error("periods_s", f"expected [shortest, longest] with 0 < shortest < longest, got {per}")
            kw["periods_s"] = (float(per[0]), float(per[1]))
        opts = sec.raw("ipopt", {})
        if not isinstance(opts, dict) or not all(isinstance(v, (int, float, str)) for v in opts.values()):
            raise sec.error("ipopt", f"expected a table of IPOPT options (numbers or strings), got {opts!r}")
        kw["ipopt"] = dict(opts)
        sec.finish()
        if kw["overlap_s"] >= kw["window_s"]:
            raise sec.error(
                "overlap_s", f"must be shorter than window_s = {kw['window_s']:g} s, got {kw['overlap_s']:g}"
            )
        try:
            return cls(**kw)
        except InputError as e:  # cross-field checks: point at the key the message names
            key = str(e).removeprefix("[quake.fit] ").split(":")[0]
            raise sec.error(key if key in sec else None, str(e).split(": ", 1)[-1]) from None

    def to_dict(self) -> dict:
        """JSON-friendly dictionary of the settings (file keys)."""
        d = asdict(self)
        d["periods_s"] = list(self.periods_s)
        return d


# ---------------------------------------------------------------------- result
@dataclass
class FitResult:
    """Outcome of ``fit``.

    Attributes
    ----------
    status : "optimal" (every window converged and the dense check passed),
        "not_converged" (a window's IPOPT solve failed; see ``message`` and
        ``stats["windows"]``) or "limits_violated" (the dense check found a limit
        exceeded beyond 0.1 %, or the home pose at rest already breaks one).
    optimal : status == "optimal".
    message : what happened, in the user's terms (failed windows, violated and binding limits).
    trajectory : crank motion at the target's samples ``target.t`` (table time, SI).
    evaluation : ``model.evaluate`` of the dense resampling that ``checks`` were computed on.
    checks : ``limits.check`` of the dense evaluation (exact crank jerk supplied).
    fidelity : per mapped axis name, ``processing.fidelity`` of target vs achieved
        acceleration (table time, periods scaled by the target's time scale).
    achieved_accel : (N, n_axes) platform acceleration of H on the mapped axes (m/s^2).
    achieved_disp : (N, n_axes) displacement of H from home on the mapped axes (m).
    stats : windows (list of per-window dicts: index, t_start_s, t_end_s, nodes,
        iterations, return_status, success, objective, solve_time_s), n_windows,
        nlp_builds (NLPs built by this call: one per window shape, reused by every window),
        kernel_builds (per-node kernels compiled by this call), build_time_s, solve_time_s, jit,
        control_dt_s, samples_per_interval, dense_rate_hz, dynamics_residual.
    settings : the settings used (``FitSettings.to_dict()``).
    nodes : the exact piecewise-cubic motion: ``t`` (M+1,) node times (s), ``alpha``,
        ``alpha_dot``, ``alpha_ddot`` (M+1, 3) node states (rad, rad/s, rad/s^2) and
        ``jerk`` (M, 3) constant crank jerk on each interval (rad/s^3).
    """

    status: str
    optimal: bool
    message: str
    trajectory: Trajectory
    evaluation: Evaluation
    checks: list[LimitCheck]
    fidelity: dict
    achieved_accel: np.ndarray
    achieved_disp: np.ndarray
    stats: dict
    settings: dict
    nodes: dict = field(default_factory=dict)
    _model: Model | None = field(default=None, repr=False)
    _t_end: float = field(default=0.0, repr=False)

    def sample(self, t: np.ndarray) -> Trajectory:
        """The crank motion at times t (s, within [0, duration]), exactly (piecewise cubic)."""
        t = np.asarray(t, dtype=float)
        t0, eps = float(self.nodes["t"][0]), 1e-9 * max(1.0, self._t_end)
        if t.ndim != 1 or t.size == 0 or not np.all(np.isfinite(t)):
            raise InputError("t: expected a non-empty 1-D array of finite times (s)")
        if t.min() < t0 - eps or t.max() > self._t_end + eps:
            raise InputError(
                f"t: the fitted motion is defined on [{t0:g}, {self._t_end:g}] s, got {t.min():g}..{t.max():g}"
            )
        return _sample_nodes(self.nodes, t)

    def resample(self, rate_hz: float) -> tuple[Trajectory, Evaluation]:
        """The motion at ``rate_hz`` over the whole duration, and its evaluation (for export).

        Parameters
        ----------
        rate_hz : sampling rate (Hz), e.g. ``[export] rate_hz``.

        Returns
        -------
        (Trajectory, Evaluation) on ``motion.uniform_times(duration, rate_hz)``.
        """
        if not _finite(rate_hz) or rate_hz <= 0:
            raise InputError(f"rate_hz: expected a positive rate (Hz), got {rate_hz!r}")
        if self._model is None:
            raise InputError("resample: this result carries no model")
        t0 = float(self.nodes["t"][0])
        tr = self.sample(uniform_times(self._t_end - t0, rate_hz, t0))
        return tr, self._model.evaluate(tr)


# ---------------------------------------------------------------------- exact triple integrator
def _phi_gamma(tau: Any) -> tuple[Any, Any]:
    """Transition of x = (alpha, alpha_dot, alpha_ddot) (9,) over tau under constant jerk u (3,).

    Works for floats (numpy) and CasADi symbols. x(t + tau) = Phi x(t) + Gam u.
    """
    if isinstance(tau, (ca.SX, ca.MX)):
        eye, zero = ca.DM.eye(3), ca.DM.zeros(3, 3)
        phi = ca.vertcat(
            ca.horzcat(eye, tau * eye, tau**2 / 2 * eye),
            ca.horzcat(zero, eye, tau * eye),
            ca.horzcat(zero, zero, eye),
        )
        gam = ca.vertcat(tau**3 / 6 * eye, tau**2 / 2 * eye, tau * eye)
        return phi, gam
    eye, zero = np.eye(3), np.zeros((3, 3))
    phi = np.block([[eye, tau * eye, tau**2 / 2 * eye], [zero, eye, tau * eye], [zero, zero, eye]])
    gam = np.vstack([tau**3 / 6 * eye, tau**2 / 2 * eye, tau * eye])
    return phi, gam


def _sample_nodes(nodes: dict, t: np.ndarray) -> Trajectory:
    """Exact evaluation of the piecewise cubic at times t (s)."""
    tn = nodes["t"]
    h = float(tn[1] - tn[0])
    m = len(tn) - 1
    i = np.clip(np.floor((t - tn[0]) / h + 1e-9).astype(int), 0, m - 1)
    tau = (t - tn[i])[:, None]
    a, v, c, j = nodes["alpha"][i], nodes["alpha_dot"][i], nodes["alpha_ddot"][i], nodes["jerk"][i]
    return Trajectory(
        t=t,
        alpha=a + v * tau + c * tau**2 / 2 + j * tau**3 / 6,
        alpha_dot=v + c * tau + j * tau**2 / 2,
        alpha_ddot=c + j * tau,
    )


def _jerk_at(nodes: dict, t: np.ndarray) -> np.ndarray:
    tn = nodes["t"]
    h = float(tn[1] - tn[0])
    i = np.clip(np.floor((t - tn[0]) / h + 1e-9).astype(int), 0, len(tn) - 2)
    return nodes["jerk"][i]


# ---------------------------------------------------------------------- the NLP of one window length
# Rows of the per-node constraint vector g_i (see _Kernel); tau_rate(_end) only when that limit is set.
_NODE_ROWS = (("tau", 3), ("ts_plus", 3), ("ts_minus", 3), ("stroke", 3), ("r22", 1), ("margin", 2), ("drift", 3))
_N_GLOBAL = 12  # w_a (3), w_d (3), home (3), 1/stall_torque, 1/no_load_speed, 1/n_samples


def _jit_options(jit: bool) -> dict:
    """CasADi JIT options (C compiled at -O0: seconds to build, ~7x faster than the VM), or none."""
    if not jit or (shutil.which("gcc") is None and shutil.which("cc") is None):
        return {}
    return {
        "jit": True,
        "compiler": "shell",
        "jit_temp_suffix": True,  # concurrent processes must not share temporary files
        "jit_options": {"flags": ["-O0"], "verbose": False, "directory": tempfile.gettempdir() + os.sep},
    }


class _Kernel:
    """Everything the NLP evaluates at one node, with its exact derivatives: SX, built once per model.

    A stage i holds z_i = (x_i, u_i) scaled: x = (alpha, alpha_dot / S_v, alpha_ddot / S_a) (9,)
    and u = jerk / S_j (3,). Its cost is the tracking error of the k target samples in
    [t_i, t_i + h) (exact states from x_i and u_i) plus the jerk penalty; its constraints
    are the node limits (``_NODE_ROWS``). The NLP is block-separable in these stages
    apart from linear equalities, so its Jacobian and Hessian are assembled from the
    mapped per-stage blocks (``_WindowNLP``): a few small compiled kernels serve
    every window length instead of AD through an N-node graph.
    """

    def __init__(self, model: Model, k: int, dt: float, torque_rate: bool, jit: bool) -> None:
        z = ca.SX.sym("z", 12)
        sc = ca.SX.sym("scale", 3)  # S_v, S_a, S_j
        nq = 7 * k + 1
        q = ca.SX.sym("q", nq)  # stage: a_t (3, k), d_t (3, k), w_s (k), w_j
        c = ca.SX.sym("c", _N_GLOBAL)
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
                phi, gam = _phi_gamma(m * dt)
                pm, am = kin(ca.DM(phi) @ x + ca.DM(gam) @ u)[0:2]
            f += w_s[m] * (ca.dot(w_a, (am - a_t[:, m]) ** 2) + ca.dot(w_d, (pm - home - d_t[:, m]) ** 2))
        f = f * inv_ns + w_j * ca.sumsqr(z[9:12])
        tau = model.tau_fun(alpha, ad, add)
        rows = [
            tau,
            tau * inv_ts[0] + ad * inv_ts[1],  # |a| + |b| <= 1  <=>  |a + b| <= 1 and |a - b| <= 1
            tau * inv_ts[0] - ad * inv_ts[1],
            stroke * _CM,
            r22,  # cos of the cone angle
            margin,
            (pos - home - d_t[:, 0]) * _CM,
        ]
        self.rows = list(_NODE_ROWS)
        if torque_rate:
            # The jerk jumps at nodes, so d tau / dt does too: bound it at both ends of the interval
            # (the end state is exact: x(t + h) = Phi x + Gam u).
            uk = ca.SX.sym("u", 3)
            tau_k = model.tau_fun(xk[0:3], xk[3:6], xk[6:9])
            rate = ca.Function("tau_rate", [xk, uk], [ca.jtimes(tau_k, xk, ca.vertcat(xk[3:9], uk))])
            phi_h, gam_h = _phi_gamma(k * dt)
            rows.append(rate(x, u))
            rows.append(rate(ca.DM(phi_h) @ x + ca.DM(gam_h) @ u, u))
            self.rows += [("tau_rate", 3), ("tau_rate_end", 3)]
        g = ca.vertcat(*rows)
        self.ng, self.nq, self.k = g.shape[0], nq, k
        lam = ca.SX.sym("lam", self.ng)
        sigma = ca.SX.sym("sigma")
        # The torque-rate rows' curvature (third derivatives of the inverse dynamics) would make the
        # Hessian kernel 10x larger (680k instructions, minutes to compile): it is left out, so IPOPT
        # sees an inexact Hessian only where a torque-rate bound is active.
        n_exact = self.ng - (6 if torque_rate else 0)
        hess = ca.triu(ca.hessian(sigma * f + ca.dot(lam[:n_exact], g[:n_exact]), z)[0])
        jac = ca.jacobian(g, z)
        t0 = time.perf_counter()
        ins, names = [z, sc, q, c], ["z", "scale", "q", "c"]

        def build(opts: dict) -> None:
            self.fg = ca.Function("quake_fit_fg", ins, [f, g], names, ["f", "g"], opts)
            self.fgrad = ca.Function("quake_fit_fgrad", ins, [f, ca.gradient(f, z)], names, ["f", "grad_f"], opts)
            self.gjac = ca.Function("quake_fit_gjac", ins, [g, jac], names, ["g", "jac_g"], opts)
            self.hess = ca.Function(
                "quake_fit_hess", [*ins, sigma, lam], [hess], [*names, "sigma", "lam"], ["hess"], opts
            )

        opts = _jit_options(jit)
        self.jit_error = ""
        try:
            build(opts)
        except RuntimeError as e:  # a compiler that fails: the virtual machine computes the same
            if not opts:
                raise
            self.jit_error = str(e).strip().splitlines()[-1][:300]
            opts = {}
            build(opts)
        self.build_time_s = time.perf_counter() - t0
        self.jit = bool(opts)
        self.jac_sp, self.hess_sp = jac.sparsity(), hess.sparsity()


_KERNELS: weakref.WeakKeyDictionary[Model, dict] = weakref.WeakKeyDictionary()
_NLPS: weakref.WeakKeyDictionary[Model, dict] = weakref.WeakKeyDictionary()
NLP_BUILDS = 0  # NLPs (nlpsol instances) built by this module since import; one per window shape
KERNEL_BUILDS = 0  # per-node kernels built (compiled) since import; one per model and grid ratio k


def _kernel(model: Model, k: int, dt: float, torque_rate: bool, jit: bool) -> _Kernel:
    global KERNEL_BUILDS
    cache = _KERNELS.setdefault(model, {})
    key = (k, round(dt, 12) if k > 1 or torque_rate else None, torque_rate, jit)
    if key not in cache:
        cache[key] = _Kernel(model, k, dt, torque_rate, jit)
        KERNEL_BUILDS += 1
    return cache[key]


def _block_matrix(
    blocks: ca.MX, sp: ca.Sparsity, n_stages: int, nrow: int, row0: int, row_step: int, n: int
) -> tuple[ca.MX, int]:
    """Scatter mapped per-stage blocks (local columns z_i = (x_i, u_i)) into the NLP's variable order.

    ``blocks`` is the (r, 12 n_stages) output of a mapped kernel, each block with sparsity
    ``sp``; stage i's rows go to ``row0 + i row_step`` (row_step = 0: the Hessian, whose
    rows are variables too). The terminal stage n has no u: its u columns are dropped.
    """
    lr, lc = (np.array(v) for v in sp.get_triplet())
    nnz = lr.size
    nx = 9 * (n + 1) + 3 * n
    rows, cols, src = [], [], []
    for i in range(n_stages):
        keep = np.ones(nnz, bool) if i < n else (lc < 9) & (lr < 9 if row_step == 0 else True)

        def glob(local: np.ndarray, i: int = i) -> np.ndarray:
            return np.where(local < 9, 9 * i + local, 9 * (n + 1) + 3 * i + (local - 9))

        r = glob(lr) if row_step == 0 else row0 + i * row_step + lr
        rows.append(r[keep])
        cols.append(glob(lc)[keep])
        src.append(i * nnz + np.flatnonzero(keep))
    rows, cols, src = np.concatenate(rows), np.concatenate(cols), np.concatenate(src)
    order = np.lexsort((rows, cols))  # CasADi stores nonzeros column by column
    spg = ca.Sparsity.triplet(nrow, nx, rows[order].tolist(), cols[order].tolist())
    return ca.MX(spg, blocks.nz[src[order].tolist()]), nx


class _WindowNLP:
    """The NLP of one window of N control intervals, built once per window shape.

    Variables (scaled): X (9, N+1) node states, U (3, N) jerks, stacked column-major.
    Parameters: scales (3), global weights and data (``_N_GLOBAL``), per-stage target
    samples and weights (nq, N+1), and the end time inside the last interval. The
    limits and the fixed initial state are bounds, set per call.
    Constraints: exact triple-integrator steps (9N), node limits (ng (N+1)), end state (9).
    """

    def __init__(self, kern: _Kernel, n: int, h: float, opts: dict) -> None:
        self.n, self.k, self.h, self.kern = n, kern.k, h, kern
        ng, nq = kern.ng, kern.nq
        nx = 9 * (n + 1) + 3 * n
        w = ca.MX.sym("w", nx)
        p = ca.MX.sym("p", 3 + _N_GLOBAL + nq * (n + 1) + 1)
        sc, c = p[0:3], p[3 : 3 + _N_GLOBAL]
        q = ca.reshape(p[3 + _N_GLOBAL : 3 + _N_GLOBAL + nq * (n + 1)], nq, n + 1)
        t_end = p[-1]
        xs = ca.reshape(w[: 9 * (n + 1)], 9, n + 1)
        us = ca.reshape(w[9 * (n + 1) :], 3, n)
        z = ca.vertcat(xs, ca.horzcat(us, ca.MX.zeros(3, 1)))  # the terminal stage has no jerk

        dsc = ca.vertcat(ca.MX.ones(3), sc[0] * ca.MX.ones(3), sc[1] * ca.MX.ones(3))
        xp, up = xs * ca.repmat(dsc, 1, n + 1), us * sc[2]
        phi, gam = _phi_gamma(h)
        dyn = ca.vec((ca.DM(phi) @ xp[:, :-1] + ca.DM(gam) @ up) / ca.repmat(dsc, 1, n) - xs[:, 1:])
        phe, gae = _phi_gamma(t_end)
        end = (phe @ xp[:, n - 1] + gae @ up[:, n - 1]) / dsc  # state where the target ends
        lin = ca.vertcat(dyn, end)
        j_lin = ca.jacobian(lin, w)

        mode = ("thread", 2) if n >= 64 else ("serial",)  # two threads: the kernels dominate an iteration
        fv, gv = kern.fg.map(n + 1, *mode)(z, sc, q, c)
        f = ca.sum2(fv)
        g = ca.vertcat(dyn, ca.vec(gv), end)
        fv2, gf = kern.fgrad.map(n + 1, *mode)(z, sc, q, c)
        gv2, jg = kern.gjac.map(n + 1, *mode)(z, sc, q, c)
        grad = ca.vertcat(ca.vec(gf[0:9, :]), ca.vec(gf[9:12, 0:n]))
        j_node, _ = _block_matrix(jg, kern.jac_sp, n + 1, ng * (n + 1), 0, ng, n)
        jac = ca.vertcat(j_lin[0 : 9 * n, :], j_node, j_lin[9 * n :, :])
        g2 = ca.vertcat(dyn, ca.vec(gv2), end)
        lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", g.shape[0])
        lam = ca.reshape(lam_g[9 * n : 9 * n + ng * (n + 1)], ng, n + 1)
        hb = kern.hess.map(n + 1, *mode)(z, sc, q, c, lam_f, lam)
        hess, _ = _block_matrix(hb, kern.hess_sp, n + 1, nx, 0, 0, n)

        self.ng_node, self.nq, self.nx, self.ng = ng, nq, nx, g.shape[0]
        self.rows = kern.rows
        xo = {"x": w, "p": p}
        custom = {
            "grad_f": ca.Function("grad_f", [w, p], [ca.sum2(fv2), grad], ["x", "p"], ["f", "grad_f_x"]),
            "jac_g": ca.Function("jac_g", [w, p], [g2, jac], ["x", "p"], ["g", "jac_g_x"]),
            "hess_lag": ca.Function(
                "hess_lag", [w, p, lam_f, lam_g], [hess], ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"]
            ),
        }
        t0 = time.perf_counter()
        self.solver = ca.nlpsol(f"quake_fit_N{n}", "ipopt", {**xo, "f": f, "g": g}, {**opts, **custom})
        self.build_time_s = time.perf_counter() - t0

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
                base = 9 * self.n + i0
                return (base + np.arange(self.n + 1)[:, None] * self.ng_node + np.arange(size)).ravel()
            i0 += size
        raise KeyError(row)

    @property
    def end_slice(self) -> slice:
        """The rows of the end-state constraint in g."""
        return slice(self.ng - 9, self.ng)


def _window_nlp(
    model: Model, n: int, k: int, dt: float, torque_rate: bool, jit: bool, opts: dict
) -> tuple[_WindowNLP, bool]:
    """The cached NLP for this window shape (built on first use); True when it was built now."""
    global NLP_BUILDS
    cache = _NLPS.setdefault(model, {})
    key = (n, k, round(dt, 12), torque_rate, jit, repr(sorted(opts["ipopt"].items())))
    if key in cache:
        return cache[key], False
    nlp = _WindowNLP(_kernel(model, k, dt, torque_rate, jit), n, k * dt, opts)
    NLP_BUILDS += 1
    cache[key] = nlp
    return nlp, True


# ---------------------------------------------------------------------- the fit
def fit(
    target: PlatformTarget,
    model: Model,
    limits: Limits,
    *,
    settings: FitSettings | None = None,
    progress: Callable[[dict], None] | None = None,
) -> FitResult:
    """Best feasible reproduction of a platform target within every limit.

    The motion starts at home at rest (``target.home_alpha``, alpha_dot = alpha_ddot = 0)
    at ``target.t[0]`` and, with ``end_at_rest``, is back there at rest at the last sample.

    Parameters
    ----------
    target : the translation of H to reproduce (table time, SI), uniform samples.
    model : the robot's Functions (its Robot must be the one the target was built for).
    limits : bounds (SI); every bound set is a constraint.
    settings : fit settings (default ``FitSettings()``).
    progress : called after each window with ``{"window", "n_windows", "t_start_s",
        "t_end_s", "iterations", "objective", "return_status", "success", "solve_time_s"}``.

    Returns
    -------
    FitResult; its status says whether it is optimal, not converged or over a limit.

    Raises
    ------
    InputError for a malformed target (non-uniform time, home pose that is not the DK of
    ``home_alpha``, zero acceleration on a mapped axis, start or end farther from home
    than the drift bound). SolverError when a failed window leaves the DK's validity
    region so that no evaluation exists.
    """
    st = settings or FitSettings()
    n_t = _check_target(target, model, st)
    dt = target.dt
    t0 = float(target.t[0])
    home_alpha = np.asarray(target.home_alpha, float)
    home_pos = model.direct(home_alpha)["pose"][0, :3]
    axes_idx = target.axis_index

    # Rest at home must itself be within limits, or no motion from it can be.
    rest = _rest_violations(model, limits, home_alpha)
    if rest:
        words = "; ".join(describe_violation(c) for c in rest)
        return _rest_result(
            target, model, limits, st,
            f"infeasible before any motion: at the home pose at rest, {words}. No motion from home can "
            "respect these limits; relax them or choose another home pose.",
        )  # fmt: skip

    # Control grid: h = k dt; M intervals cover the target (the last may run past its end).
    k = 1 if st.control_dt_s is None else max(1, int(round(st.control_dt_s / dt)))
    h = k * dt
    m_int = max(1, math.ceil((n_t - 1) / k))
    n_pad = m_int * k + 1
    n_win = max(1, int(round(st.window_s / h)))
    if m_int <= n_win:
        n_win = m_int
        starts = [0]
    else:
        step = max(1, n_win - int(round(st.overlap_s / h)))
        starts = [0]
        while starts[-1] + n_win < m_int:
            # The last window ends at the last node: every window has the same N (one NLP).
            starts.append(min(starts[-1] + step, m_int - n_win))

    # Targets on all three translation axes (unmapped: home, at rest), padded past the end.
    a_t = np.zeros((n_pad, 3))
    d_t = np.zeros((n_pad, 3))
    a_t[:n_t, axes_idx] = target.accel
    d_t[:n_t, axes_idx] = target.disp
    d_t[n_t:] = d_t[n_t - 1]
    w_s = np.zeros(n_pad)
    w_s[:n_t] = 1.0
    a_ref = float(np.max(np.abs(target.accel)))
    d_ref = st.drift_bound_m if st.drift_bound_m is not None else 0.01
    axis_w = np.array([1.0 if i in axes_idx else st.unmapped_weight for i in range(3)])
    w_a = st.accel_weight * axis_w / a_ref**2
    w_d = st.disp_weight * axis_w / d_ref**2

    # Warm start and scales: the IK of the target on the nodes, clipped to the limits.
    ref = _ik_reference(model, limits, target, home_pos, d_t[::k], h, home_alpha)
    scale = np.array([
        _scale_of(ref["alpha_dot"], limits.speed, 0.1),
        _scale_of(ref["alpha_ddot"], limits.accel, 1.0),
        _scale_of(ref["jerk"], limits.jerk, 10.0),
    ])  # fmt: skip
    dscale = np.concatenate([np.ones(3), np.full(3, scale[0]), np.full(3, scale[1])])
    ref_x = np.vstack([ref["alpha"].T, ref["alpha_dot"].T / scale[0], ref["alpha_ddot"].T / scale[1]])
    ref_u = ref["jerk"].T / scale[2]

    opts = _solver_options(st)
    builds0, kbuilds0, tb = NLP_BUILDS, KERNEL_BUILDS, time.perf_counter()
    nlp, _ = _window_nlp(model, n_win, k, dt, limits.torque_rate is not None, st.jit, opts)
    build_time = time.perf_counter() - tb
    lbx0, ubx0, lbg0, ubg0 = _bounds(nlp, limits, st, scale)
    glob = np.concatenate(
        [w_a, w_d, home_pos, _inv(limits.stall_torque), _inv(limits.no_load_speed), [1 / (n_win * k + 1)]]
    )

    X_all = np.zeros((9, m_int + 1))
    U_all = np.zeros((3, m_int))
    X_all[:, 0] = np.concatenate([home_alpha, np.zeros(6)])  # physical; rest at home
    windows: list[dict] = []
    prev: tuple[int, np.ndarray, np.ndarray] | None = None  # (start, X scaled, U scaled)
    t_solve = time.perf_counter()
    for wi, s in enumerate(starts):
        e = s + n_win
        nxt = starts[wi + 1] if wi + 1 < len(starts) else e
        last = wi == len(starts) - 1
        # Warm start: the previous window's solution where it overlaps, the IK reference after.
        Xg, Ug = ref_x[:, s : e + 1].copy(), ref_u[:, s:e].copy()
        if prev is not None:
            ps, pX, pU = prev
            ov = ps + pX.shape[1] - 1 - s  # overlapping intervals
            Xg[:, : ov + 1] = pX[:, s - ps :]
            Ug[:, :ov] = pU[:, s - ps :]
        x0 = X_all[:, s].copy()  # physical state committed by the previous window (or rest at home)
        x0s = x0 / dscale
        Xg[:, 0] = x0s
        lbx, ubx = lbx0.copy(), ubx0.copy()
        lbx[:9], ubx[:9] = x0s, x0s  # initial state fixed: continuity at the join
        lbg, ubg = lbg0.copy(), ubg0.copy()
        t_end = h
        if last and st.end_at_rest:
            rest_x = np.concatenate([home_alpha, np.zeros(6)])
            lbg[nlp.end_slice], ubg[nlp.end_slice] = rest_x, rest_x
            t_end = (n_t - 1 - (m_int - 1) * k) * dt
        q = _stage_params(a_t, d_t, w_s, s, n_win, k, st.jerk_weight / (3 * n_win))
        p = np.concatenate([scale, glob, q.ravel(order="F"), [t_end]])
        tw = time.perf_counter()
        sol = nlp.solver(x0=nlp.pack(Xg, Ug), p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        stats = nlp.solver.stats()
        dt_w = time.perf_counter() - tw
        w = np.array(sol["x"]).ravel()
        Xs, Us = nlp.unpack(w)
        info = {
            "window": wi,
            "n_windows": len(starts),
            "t_start_s": t0 + s * h,
            "t_end_s": t0 + min(e * h, (n_t - 1) * dt),
            "nodes": n_win + 1,
            "iterations": int(stats.get("iter_count", -1)),
            "objective": float(sol["f"]),
            "return_status": str(stats.get("return_status", "unknown")),
            "success": bool(stats.get("success", False)),
            "solve_time_s": dt_w,
        }
        windows.append(info)
        if progress is not None:
            progress(dict(info))
        keep = (nxt - s) if not last else n_win
        X_all[:, s : s + keep + 1] = Xs[:, : keep + 1] * dscale[:, None]
        X_all[:, s] = x0  # bit-exact continuity with the committed state
        U_all[:, s : s + keep] = Us[:, :keep] * scale[2]
        prev = (s, Xs, Us)
    solve_time = time.perf_counter() - t_solve

    nodes = {
        "t": t0 + h * np.arange(m_int + 1),
        "alpha": X_all[0:3].T.copy(),
        "alpha_dot": X_all[3:6].T.copy(),
        "alpha_ddot": X_all[6:9].T.copy(),
        "jerk": U_all.T.copy(),
    }
    phi, gam = _phi_gamma(h)
    resid = X_all[:, 1:] - (phi @ X_all[:, :-1] + gam @ U_all)
    stats_out = {
        "windows": windows,
        "n_windows": len(starts),
        "nlp_builds": NLP_BUILDS - builds0,
        "kernel_builds": KERNEL_BUILDS - kbuilds0,
        "build_time_s": build_time,
        "jit": nlp.kern.jit,
        "jit_error": nlp.kern.jit_error,
        "solve_time_s": solve_time,
        "control_dt_s": h,
        "samples_per_interval": k,
        "nodes_per_window": n_win + 1,
        "dynamics_residual": {
            "alpha_rad": float(np.max(np.abs(resid[0:3]))),
            "alpha_dot_radps": float(np.max(np.abs(resid[3:6]))),
            "alpha_ddot_radps2": float(np.max(np.abs(resid[6:9]))),
        },
    }
    return _finish(target, model, limits, st, nodes, windows, stats_out)


# ---------------------------------------------------------------------- helpers
def _finite(v: Any) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_)) and math.isfinite(v)


def _check_target(target: PlatformTarget, model: Model, st: FitSettings) -> int:
    t = np.asarray(target.t, float)
    n = t.size
    if n < 3:
        raise InputError(f"target: expected at least 3 samples, got {n}")
    dt = target.dt
    if not dt > 0 or np.max(np.abs(np.diff(t) - dt)) > 1e-6 * dt:
        raise InputError("target.t: expected uniform, increasing table time")
    for name in ("disp", "vel", "accel"):
        if not np.all(np.isfinite(getattr(target, name))):
            raise InputError(f"target.{name}: expected finite values")
    for j, ax in enumerate(target.axes):
        if not np.max(np.abs(target.accel[:, j])) > 0:
            raise InputError(f"target.accel: axis {ax} is zero everywhere; nothing to reproduce on it")
    home = model.direct(np.asarray(target.home_alpha, float))["pose"][0]
    if np.max(np.abs(home[:3] - np.asarray(target.home_pose, float)[:3])) > 1e-6:
        raise InputError(
            f"target.home_pose: {np.round(target.home_pose[:3], 6).tolist()} m is not the DK of home_alpha "
            f"({np.round(home[:3], 6).tolist()} m): the target was built for another robot"
        )
    b = st.drift_bound_m
    if b is not None:
        ends = [("first", 0)] + ([("last", n - 1)] if st.end_at_rest else [])
        for word, i in ends:
            d = float(np.max(np.abs(target.disp[i])))
            if d > b:
                raise InputError(
                    f"target.disp: the {word} sample is {d:.4g} m from home, beyond drift_bound_m = {b:g} m; "
                    "the table starts (and ends) at home at rest"
                )
    return n


def _rest_violations(model: Model, limits: Limits, home_alpha: np.ndarray) -> list[LimitCheck]:
    z = np.zeros((2, 3))
    ev = model.evaluate(Trajectory(np.array([0.0, 1.0]), np.tile(home_alpha, (2, 1)), z, z))
    return violations(check(ev, limits, jerk=z, torque_rate=z))


def _rest_result(target: PlatformTarget, model: Model, limits: Limits, st: FitSettings, message: str) -> FitResult:
    n = len(target.t)
    z = np.zeros((n, 3))
    tr = Trajectory(np.asarray(target.t, float), np.tile(target.home_alpha, (n, 1)), z, z)
    ev = model.evaluate(tr)
    nodes = {"t": tr.t, "alpha": tr.alpha, "alpha_dot": z, "alpha_ddot": z, "jerk": z[:-1]}
    checks = check(ev, limits, jerk=z, torque_rate=z)
    zero = np.zeros((n, len(target.axes)))
    return FitResult(
        status="limits_violated",
        optimal=False,
        message=message,
        trajectory=tr,
        evaluation=ev,
        checks=checks,
        fidelity=_fidelity(target, zero, st),
        achieved_accel=zero,
        achieved_disp=zero,
        stats={"windows": [], "n_windows": 0, "nlp_builds": 0},
        settings=st.to_dict(),
        nodes=nodes,
        _model=model,
        _t_end=float(tr.t[-1]),
    )


def _fidelity(target: PlatformTarget, achieved: np.ndarray, st: FitSettings) -> dict:
    periods = np.geomspace(st.periods_s[0], st.periods_s[1], 30) * target.time_scale
    return {
        ax: processing.fidelity(target.accel[:, j], achieved[:, j], target.dt, periods=periods)
        for j, ax in enumerate(target.axes)
    }


def _scale_of(x: np.ndarray, bound: float | None, floor: float) -> float:
    s = float(np.max(np.abs(x))) if np.all(np.isfinite(x)) else floor
    if bound is not None:
        s = min(s, bound)
    return max(s, floor)


def _ik_reference(
    model: Model,
    limits: Limits,
    target: PlatformTarget,
    home_pos: np.ndarray,
    d_nodes: np.ndarray,
    h: float,
    home_alpha: np.ndarray,
) -> dict[str, np.ndarray]:
    """Crank motion of the exact reproduction on the nodes (warm start), clipped to the limits."""
    pos = home_pos + d_nodes
    ik = model.inverse(pos, ("x", "y", "z"), alpha0=home_alpha)
    alpha = ik.alpha.copy()
    good = ik.converged & np.all(np.isfinite(alpha), axis=1)
    last = home_alpha
    for i in range(alpha.shape[0]):  # unreachable samples hold the last reachable angles
        if good[i]:
            last = alpha[i]
        else:
            alpha[i] = last
    lo = limits.alpha_min if limits.alpha_min is not None else -np.inf
    hi = limits.alpha_max if limits.alpha_max is not None else np.inf
    alpha = np.clip(alpha, lo, hi)
    tn = h * np.arange(alpha.shape[0])
    if alpha.shape[0] >= 4:
        sp = CubicSpline(tn, alpha, axis=0)
        ad, add = sp(tn, 1), sp(tn, 2)
        jerk = 6.0 * sp.c[0]  # the spline's constant third derivative on each interval
    else:
        ad, add, jerk = np.zeros_like(alpha), np.zeros_like(alpha), np.zeros((alpha.shape[0] - 1, 3))
    if limits.speed is not None:
        ad = np.clip(ad, -limits.speed, limits.speed)
    if limits.accel is not None:
        add = np.clip(add, -limits.accel, limits.accel)
    if limits.jerk is not None:
        jerk = np.clip(jerk, -limits.jerk, limits.jerk)
    return {"alpha": alpha, "alpha_dot": ad, "alpha_ddot": add, "jerk": jerk}


def _inv(v: float | None) -> list[float]:
    return [1.0 / v if v else 0.0]


def _stage_params(a_t: np.ndarray, d_t: np.ndarray, w_s: np.ndarray, s: int, n: int, k: int, w_j: float) -> np.ndarray:
    """(7k + 1, N + 1) stage parameters of the window starting at node s (see ``_Kernel``)."""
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


def _solver_options(st: FitSettings) -> dict:
    ipopt = {
        "print_level": 0,
        "sb": "yes",
        "max_iter": st.max_iter,
        "tol": st.tol,
        # The fit has local optima: e.g. an unmapped axis drifting 5 mm to a pose of lower static
        # torque. On El Centro 180 (x), the adaptive barrier rule, or a monotone one started small
        # (mu_init 1e-2, 1e-3), fell into them (5-12x the cost, 50-200 iterations a window); the
        # monotone rule from mu = 0.1 stayed centred and took 10-15 iterations a window.
        "mu_strategy": "monotone",
        "mu_init": 0.1,
    }
    ipopt.update(st.ipopt)
    # lam_p would need AD through the compiled kernels; the fit does not use it.
    return {"ipopt": ipopt, "print_time": False, "error_on_fail": False, "calc_lam_p": False}


def _bounds(nlp: _WindowNLP, lim: Limits, st: FitSettings, scale: np.ndarray) -> tuple[np.ndarray, ...]:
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

    def sym(row: str, v: float) -> None:
        i = nlp.node_slice(row)
        lbg[i], ubg[i] = -v, v

    lbg[: 9 * n], ubg[: 9 * n] = 0.0, 0.0  # exact integration steps
    sym("tau", up(lim.torque))
    if lim.stall_torque is not None:
        sym("ts_plus", 1.0 - b)
        sym("ts_minus", 1.0 - b)
    sym("stroke", up(lim.stroke) * _CM)
    if lim.cone is not None:
        lbg[nlp.node_slice("r22")] = math.cos(lim.cone * (1.0 - b))
    # The DK must stay real whatever the limits say.
    lbg[nlp.node_slice("margin")] = 0.0 if lim.dk_margin is None else lim.dk_margin * (1.0 + b)
    if st.drift_bound_m is not None:
        sym("drift", st.drift_bound_m * _CM)
    if lim.torque_rate is not None:
        for row in ("tau_rate", "tau_rate_end"):
            sym(row, up(lim.torque_rate))
            i = nlp.node_slice(row)[-3:]  # the terminal node has no interval of its own
            lbg[i], ubg[i] = -inf, inf
    return lbx, ubx, lbg, ubg


def _finish(
    target: PlatformTarget,
    model: Model,
    limits: Limits,
    st: FitSettings,
    nodes: dict,
    windows: list[dict],
    stats: dict,
) -> FitResult:
    """Dense check, fidelity, status and message."""
    n_t = len(target.t)
    dt = target.dt
    k = stats["samples_per_interval"]
    r = math.ceil(10 / k)  # dense sub-steps per target step: >= target rate, >= 10 per interval
    t_d = float(target.t[0]) + (dt / r) * np.arange((n_t - 1) * r + 1)
    t_s = float(target.t[0]) + dt * np.arange(n_t)
    dense = _sample_nodes(nodes, t_d)
    stats["dense_rate_hz"] = r / dt
    failed = [w for w in windows if not w["success"]]
    try:
        ev = model.evaluate(dense)
        ev_t = model.evaluate(_sample_nodes(nodes, t_s))
    except InputError as e:
        bad = ", ".join(f"{w['window'] + 1} ({w['return_status']})" for w in failed) or "none"
        raise SolverError(
            f"quake fit: the solution leaves the kinematics' validity region ({e}); failed windows: {bad}"
        ) from e
    checks = check(ev, limits, jerk=_jerk_at(nodes, t_d))
    viol = violations(checks)
    trajectory = Trajectory(np.asarray(target.t, float), ev_t.traj.alpha, ev_t.traj.alpha_dot, ev_t.traj.alpha_ddot)
    ach_a = ev_t.pose_ddot[:, target.axis_index]
    home = model.direct(np.asarray(target.home_alpha, float))["pose"][0]
    ach_d = ev_t.pose[:, target.axis_index] - home[target.axis_index]
    fid = _fidelity(target, ach_a, st)

    parts = []
    if failed:
        status = "not_converged"
        parts.append(
            "IPOPT did not converge in "
            + "; ".join(
                f"window {w['window'] + 1} of {w['n_windows']} (t = {w['t_start_s']:.4g}-{w['t_end_s']:.4g} s): "
                f"return_status {w['return_status']!r} after {w['iterations']} iterations"
                for w in failed
            )
        )
        if viol:
            parts.append("the returned motion breaks: " + "; ".join(describe_violation(c) for c in viol[:4]))
    elif viol:
        status = "limits_violated"
        parts.append("the dense check found: " + "; ".join(describe_violation(c) for c in viol[:4]))
    else:
        status = "optimal"
        acc = [w["window"] + 1 for w in windows if w["return_status"] != "Solve_Succeeded"]
        note = f" (windows {acc} solved to IPOPT's acceptable level)" if acc else ""
        parts.append(f"{len(windows)} window(s) converged{note}; every limit holds on the dense check")
    parts.append(
        "fidelity: "
        + ", ".join(
            f"{ax}: PGA ratio {f['pga_ratio']:.3f}, correlation {f['correlation']:.4f}, "
            f"RMS error {100 * f['rms_error_rel']:.1f} %"
            for ax, f in fid.items()
        )
    )
    binding = [c for c in checks if c.ok and c.margin_rel < 0.01 and c.name != "cond"]
    if binding:
        parts.append("binding: " + ", ".join(f"{c.label} ({100 * c.margin_rel:.2f} % margin)" for c in binding))
    return FitResult(
        status=status,
        optimal=status == "optimal",
        message="quake fit: " + "; ".join(parts),
        trajectory=trajectory,
        evaluation=ev,
        checks=checks,
        fidelity=fid,
        achieved_accel=ach_a,
        achieved_disp=ach_d,
        stats=stats,
        settings=st.to_dict(),
        nodes=nodes,
        _model=model,
        _t_end=float(target.t[-1]),
    )


__all__ = ["STATUSES", "FitResult", "FitSettings", "fit"]
