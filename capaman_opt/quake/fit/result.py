"""The fit's result: dense check of the fitted motion, fidelity, status and message."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from capaman_opt.errors import InputError, SolverError
from capaman_opt.ground_motion import spectra
from capaman_opt.limits import LimitCheck, Limits, check, describe_violation, violations
from capaman_opt.model.model import Evaluation, Model
from capaman_opt.motion import Trajectory, uniform_times
from capaman_opt.quake.fit.nodes import NodeMotion
from capaman_opt.quake.fit.settings import FitSettings, finite
from capaman_opt.quake.target import PlatformTarget

STATUSES = ("optimal", "not_converged", "limits_violated")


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
    fidelity : per mapped axis name, ``spectra.fidelity`` of target vs achieved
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
    motion : the same as a ``NodeMotion`` (a ``motion.Motion``), up to the target's last sample.
    model : the model the result was evaluated with (for ``resample``).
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
    motion: NodeMotion | None = field(default=None, repr=False)
    model: Model | None = field(default=None, repr=False)

    @property
    def t_start(self) -> float:
        """First time of the fitted motion (s)."""
        return float(self.nodes["t"][0])

    @property
    def duration(self) -> float:
        """Length of the fitted motion (s): up to the target's last sample."""
        return self._motion().duration

    def _motion(self) -> NodeMotion:
        if self.motion is None:
            raise InputError("this result carries no fitted motion")
        return self.motion

    def sample(self, t: np.ndarray) -> Trajectory:
        """The crank motion at times t (s, within the fitted span), exactly (piecewise cubic, with the jerk).

        The result is a ``motion.Motion``: it exports, plays back and checks like any motion law.
        """
        m = self._motion()
        t = np.asarray(t, dtype=float)
        t0, t1 = m.t_start, m.t_end
        eps = 1e-9 * max(1.0, t1)
        if t.ndim != 1 or t.size == 0 or not np.all(np.isfinite(t)):
            raise InputError("expected a non-empty 1-D array of finite times (s)", key="t")
        if t.min() < t0 - eps or t.max() > t1 + eps:
            raise InputError(
                f"the fitted motion is defined on [{t0:g}, {t1:g}] s, got {t.min():g}..{t.max():g}", key="t"
            )
        return m.sample(t)

    def resample(self, rate_hz: float) -> tuple[Trajectory, Evaluation]:
        """The motion at ``rate_hz`` over the whole duration, and its evaluation (for export).

        Parameters
        ----------
        rate_hz : sampling rate (Hz), e.g. ``[export] rate_hz``.

        Returns
        -------
        (Trajectory, Evaluation) on ``motion.uniform_times(duration, rate_hz)``.
        """
        if not finite(rate_hz) or rate_hz <= 0:
            raise InputError(f"expected a positive rate (Hz), got {rate_hz!r}", key="rate_hz")
        if self.model is None:
            raise InputError("this result carries no model", key="resample")
        tr = self.sample(uniform_times(self.duration, rate_hz, self.t_start))
        return tr, self.model.evaluate(tr)


def rest_violations(model: Model, limits: Limits, home_alpha: np.ndarray) -> list[LimitCheck]:
    z = np.zeros((2, 3))
    ev = model.evaluate(Trajectory(np.array([0.0, 1.0]), np.tile(home_alpha, (2, 1)), z, z))
    return violations(check(ev, limits, jerk=z, torque_rate=z))


def rest_result(target: PlatformTarget, model: Model, limits: Limits, st: FitSettings, message: str) -> FitResult:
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
        fidelity=fidelity(target, zero, st),
        achieved_accel=zero,
        achieved_disp=zero,
        stats={"windows": [], "n_windows": 0, "nlp_builds": 0},
        settings=st.to_dict(),
        nodes=nodes,
        motion=NodeMotion.from_nodes(nodes, float(tr.t[-1])),
        model=model,
    )


def fidelity(target: PlatformTarget, achieved: np.ndarray, st: FitSettings) -> dict:
    periods = np.geomspace(st.periods_s[0], st.periods_s[1], 30) * target.time_scale
    return {
        ax: spectra.fidelity(target.accel[:, j], achieved[:, j], target.dt, periods=periods)
        for j, ax in enumerate(target.axes)
    }



def finish(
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
    motion = NodeMotion.from_nodes(nodes, float(target.t[-1]))
    dense = motion.sample(t_d)
    stats["dense_rate_hz"] = r / dt
    failed = [w for w in windows if not w["success"]]
    try:
        ev = model.evaluate(dense)
        ev_t = model.evaluate(motion.sample(t_s))
    except InputError as e:
        bad = ", ".join(f"{w['window'] + 1} ({w['return_status']})" for w in failed) or "none"
        raise SolverError(
            f"quake fit: the solution leaves the kinematics' validity region ({e}); failed windows: {bad}"
        ) from e
    checks = check(ev, limits, jerk=motion.jerk_at(t_d))
    viol = violations(checks)
    trajectory = Trajectory(np.asarray(target.t, float), ev_t.traj.alpha, ev_t.traj.alpha_dot, ev_t.traj.alpha_ddot)
    ach_a = ev_t.pose_ddot[:, target.axis_index]
    home = model.direct(np.asarray(target.home_alpha, float))["pose"][0]
    ach_d = ev_t.pose[:, target.axis_index] - home[target.axis_index]
    fid = fidelity(target, ach_a, st)

    status, message = _status(windows, failed, viol, checks, fid)
    return FitResult(
        status=status,
        optimal=status == "optimal",
        message=message,
        trajectory=trajectory,
        evaluation=ev,
        checks=checks,
        fidelity=fid,
        achieved_accel=ach_a,
        achieved_disp=ach_d,
        stats=stats,
        settings=st.to_dict(),
        nodes=nodes,
        motion=motion,
        model=model,
    )



def _status(
    windows: list[dict], failed: list[dict], viol: list[LimitCheck], checks: list[LimitCheck], fid: dict
) -> tuple[str, str]:
    """The fit's status and its message in the user's terms."""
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
    return status, "quake fit: " + "; ".join(parts)


def spectrum_periods(res: FitResult, target: PlatformTarget) -> np.ndarray:
    """Spectrum periods (table time) for figures: those of the fit's fidelity figures when given, else a band."""
    for fd in (res.fidelity or {}).values():
        if isinstance(fd, dict):
            for key in ("spectrum", "spectrum_ratio"):
                sp = fd.get(key)
                if isinstance(sp, dict) and sp.get("periods_s") is not None:
                    return np.asarray(sp["periods_s"], float)
    T = target.time_scale
    return np.geomspace(max(0.05 * T, 10 * target.dt), min(4.0 * T, target.t[-1] / 4), 30)
