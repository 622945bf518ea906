"""Playback of a crank table through per-crank drives: the pure core (no files, no printing).

``play(table, model, settings, limits)`` samples the table's reference at the servo
ticks (its own interpolation: a C2 cubic spline of the angles, MODEL.md section 11),
takes the feed-forward from the table's torque column (linear between rows), builds the
plant (the model with the settings' mass errors, friction and drive inertia), checks
that the linearised loop is stable at the servo period, plays the whole table through
the closed loop (``loop``) and measures what came out: tracking errors per crank, the
platform pose error, time at the torque limit, the limits of the played motion and, for
earthquake tables, the reproduced platform acceleration against the table's target.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from capaman_opt.errors import InfeasibleError, InputError
from capaman_opt.limits import LimitCheck, Limits, check, checked_summary, limits_report
from capaman_opt.model.forward import ForwardDynamics, forward_dynamics, stable_substeps
from capaman_opt.model.model import Evaluation, Model
from capaman_opt.motion import MotionLaw, Table, Trajectory
from capaman_opt.nlp import Progress
from capaman_opt.playback.drives import Gains, PlaybackSettings, plant_parameters
from capaman_opt.playback.linear import LinearLoop, closed_loop
from capaman_opt.playback.loop import LoopParams, LoopRecord, run_loop, servo_loop
from capaman_opt.playback.reserve import reserve_use, reserve_words
from capaman_opt.quake.fit.settings import FitSettings

NO_LIMIT = 1e30  # N m: "no saturation" inside the loop Function
QUAKE_AXES = ("x", "y", "z")
QUAKE_PERIODS_S = FitSettings.periods_s  # the response-spectrum band quake fit reports over (record time)
MAX_SPANS = 200  # saturated spans listed in playback.json
_AXIS_SHARE = 0.1  # an axis enters the quake comparison when its target PGA is >= 10 % of the largest


@dataclass(frozen=True)
class CrankTable:
    """A crank table as the package writes it (simulate, optimise, quake), SI.

    Attributes
    ----------
    t : (N,) times (s), increasing.
    alpha : (N, 3) crank angles (rad).
    tau : (N, 3) the table's torques (N m), or None when the table has no ``tau{k}_Nm``
        (the model's inverse dynamics of the reference is then the feed-forward).
    columns : other numeric columns by name, export units, NaN where a field is empty
        (e.g. ``t_record_s``, ``xddot_mps2``).
    source : where it came from, for messages.
    """

    t: np.ndarray
    alpha: np.ndarray
    tau: np.ndarray | None = None
    columns: dict[str, np.ndarray] = field(default_factory=dict)
    source: str = "table"

    @property
    def is_quake(self) -> bool:
        """True for an earthquake table (it has a ``t_record_s`` column with values)."""
        tr = self.columns.get("t_record_s")
        return tr is not None and int(np.sum(np.isfinite(tr))) >= 4


@dataclass
class PlaybackResult:
    """What a playback did and how well it tracked. Arrays (N, 3) at the servo ticks, SI.

    Attributes
    ----------
    status : "ok", "limits_violated", "error_bound_exceeded" or "diverged".
    message : one line per finding, in the user's terms.
    t : (N,) tick times (s).
    reference : the reference trajectory at the ticks (spline of the table).
    tau_ff : feed-forward torque at the ticks (N m), whether applied or not.
    record : the loop's record (state, command, applied torque, saturation).
    played : the played motion evaluated by the plant's model (pose, strokes, torques).
    error : alpha_ref - alpha (rad).
    pose_error : (N, 6) played minus reference pose (m, rad).
    gains : the PID gains used.
    linear : the loop linearised at the first pose (spectral radius).
    checks : limits of the played motion (torque = the applied command).
    metrics : the summary figures (see ``metrics``), JSON-friendly.
    quake : fidelity of the reproduced platform acceleration (earthquake tables), or None.
    stats : substeps, ticks, wall times.
    torque_limit : the saturation (N m), or None.
    settings : the settings played.
    t_record : (N,) record time at the ticks for earthquake tables (NaN on the return ramp).
    table_check : agreement of the table's angles with its own acceleration column.
    warnings : findings that do not fail the playback (e.g. a table whose columns disagree).
    reserve : how much of the limits' feedback reserve the loop used (``playback.reserve``).
    fine : the played motion at every RK4 substep (the plant's model): the platform acceleration an
        accelerometer bolted to the platform sees, the held torque stepping at each tick. The "played"
        acceleration of the quake fidelity and of compensation.
    tail : the loop's record past the table's end (its last angle and feed-forward held), for the figures.
    settling : how long it played past the end and by which rule, the error then (playback.json).
    """

    status: str
    message: list[str]
    t: np.ndarray
    reference: Trajectory
    tau_ff: np.ndarray
    record: LoopRecord
    played: Evaluation
    error: np.ndarray
    pose_error: np.ndarray
    gains: Gains
    linear: LinearLoop
    checks: list[LimitCheck]
    metrics: dict
    quake: dict | None
    stats: dict
    torque_limit: float | None
    settings: PlaybackSettings
    t_record: np.ndarray | None = None
    table_check: dict = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    reserve: dict | None = None
    fine: Evaluation | None = None
    tail: LoopRecord | None = None
    settling: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """True when the played motion kept every limit, the error bound and did not diverge."""
        return self.status == "ok"

    @property
    def failure(self) -> str:
        """The error of a playback that failed ("" when ``ok``): the first finding, and how many more."""
        if self.ok:
            return ""
        more = len(self.message) - 1
        return self.message[0] + (f" (and {more} more findings above and in playback.json)" if more else "")

    def summary(self) -> dict:
        """The metrics, the saturated spans listed up to ``MAX_SPANS`` (their total time is always exact)."""
        m = dict(self.metrics)
        spans = m.pop("saturated_spans_s")
        m["saturated_spans_s"] = spans[:MAX_SPANS]
        if len(spans) > MAX_SPANS:
            m["saturated_spans_listed"] = f"the first {MAX_SPANS} of {len(spans)}"
        return m

    def to_dict(self, table: CrankTable, problem: dict | None = None, other: PlaybackResult | None = None) -> dict:
        """The record of playback.json (versions added by the writer): figures, settings as parsed and as
        used, limits; ``other`` is the playback with the opposite feed-forward, when compared."""
        st = self.settings
        gains_from = "given" if st.gains_given else f"bandwidth_hz = {st.bandwidth_hz:g}"
        out = {
            "status": self.status, "ok": self.ok, "findings": self.message, "warnings": self.warnings,
            "table": {"file": table.source, "rows": int(table.t.size), "duration_s": float(table.t[-1] - table.t[0]),
                      "kind": "quake" if table.is_quake else "crank", "torque_column": table.tau is not None},
            "feedforward": st.feedforward,
            **self.summary(),
            "max_error_deg": st.max_error_deg,
            "settings": st.to_dict(),
            "gains_used": self.gains.to_dict() | {"from": gains_from},
            "linear_loop": {"spectral_radius": self.linear.spectral_radius,
                            "alpha_deg": np.degrees(self.reference.alpha[0]).tolist(),
                            "effective_inertia_kgm2": np.diag(self.linear.M0).tolist()},
            "limits": limits_report(self.checks),
            "within_limits": all(c.ok for c in self.checks),
            "table_check": self.table_check, "settling": self.settling, "stats": self.stats, "problem": problem,
        }  # fmt: skip
        if self.reserve is not None:
            out["feedback_reserve"] = self.reserve
        if self.quake is not None:
            out["quake"] = self.quake
        if other is not None:
            out["feedforward_comparison"] = {
                "feedforward": other.settings.feedforward, "status": other.status, **other.summary(),
            }  # fmt: skip
        return out

    def lines(self, name: str, other: PlaybackResult | None = None) -> list[str]:
        """The summary printed on stdout: the tracking of each playback, the quake fidelity per axis."""
        out = []
        for r in (self, other) if other is not None else (self,):
            m = r.metrics
            out.append(
                f"{name}: feed-forward {'on' if r.settings.feedforward else 'off'}, "
                f"T_s = {self.settings.servo_period_s * 1e3:g} ms: peak error {m['peak_error_deg']:.4g} deg, RMS "
                f"{m['rms_error_deg']:.4g} deg, platform {m['pose_error']['position_mm']['peak']:.4g} mm; saturated "
                f"{m['saturated_s']:.4g} s"
            )
        out.append(f"  checked: {checked_summary(self.checks)}")
        if self.reserve is not None:
            out.append("  " + reserve_words(self.reserve))
        for ax, f in (self.quake or {}).get("axes", {}).items():
            sr = f["spectrum_ratio"]
            out.append(f"  {ax} (every substep): PGA ratio {f['pga_ratio']:.4f}, correlation {f['correlation']:.5f}, "
                       f"Sa ratio {sr['ratio_mean']:.4f} ({sr['ratio_min']:.4f} .. {sr['ratio_max']:.4f}), "
                       f"{100 * f['sa_within_10pct']:.0f} % of ordinates within 10 %")  # fmt: skip
        return out


def played_columns(res: PlaybackResult) -> dict[str, np.ndarray]:
    """The simulate columns of the played motion (its torques: the plant's inverse dynamics), then per crank
    the reference angle, the error, the commanded, applied and feed-forward torques, the saturation flag, and
    ``t_record_s`` for earthquake tables."""
    from capaman_opt.io.export import trajectory_columns

    cols = trajectory_columns(res.played)
    deg = np.degrees
    for k in range(3):
        cols[f"alpha_ref{k + 1}_deg"] = deg(res.reference.alpha[:, k])
    for k in range(3):
        cols[f"err{k + 1}_deg"] = deg(res.error[:, k])
    for name, arr in (("tau_cmd", res.record.u), ("tau_applied", res.record.u_applied), ("tau_ff", res.tau_ff)):
        for k in range(3):
            cols[f"{name}{k + 1}_Nm"] = arr[:, k]
    for k in range(3):
        cols[f"saturated{k + 1}"] = res.record.saturated[:, k].astype(float)
    if res.t_record is not None:
        cols["t_record_s"] = res.t_record
    return cols


def substep_columns(res: PlaybackResult) -> dict[str, np.ndarray]:
    """``played_substeps.csv``: the played motion at every RK4 substep (the accelerometer's view): time, crank
    angles, rates and accelerations, the platform's linear and angular accelerations, and ``t_record_s`` for
    earthquake tables."""
    ev = res.fine if res.fine is not None else res.played
    deg = np.degrees
    tr = ev.traj
    cols: dict[str, np.ndarray] = {"t_s": ev.t}
    for name, arr, f in (("alpha", tr.alpha, "deg"), ("alphadot", tr.alpha_dot, "degps"),
                         ("alphaddot", tr.alpha_ddot, "degps2")):  # fmt: skip
        for k in range(3):
            cols[f"{name}{k + 1}_{f}"] = deg(arr[:, k])
    for i, n in enumerate(("xddot_mps2", "yddot_mps2", "zddot_mps2")):
        cols[n] = ev.pose_ddot[:, i]
    for i, n in enumerate(("thetaddot_degps2", "phiddot_degps2", "psiddot_degps2")):
        cols[n] = deg(ev.pose_ddot[:, 3 + i])
    if res.t_record is not None:
        cols["t_record_s"] = _record_time_of(res.t, res.t_record, ev.t)
    return cols


def _record_time_of(t: np.ndarray, t_record: np.ndarray, tf: np.ndarray) -> np.ndarray:
    """The record time at the substeps ``tf``, from its values at the ticks (NaN where a tick has none)."""
    ok = np.isfinite(t_record)
    out = np.interp(tf, t[ok], t_record[ok]) if ok.any() else np.full(tf.shape, np.nan)
    if ok.any():
        out[(tf < t[ok][0] - 1e-12) | (tf > t[ok][-1] + 1e-12)] = np.nan
    return out


def table_from_motion(motion: MotionLaw, model: Model, rate_hz: float, source: str = "[motion]") -> CrankTable:
    """The crank table a motion law gives at ``rate_hz`` (what ``simulate`` exports): angles and model torques.

    Raises InputError naming the waypoint or table row the model cannot reach.
    """
    model.require_reachable(motion.key_angles(), motion.key_labels())
    n = max(4, int(round(motion.duration * rate_hz)) + 1)
    tr = motion.sample(motion.t_start + np.linspace(0.0, motion.duration, n))
    return CrankTable(tr.t, tr.alpha, model.torques(tr.alpha, tr.alpha_dot, tr.alpha_ddot), source=source)


def tick_times(table: CrankTable, period: float) -> np.ndarray:
    """Servo ticks t_j = t_0 + j T_s covering the table (the last one at or before its end)."""
    n = int(math.floor((table.t[-1] - table.t[0]) / period + 1e-9)) + 1
    if n < 2:
        raise InputError(
            f"{table.source}: the table lasts {table.t[-1] - table.t[0]:.6g} s, less than one servo period "
            f"({period:g} s)"
        )
    return table.t[0] + period * np.arange(n)


def _feedforward(table: CrankTable, model: Model, t: np.ndarray, ref: Trajectory) -> np.ndarray:
    """The table's torque at the ticks (linear between rows), or the model's torque of the reference."""
    if table.tau is None:
        return model.torques(ref.alpha, ref.alpha_dot, ref.alpha_ddot)
    return np.column_stack([np.interp(t, table.t, table.tau[:, k]) for k in range(3)])


def play(
    table: CrankTable,
    model: Model,
    settings: PlaybackSettings,
    limits: Limits | None = None,
    progress: Progress | None = None,
) -> PlaybackResult:
    """Play a crank table through the drives and measure the tracking.

    Parameters
    ----------
    table : the crank table (reference angles and torque column).
    model : the model that computed the table's torques (the plant is this model with the
        settings' mass errors, friction and drive inertia).
    settings : drives and plant.
    limits : limits of the played motion; its ``torque`` is the saturation unless the
        settings give ``torque_limit_Nm``.
    progress : hears ``{"phase": "playback", "done", "total"}`` (servo ticks) during the loop.

    Returns
    -------
    PlaybackResult. Raises InfeasibleError when the linearised loop is unstable at the
    servo period (nothing to play), InputError for a table the model cannot reach.
    """
    t_start = time.perf_counter()
    st = settings
    t = tick_times(table, st.servo_period_s)
    law = Table(table.t, table.alpha, source=table.source)
    ref = law.sample(t)
    tcheck, warnings = table_consistency(table, law)
    model.require_reachable(table.alpha, [f"row at t = {x:.6g} s" for x in table.t], table=table.source)
    tau_table = _feedforward(table, model, t, ref)
    s = _setup(model, st, ref, tau_table, limits)
    t_built = time.perf_counter()
    loop = servo_loop(s.fd, s.substeps)
    z0 = loop.initial_state(ref.alpha[0], ref.alpha_dot[0], ref.alpha[0], s.ff[0], s.prm)
    n_tab, n_settle = len(t), settle_ticks(s.linear.spectral_radius)
    # Past the table's end the drives hold its last angle and feed-forward while the error settles.
    r_all = np.vstack([ref.alpha, np.repeat(ref.alpha[-1:], n_settle, axis=0)])
    ff_all = np.vstack([s.ff, np.repeat(s.ff[-1:], n_settle, axis=0)])
    rec_all = run_loop(loop, z0, r_all, ff_all, s.prm, progress)
    t_loop = time.perf_counter()
    n_all = _valid_prefix(s.plant, rec_all)
    n = min(n_all, n_tab)
    findings: list[str] = []
    if n < len(t):
        findings.append(
            f"the played motion diverged: the plant left the reachable set at t = {t[n]:.6g} s "
            f"(tick {n + 1} of {len(t)}); the figures cover the {n} ticks before"
        )
    rec = rec_all.window(0, n)
    if n < 2:
        raise InfeasibleError(findings[0])
    tt, ref_n = t[:n], _truncate_traj(ref, n)
    played = s.plant.evaluate(Trajectory(tt, rec.alpha, rec.alpha_dot, rec.alpha_ddot))
    fine = played if s.substeps == 1 else s.plant.evaluate(fine_trajectory(tt, rec, st.servo_period_s))
    error = ref_n.alpha - rec.alpha
    pose_err = played.pose - model.direct(ref_n.alpha)["pose"]
    checks = _played_checks(played, rec, limits, s.limit)
    metrics = metrics_of(tt, error, pose_err, rec, st.servo_period_s, s.limit)
    status = _verdict(checks, metrics, st, findings)
    tail = rec_all.window(n_tab, n_all) if n == n_tab else rec_all.window(0, 0)
    settle = _settling(t[-1], st.servo_period_s, n_settle, s.linear.spectral_radius, ref.alpha[-1], error, tail)
    stats = {
        "ticks": int(len(t)), "ticks_played": int(n), "substeps": int(s.substeps), "build_s": t_built - t_start,
        "loop_s": t_loop - t_built, "total_s": time.perf_counter() - t_start,
    }  # fmt: skip
    return PlaybackResult(
        status=status, message=findings, t=tt, reference=ref_n, tau_ff=tau_table[:n], record=rec, played=played,
        error=error, pose_error=pose_err, gains=s.gains, linear=s.linear, checks=checks, metrics=metrics,
        quake=quake_fidelity(table, fine.t, fine, st, st.servo_period_s / s.substeps) if table.is_quake else None,
        stats=stats, torque_limit=s.limit, settings=st, t_record=_record_time(table, tt) if table.is_quake else None,
        table_check=tcheck, warnings=warnings, fine=fine, tail=tail, settling=settle,
        reserve=reserve_use(limits, s.limit, rec.u, tau_table[:n] if st.feedforward else None, rec.alpha_dot,
                            ref_n.alpha_dot),
    )  # fmt: skip


#: The error is said to have settled when the linearised loop's slowest mode has fallen to 1 %.
SETTLE_FACTOR = 0.01
_MAX_SETTLE_TICKS = 20000


def settle_ticks(spectral_radius: float) -> int:
    """Ticks played past the table's end: the least n with rho^n <= SETTLE_FACTOR (rho the spectral radius of
    the linearised loop at the first pose), at most 20 000."""
    if not 0 < spectral_radius < 1:
        return 0
    return int(min(_MAX_SETTLE_TICKS, math.ceil(math.log(SETTLE_FACTOR) / math.log(spectral_radius))))


def fine_trajectory(t: np.ndarray, rec: LoopRecord, period: float) -> Trajectory:
    """The played crank motion at every RK4 substep (t_j + i T_s / k), from the loop's record."""
    k = rec.substeps
    h = period / k
    tf = (t[:, None] + h * np.arange(k)[None, :]).ravel()
    return Trajectory(tf, rec.fine_alpha, rec.fine_alpha_dot, rec.fine_alpha_ddot)


def _settling(
    t_end: float, period: float, n: int, rho: float, alpha_end: np.ndarray, error: np.ndarray, tail: LoopRecord
) -> dict:
    """playback.json ``settling``: how long the drives played past the table's end, by which rule, and the
    error at the table's end and at the end of the settling time."""
    out = {
        "rule": f"the table's last angle and feed-forward held for the ticks the linearised loop's slowest mode "
                f"takes to fall to {100 * SETTLE_FACTOR:g} % (spectral radius {rho:.6g})",
        "time_s": n * period, "ticks": int(n), "table_end_s": float(t_end),
        "error_at_table_end_deg": float(np.degrees(np.max(np.abs(error[-1])))),
    }  # fmt: skip
    if tail.ticks:
        e = np.degrees(np.abs(alpha_end[None, :] - tail.alpha))
        out |= {"ticks_played": int(tail.ticks), "peak_error_after_end_deg": float(np.max(e)),
                "error_at_settling_end_deg": float(np.max(e[-1]))}  # fmt: skip
    return out


@dataclass(frozen=True)
class _Setup:
    plant: Model
    fd: ForwardDynamics
    gains: Gains
    linear: LinearLoop
    limit: float | None
    ff: np.ndarray
    substeps: int
    prm: LoopParams


def plant_of(model: Model, st: PlaybackSettings) -> tuple[Model, ForwardDynamics]:
    """The plant (the model with the settings' mass and payload errors) and its forward dynamics (with the
    drives' reflected rotor inertia)."""
    robot, payload = plant_parameters(model.robot, model.payload, st)
    plant = model if robot is model.robot and payload is model.payload else Model(robot, payload, model.load)
    return plant, forward_dynamics(plant, st.drive.reflected_inertia)


def crank_inertia(fd: ForwardDynamics, alpha0: np.ndarray) -> np.ndarray:
    """(3,) the plant's effective crank inertias at the pose ``alpha0`` (the diagonal of its mass matrix, the
    rotor included): what the default gains and the substep count are made of."""
    return np.diag(np.array(fd.mass(alpha0)))


def gains_of(fd: ForwardDynamics, st: PlaybackSettings, alpha0: np.ndarray) -> Gains:
    """The gains in use: the settings', the missing ones from the bandwidth and the plant's effective crank
    inertias at the first pose ``alpha0`` (``crank_inertia``)."""
    return st.gains(crank_inertia(fd, alpha0))


def _setup(model: Model, st: PlaybackSettings, ref: Trajectory, tau_table: np.ndarray, limits: Limits | None) -> _Setup:
    """The plant, its gains and loop parameters; refuses a loop that is unstable at the servo period."""
    plant, fd = plant_of(model, st)
    inertia = crank_inertia(fd, ref.alpha[0])
    gains = st.gains(inertia)
    fr = st.friction
    lin = closed_loop(fd, ref.alpha[0], gains, st.servo_period_s, st.delay, damping=fr.slope)
    if not lin.spectral_radius < 1.0:
        raise InfeasibleError(
            f"the drive loop is unstable at servo_period_s = {st.servo_period_s:g} s"
            f"{' with a one-period delay' if st.delay else ''}: linearised at the first pose it has spectral radius "
            f"{lin.spectral_radius:.4f} (>= 1); lower bandwidth_hz (now {st.bandwidth_hz:g} Hz) or kd, or shorten "
            "the servo period"
        )
    limit = st.torque_limit_Nm if st.torque_limit_Nm is not None else (limits.torque if limits else None)
    # The drive knows its own rotor: n^2 J_r alpha_ddot_ref joins the table's torque (when inertia_feedforward).
    ff = tau_table + (st.drive.reflected_inertia * ref.alpha_ddot if st.drive.inertia_feedforward else 0.0)
    k = st.substeps or stable_substeps(st.servo_period_s, inertia, fr.coulomb_Nm, fr.viscous_Nms, fr.omega_eps_radps)
    prm = LoopParams(
        kp=gains.kp, ki=gains.ki, kd=gains.kd, feedforward=st.feedforward,
        tau_max=np.full(3, NO_LIMIT if limit is None else limit), encoder_step=st.encoder_step, delay=st.delay,
        period=st.servo_period_s, c_v=np.asarray(fr.viscous_Nms), c_c=np.asarray(fr.coulomb_Nm),
        omega_eps=fr.omega_eps_radps,
    )  # fmt: skip
    return _Setup(plant, fd, gains, lin, limit, ff, k, prm)


def _verdict(checks: list[LimitCheck], metrics: dict, st: PlaybackSettings, findings: list[str]) -> str:
    """The status of a playback; appends a sentence per finding to ``findings``."""
    status = "diverged" if findings else "ok"
    for c in checks:
        if not c.ok:
            findings.append(
                f"{c.label} breaks its limit: {c.peak:.6g} {c.unit} against {c.limit:.6g} {c.unit} at t = {c.t_s:.6g} s"
            )
            status = "limits_violated" if status == "ok" else status
    if st.max_error_deg is not None and metrics["peak_error_deg"] > st.max_error_deg:
        pc = max(metrics["per_crank"], key=lambda d: d["peak_error_deg"])
        findings.append(
            f"tracking error of crank {pc['crank']} reaches {pc['peak_error_deg']:.4g} deg at "
            f"t = {pc['t_peak_s']:.6g} s, over max_error_deg = {st.max_error_deg:g} deg"
        )
        status = "error_bound_exceeded" if status == "ok" else status
    return status


# RMS disagreement of a table's angles and acceleration column, relative to its peak, worth a warning. An
# optimise table whose acceleration switches (bang-bang) has 4.8 % (the spline cannot jump); the quake
# check table resampled 200 Hz -> 1 kHz has 88 % (a ripple in its angles at the record's rhythm).
_ACCEL_MISMATCH = 0.1


def table_consistency(table: CrankTable, law: Table) -> tuple[dict, list[str]]:
    """Does the spline through the table's angles have the table's own accelerations?

    The drives follow the angles (their spline) while the feed-forward column was computed
    with the table's acceleration column: where the two disagree, the loop sees torque
    errors at the rows' rhythm. Returns the figures (deg/s^2) and a warning when the RMS
    mismatch passes 10 % of the peak acceleration.
    """
    cols = [table.columns.get(f"alphaddot{k + 1}_degps2") for k in range(3)]
    if any(c is None or not np.all(np.isfinite(c)) for c in cols):
        return {"checked": False}, []
    col = np.column_stack(cols)
    spl = np.degrees(law.sample(table.t).alpha_ddot)
    diff = np.abs(spl - col)
    i, k = np.unravel_index(int(np.argmax(diff)), diff.shape)
    peak = float(np.max(np.abs(col)))
    rms = float(np.sqrt(np.mean(diff**2)))
    rel = rms / peak if peak > 0 else 0.0
    out = {"checked": True, "max_accel_mismatch_degps2": float(diff[i, k]), "t_s": float(table.t[i]),
           "crank": int(k + 1), "peak_accel_degps2": peak, "rms_accel_mismatch_degps2": rms,
           "rms_relative": rel}  # fmt: skip
    if rel <= _ACCEL_MISMATCH:
        return out, []
    return out, [
        f"the table's angles and its own acceleration column disagree: the spline through alpha{k + 1}_deg "
        f"has {spl[i, k]:.4g} deg/s^2 at t = {table.t[i]:.6g} s where alphaddot{k + 1}_degps2 says {col[i, k]:.4g} "
        f"(RMS mismatch {out['rms_accel_mismatch_degps2']:.3g} against a peak of {peak:.4g} deg/s^2); the drives "
        "follow the angles, so the error and the platform acceleration carry that mismatch"
    ]


def _valid_prefix(plant: Model, rec: LoopRecord) -> int:
    """Number of leading ticks where the played angles have a real pose (DK margin > 0)."""
    if rec.ticks == 0:
        return 0
    with np.errstate(invalid="ignore"):
        margin = np.min(plant.direct(rec.alpha)["margin"], axis=1)
    bad = np.flatnonzero(~(margin > 0))
    return int(bad[0]) if bad.size else rec.ticks


def _truncate_traj(tr: Trajectory, n: int) -> Trajectory:
    return Trajectory(tr.t[:n], tr.alpha[:n], tr.alpha_dot[:n], tr.alpha_ddot[:n])


def _played_checks(played: Evaluation, rec: LoopRecord, limits: Limits | None, limit: float | None) -> list:
    """Limits of the played motion; its torque is the applied command (the motor's torque).

    The torque-rate and jerk limits are left out: a zero-order hold steps the torque and the
    acceleration at every tick by construction.
    """
    if limits is None and limit is None:
        return []
    lim = replace(limits, torque_rate=None, jerk=None) if limits is not None else Limits(torque=limit)
    if limit is not None and lim.torque != limit:
        lim = replace(lim, torque=limit)
    return check(replace(played, tau=rec.u_applied), lim)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) index runs where ``mask`` is true."""
    d = np.diff(np.concatenate([[0], mask.astype(int), [0]]))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(), strict=True))


def metrics_of(
    t: np.ndarray, error: np.ndarray, pose_err: np.ndarray, rec: LoopRecord, period: float, limit: float | None
) -> dict:
    """The tracking figures of a playback, in the user's units (deg, mm, N m, s).

    Returns
    -------
    dict with ``peak_error_deg`` and ``rms_error_deg`` (largest over cranks), ``per_crank``
    (peak, its time, RMS, saturated time, peak command per crank), ``pose_error``
    (position in mm: peak of the distance and per axis; orientation in deg: theta, phi,
    psi), ``saturated_s`` (time any crank is at its limit) and ``saturated_spans_s``.
    """
    err = np.degrees(np.abs(error))
    per = []
    for k in range(3):
        i = int(np.argmax(err[:, k]))
        per.append({
            "crank": k + 1, "peak_error_deg": float(err[i, k]), "t_peak_s": float(t[i]),
            "rms_error_deg": float(np.sqrt(np.mean(err[:, k] ** 2))),
            "saturated_s": float(np.sum(rec.saturated[:, k]) * period),
            "peak_tau_cmd_Nm": float(np.max(np.abs(rec.u[:, k]))),
        })  # fmt: skip
    dist = np.linalg.norm(pose_err[:, :3], axis=1) * 1e3
    i = int(np.argmax(dist))
    ang = np.degrees(np.abs(pose_err[:, 3:]))
    any_sat = np.any(rec.saturated, axis=1)
    return {
        "peak_error_deg": max(p["peak_error_deg"] for p in per),
        "rms_error_deg": max(p["rms_error_deg"] for p in per),
        "per_crank": per,
        "pose_error": {
            "position_mm": {
                "peak": float(dist[i]),
                "t_s": float(t[i]),
                "rms": float(np.sqrt(np.mean(dist**2))),
                **{f"{a}_peak": float(np.max(np.abs(pose_err[:, j])) * 1e3) for j, a in enumerate("xyz")},
            },
            "orientation_deg": {f"{a}_peak": float(np.max(ang[:, j])) for j, a in enumerate(("theta", "phi", "psi"))}
            | {f"{a}_rms": float(np.sqrt(np.mean(ang[:, j] ** 2))) for j, a in enumerate(("theta", "phi", "psi"))},
        },
        "saturated_s": float(np.sum(any_sat) * period),
        "saturated_spans_s": [[float(t[a]), float(t[b - 1] + period)] for a, b in _runs(any_sat)],
        "torque_limit_Nm": limit,
        "peak_tau_cmd_Nm": max(p["peak_tau_cmd_Nm"] for p in per),
    }


def _record_time(table: CrankTable, t: np.ndarray) -> np.ndarray:
    """Record time at the ticks (s), NaN outside the rows that have one (e.g. the return ramp)."""
    tr = table.columns["t_record_s"]
    ok = np.isfinite(tr)
    out = np.interp(t, table.t[ok], tr[ok])
    out[(t < table.t[ok][0] - 1e-12) | (t > table.t[ok][-1] + 1e-12)] = np.nan
    return out


def quake_fidelity(table: CrankTable, t: np.ndarray, played: Evaluation, st: PlaybackSettings, dt: float) -> dict:
    """The played platform acceleration against the table's own (its target), as ``quake fit`` reports it.

    ``t`` and ``played`` are the played motion's samples, every ``dt`` s (the substeps:
    ``PlaybackResult.fine``). The target is the table's ``xddot_mps2``, ``yddot_mps2``,
    ``zddot_mps2`` (linear between rows) over the samples that have a record time; the axes compared are those whose
    target PGA is at least 10 % of the largest. Periods: ``periods_s`` in record time
    (default: those of ``quake fit``), scaled by the table's time scale
    (d t_s / d t_record_s).
    """
    from capaman_opt.ground_motion import spectra

    t_rec = _record_time(table, t)
    on = np.isfinite(t_rec)
    trc = table.columns["t_record_s"]
    ok = np.isfinite(trc)
    time_scale = float((table.t[ok][-1] - table.t[ok][0]) / (trc[ok][-1] - trc[ok][0]))
    lo, hi = st.periods_s if st.periods_s is not None else QUAKE_PERIODS_S
    periods = np.geomspace(lo, hi, 30) * time_scale
    out: dict = {"time_scale": time_scale, "samples": int(np.sum(on)), "dt_s": float(dt),
                 "played": "the plant's platform acceleration at every RK4 substep", "axes": {}}  # fmt: skip
    targets = {}
    for j, ax in enumerate(QUAKE_AXES):
        col = table.columns.get(f"{ax}ddot_mps2")
        if col is None:
            continue
        fin = np.isfinite(col)
        targets[ax] = (j, np.interp(t[on], table.t[fin], col[fin]))
    if not targets or int(np.sum(on)) < 4:
        return out | {"note": "no platform-acceleration columns or record time to compare"}
    pga = {ax: float(np.max(np.abs(v))) for ax, (_, v) in targets.items()}
    top = max(pga.values())
    for ax, (j, target) in targets.items():
        if top == 0 or pga[ax] < _AXIS_SHARE * top:
            continue
        f = spectra.fidelity(target, played.pose_ddot[on, j], dt, periods=periods)
        played_pga = float(np.max(np.abs(played.pose_ddot[on, j])))
        out["axes"][ax] = f | {"pga_target_mps2": pga[ax], "pga_played_mps2": played_pga}
    return out
