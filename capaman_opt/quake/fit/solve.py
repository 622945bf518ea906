"""The fit's driver: control grid, windows, warm starts and scales; each window solved by its NLP.

Long records are solved in overlapping windows; each window starts from the previous
window's state (alpha, alpha_dot, alpha_ddot continuous at every join) and one
compiled NLP per window length is reused for every window (the varying data are
parameters and bounds).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from capaman_opt.errors import InputError
from capaman_opt.limits import Limits, describe_violation
from capaman_opt.model.model import Model
from capaman_opt.nlp import Progress, ipopt_options
from capaman_opt.quake.fit.kernel import build_counts
from capaman_opt.quake.fit.nodes import not_a_knot, phi_gamma
from capaman_opt.quake.fit.result import FitResult, finish, rest_result, rest_violations
from capaman_opt.quake.fit.settings import FitSettings
from capaman_opt.quake.fit.window import WindowNLP, bounds, inv, stage_params, window_nlp
from capaman_opt.quake.target import PlatformTarget


def fit(
    target: PlatformTarget,
    model: Model,
    limits: Limits,
    *,
    settings: FitSettings | None = None,
    progress: Progress | None = None,
    iterations: Progress | None = None,
    notify: Progress | None = None,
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
    iterations : called at every IPOPT iteration with ``{"phase" ("window i/n"), "iter",
        "objective", "inf_pr"}`` (``nlp.NLP.solve``).
    notify : called at each stage: ``{"stage": "build", "n_windows", "nodes"}`` before the
        window NLP is built (or taken from the cache), ``{"stage": "solve"}`` before the
        first window, ``{"stage": "check", "samples"}`` before the dense check.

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
    n_t = check_target(target, model, st)
    home_alpha = np.asarray(target.home_alpha, float)
    # Rest at home must itself be within limits, or no motion from it can be.
    rest = rest_violations(model, limits, home_alpha)
    if rest:
        words = "; ".join(describe_violation(c) for c in rest)
        return rest_result(
            target, model, limits, st,
            f"infeasible before any motion: at the home pose at rest, {words}. No motion from home can "
            "respect these limits; relax them or choose another home pose.",
        )  # fmt: skip
    plan = _Plan.of(target, model, limits, st, n_t)
    tell = notify or (lambda info: None)
    tell({"stage": "build", "n_windows": len(plan.starts), "nodes": plan.n_win + 1})
    counts0, tb = build_counts(), time.perf_counter()
    ipopt = ipopt_options(
        # The fit has local optima: e.g. an unmapped axis drifting 5 mm to a pose of lower static
        # torque. On El Centro 180 (x), the adaptive barrier rule, or a monotone one started small
        # (mu_init 1e-2, 1e-3), fell into them (5-12x the cost, 50-200 iterations a window); the
        # monotone rule from mu = 0.1 stayed centred and took 10-15 iterations a window.
        st.max_iter, st.tol, st.ipopt, mu_strategy="monotone", mu_init=0.1,
    )  # fmt: skip
    nlp = window_nlp(model, plan.n_win, plan.k, target.dt, limits.torque_rate is not None, st.jit, ipopt, limits, st)
    build_time = time.perf_counter() - tb
    tell({"stage": "solve"})
    t_solve = time.perf_counter()
    X_all, U_all, windows = _solve_windows(nlp, plan, limits, st, progress, iterations)
    solve_time = time.perf_counter() - t_solve
    nodes, stats_out = _nodes_and_stats(plan, nlp, X_all, U_all, windows, counts0)
    stats_out.update(build_time_s=build_time, solve_time_s=solve_time)
    tell({"stage": "check", "samples": (n_t - 1) * math.ceil(10 / plan.k) + 1})
    return finish(target, model, limits, st, nodes, windows, stats_out)


def _nodes_and_stats(
    plan: _Plan, nlp: WindowNLP, X_all: np.ndarray, U_all: np.ndarray, windows: list[dict], counts0: dict
) -> tuple[dict, dict]:
    """The node motion (``FitResult.nodes``) and the solve's statistics (times filled by the caller)."""
    counts = build_counts()
    nodes = {
        "t": plan.t0 + plan.h * np.arange(plan.m_int + 1),
        "alpha": X_all[0:3].T.copy(),
        "alpha_dot": X_all[3:6].T.copy(),
        "alpha_ddot": X_all[6:9].T.copy(),
        "jerk": U_all.T.copy(),
    }
    phi, gam = phi_gamma(plan.h)
    resid = X_all[:, 1:] - (phi @ X_all[:, :-1] + gam @ U_all)
    stats_out = {
        "windows": windows,
        "n_windows": len(plan.starts),
        "nlp_builds": counts["nlp"] - counts0["nlp"],
        "kernel_builds": counts["kernel"] - counts0["kernel"],
        "build_time_s": 0.0,
        "jit": nlp.kern.jit,
        "jit_error": nlp.kern.jit_error,
        "solve_time_s": 0.0,
        "control_dt_s": plan.h,
        "samples_per_interval": plan.k,
        "nodes_per_window": plan.n_win + 1,
        "dynamics_residual": {
            "alpha_rad": float(np.max(np.abs(resid[0:3]))),
            "alpha_dot_radps": float(np.max(np.abs(resid[3:6]))),
            "alpha_ddot_radps2": float(np.max(np.abs(resid[6:9]))),
        },
    }
    return nodes, stats_out


@dataclass
class _Plan:
    """The fit's grid, windows, targets on the nodes' samples, weights, scales and warm start."""

    n_t: int  # target samples
    dt: float  # target step (s)
    t0: float  # first target time (s)
    k: int  # target samples per control interval
    h: float  # control step (s)
    m_int: int  # control intervals covering the target
    n_win: int  # intervals per window
    starts: list[int]  # first interval of each window
    a_t: np.ndarray  # (n_pad, 3) target acceleration, all three axes (unmapped: 0)
    d_t: np.ndarray  # (n_pad, 3) target displacement (unmapped: home)
    w_s: np.ndarray  # (n_pad,) sample weights (0 past the target's end)
    glob: np.ndarray  # the kernel's global parameters
    home_alpha: np.ndarray
    scale: np.ndarray  # S_v, S_a, S_j
    dscale: np.ndarray  # (9,) state scales
    ref_x: np.ndarray  # (9, m_int + 1) warm start, scaled
    ref_u: np.ndarray  # (3, m_int)

    @classmethod
    def of(cls, target: PlatformTarget, model: Model, limits: Limits, st: FitSettings, n_t: int) -> _Plan:
        dt = target.dt
        # Control grid: h = k dt; M intervals cover the target (the last may run past its end).
        k = 1 if st.control_dt_s is None else max(1, int(round(st.control_dt_s / dt)))
        h = k * dt
        m_int = max(1, math.ceil((n_t - 1) / k))
        n_win, starts = _windows(m_int, h, st)
        # Targets on all three translation axes (unmapped: home, at rest), padded past the end.
        n_pad = m_int * k + 1
        axes_idx = target.axis_index
        a_t, d_t, w_s = np.zeros((n_pad, 3)), np.zeros((n_pad, 3)), np.zeros(n_pad)
        a_t[:n_t, axes_idx] = target.accel
        d_t[:n_t, axes_idx] = target.disp
        d_t[n_t:] = d_t[n_t - 1]
        w_s[:n_t] = 1.0
        a_ref = float(np.max(np.abs(target.accel)))
        d_ref = st.drift_bound_m if st.drift_bound_m is not None else 0.01
        axis_w = np.array([1.0 if i in axes_idx else st.unmapped_weight for i in range(3)])
        home_alpha = np.asarray(target.home_alpha, float)
        home_pos = model.direct(home_alpha)["pose"][0, :3]
        glob = np.concatenate([
            st.accel_weight * axis_w / a_ref**2, st.disp_weight * axis_w / d_ref**2, home_pos,
            inv(limits.stall_torque), inv(limits.no_load_speed), [1 / (n_win * k + 1)],
        ])  # fmt: skip
        # Warm start and scales: the IK of the target on the nodes, clipped to the limits.
        ref = ik_reference(model, limits, home_pos, d_t[::k], h, home_alpha)
        scale = np.array([
            scale_of(ref["alpha_dot"], limits.speed, 0.1),
            scale_of(ref["alpha_ddot"], limits.accel, 1.0),
            scale_of(ref["jerk"], limits.jerk, 10.0),
        ])  # fmt: skip
        dscale = np.concatenate([np.ones(3), np.full(3, scale[0]), np.full(3, scale[1])])
        ref_x = np.vstack([ref["alpha"].T, ref["alpha_dot"].T / scale[0], ref["alpha_ddot"].T / scale[1]])
        ref_u = ref["jerk"].T / scale[2]
        return cls(
            n_t, dt, float(target.t[0]), k, h, m_int, n_win, starts, a_t, d_t, w_s, glob, home_alpha,
            scale, dscale, ref_x, ref_u,
        )  # fmt: skip


def _windows(m_int: int, h: float, st: FitSettings) -> tuple[int, list[int]]:
    """Intervals per window and the first interval of each window."""
    n_win = max(1, int(round(st.window_s / h)))
    if m_int <= n_win:
        return m_int, [0]
    step = max(1, n_win - int(round(st.overlap_s / h)))
    starts = [0]
    while starts[-1] + n_win < m_int:
        # The last window ends at the last node: every window has the same N (one NLP).
        starts.append(min(starts[-1] + step, m_int - n_win))
    return n_win, starts


def _solve_windows(
    nlp: WindowNLP,
    plan: _Plan,
    limits: Limits,
    st: FitSettings,
    progress: Progress | None,
    iterations: Progress | None,
) -> tuple[np.ndarray, np.ndarray, list[dict]]:
    """Solve the windows in turn; the committed node states X (9, M+1) and jerks U (3, M), physical."""
    lbx0, ubx0, lbg0, ubg0 = bounds(nlp, limits, st, plan.scale)
    n_win, starts = plan.n_win, plan.starts
    X_all = np.zeros((9, plan.m_int + 1))
    U_all = np.zeros((3, plan.m_int))
    X_all[:, 0] = np.concatenate([plan.home_alpha, np.zeros(6)])  # physical; rest at home
    windows: list[dict] = []
    prev: tuple[int, np.ndarray, np.ndarray] | None = None  # (start, X scaled, U scaled)
    for wi, s in enumerate(starts):
        e = s + n_win
        last = wi == len(starts) - 1
        x0 = X_all[:, s].copy()  # physical state committed by the previous window (or rest at home)
        x0s = x0 / plan.dscale
        lbx, ubx = lbx0.copy(), ubx0.copy()
        lbx[:9], ubx[:9] = x0s, x0s  # initial state fixed: continuity at the join
        lbg, ubg = lbg0.copy(), ubg0.copy()
        t_end = plan.h
        if last and st.end_at_rest:
            rest_x = np.concatenate([plan.home_alpha, np.zeros(6)])
            lbg[nlp.end_slice], ubg[nlp.end_slice] = rest_x, rest_x
            t_end = (plan.n_t - 1 - (plan.m_int - 1) * plan.k) * plan.dt
        q = stage_params(plan.a_t, plan.d_t, plan.w_s, s, n_win, plan.k, st.jerk_weight / (3 * n_win))
        p = np.concatenate([plan.scale, plan.glob, q.ravel(order="F"), [t_end]])
        out = nlp.nlp.solve(
            nlp.pack(*_warm_start(plan, s, e, x0s, prev)), p, lbx, ubx, lbg, ubg,
            progress=iterations, phase=f"window {wi + 1}/{len(starts)}",
        )  # fmt: skip
        Xs, Us = nlp.unpack(out.x)
        info = {
            "window": wi,
            "n_windows": len(starts),
            "t_start_s": plan.t0 + s * plan.h,
            "t_end_s": plan.t0 + min(e * plan.h, (plan.n_t - 1) * plan.dt),
            "nodes": n_win + 1,
            "iterations": out.iterations,
            "objective": out.f,
            "return_status": out.status,
            "success": out.success,
            "solve_time_s": out.solve_s,
        }
        windows.append(info)
        if progress is not None:
            progress(dict(info))
        keep = (starts[wi + 1] - s) if not last else n_win
        X_all[:, s : s + keep + 1] = Xs[:, : keep + 1] * plan.dscale[:, None]
        X_all[:, s] = x0  # bit-exact continuity with the committed state
        U_all[:, s : s + keep] = Us[:, :keep] * plan.scale[2]
        prev = (s, Xs, Us)
    return X_all, U_all, windows


def _warm_start(
    plan: _Plan, s: int, e: int, x0s: np.ndarray, prev: tuple[int, np.ndarray, np.ndarray] | None
) -> tuple[np.ndarray, np.ndarray]:
    """The previous window's solution where it overlaps, the IK reference after (scaled)."""
    Xg, Ug = plan.ref_x[:, s : e + 1].copy(), plan.ref_u[:, s:e].copy()
    if prev is not None:
        ps, pX, pU = prev
        ov = ps + pX.shape[1] - 1 - s  # overlapping intervals
        Xg[:, : ov + 1] = pX[:, s - ps :]
        Ug[:, :ov] = pU[:, s - ps :]
    Xg[:, 0] = x0s
    return Xg, Ug


def check_target(target: PlatformTarget, model: Model, st: FitSettings) -> int:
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


def scale_of(x: np.ndarray, bound: float | None, floor: float) -> float:
    s = float(np.max(np.abs(x))) if np.all(np.isfinite(x)) else floor
    if bound is not None:
        s = min(s, bound)
    return max(s, floor)


def ik_reference(
    model: Model,
    limits: Limits,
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
    if alpha.shape[0] >= 4:  # the not-a-knot spline's derivatives (its jerk constant on each interval)
        ad, add, jerk = not_a_knot(tn, alpha)
    else:
        ad, add, jerk = np.zeros_like(alpha), np.zeros_like(alpha), np.zeros((alpha.shape[0] - 1, 3))
    if limits.speed is not None:
        ad = np.clip(ad, -limits.speed, limits.speed)
    if limits.accel is not None:
        add = np.clip(add, -limits.accel, limits.accel)
    if limits.jerk is not None:
        jerk = np.clip(jerk, -limits.jerk, limits.jerk)
    return {"alpha": alpha, "alpha_dot": ad, "alpha_ddot": add, "jerk": jerk}
