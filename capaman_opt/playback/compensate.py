"""Compensation of earthquake tables: iterate the drive reference until the played platform acceleration
matches the table's own target (``capaman-opt playback TABLE --compensate N``).

Offline drive-file iteration, as seismic controllers do it (the MTS 469D's): play the drive
table on the closed-loop plant model (``run.play``: PID at its servo period, saturation, delay,
mass, payload and friction errors, or an identified model), compare, correct, play again.

- **Target.** The table's platform motion (its pose columns ``x_m`` .. ``psi_deg``, whose
  acceleration columns are the target of ``quake`` fidelity) mapped to crank angles by the
  model's closed-form IK from (z, phi, psi): alpha_T. The kinematics are exact, so the
  played platform motion is the target's when the played cranks follow alpha_T.
- **Correction.** With e_j = alpha_T(t_j) - alpha_j (the played angles at the servo ticks, the
  encoders' view), the drive angles at the ticks move by
  r_{i+1} = r_i + Q(w) G^+(w) e (in the frequency domain, the whole record at once, non-causal),
  G(w) the loop's response from reference to played angle (``linear.reference_response``: the
  plant, the PID, the zero-order hold, the delay, and the feed-forward the table's torque
  column adds, the model's inverse dynamics of the drive angles, through the spline's
  derivatives at the ticks), linearised at ``POSES`` poses of the target and blended by the
  mean crank angle (``LoopInverse``). G^+ = (G^H G + MU^2 I)^-1 G^H: the inverse where the
  loop passes the reference, bounded (at most 1 / (2 MU)) where it does not; Q a low-pass
  below the ticks' Nyquist frequency (``q_filter``). The correction at the ticks is carried
  to the table's rows by a cubic spline.
- **The drive table** is a crank table like any other: the model's inverse dynamics of the new
  angles is its torque (feed-forward) column; its crank columns are the drive's, its platform
  columns (pose, rates, accelerations) stay the target's, so that playing it again compares
  the played motion with the same target.
- A measured run (``t_s, alpha{k}_deg``) takes the place of the model's play in the same step.

The compensated table is checked against the limits like any table (``limits.check`` of the
model's evaluation of its angles).
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass

import numpy as np

from capaman_opt.errors import InfeasibleError, InputError
from capaman_opt.io.crank_table import crank_table_columns, table_of_columns
from capaman_opt.limits import LimitCheck, Limits, check, limits_report
from capaman_opt.model.forward import forward_dynamics
from capaman_opt.model.model import Evaluation, Model
from capaman_opt.motion import Table
from capaman_opt.nlp import Progress
from capaman_opt.playback.drives import Gains, PlaybackSettings
from capaman_opt.playback.linear import plant_matrices, reference_response, spline_derivatives
from capaman_opt.playback.run import CrankTable, PlaybackResult, gains_of, plant_of, play, quake_fidelity, tick_times

MU = 0.2  # floor of the inverse's singular values: its gain stays below 1 / (2 MU) = 2.5
FIGURES = ("pga_ratio", "correlation", "rms_error_rel", "sa_within_10pct")
#: The platform columns of a crank table: a compensated table keeps its target's.
PLATFORM_COLUMNS = (
    "x_m", "y_m", "z_m", "theta_deg", "phi_deg", "psi_deg", "xdot_mps", "ydot_mps", "zdot_mps", "thetadot_degps",
    "phidot_degps", "psidot_degps", "xddot_mps2", "yddot_mps2", "zddot_mps2",
)  # fmt: skip
Q_PASS, Q_STOP = 0.5, 0.7  # the corrections' low-pass, as shares of the ticks' Nyquist frequency
POSES = 8  # linearisation poses the inverse is scheduled over
_PAD = 0.5  # zero padding of the FFT, as a share of the record: the non-causal inverse wraps into it


@dataclass
class Compensation:
    """What a compensation did.

    Attributes
    ----------
    table : the compensated drive table (the last iterate), as it plays.
    columns : its crank-table columns, as written to ``compensated_table.csv``.
    evaluation : the model's evaluation of its angles (the limits checked on it).
    checks : its limits.
    iterations : per play (the uncompensated first), the fidelity figures (``iteration_entry``).
    first, last : the uncompensated play and the play of the compensated table (the model's),
        for the figure; ``first`` is None with a measured run.
    correction_s : wall time of each correction step (s).
    play_s : wall time of each play (s).
    """

    table: CrankTable
    columns: dict[str, np.ndarray]
    evaluation: Evaluation
    checks: list[LimitCheck]
    iterations: list[dict]
    first: PlaybackResult | None
    last: PlaybackResult
    correction_s: list[float]
    play_s: list[float]

    @property
    def within_limits(self) -> bool:
        """True when the compensated table keeps every limit."""
        return all(c.ok for c in self.checks)

    def to_dict(self, measured: str | None = None) -> dict:
        """playback.json ``compensation``."""
        return {
            "method": "offline drive iteration: r += (G^H G + mu^2 I)^-1 G^H (alpha_target - alpha_played) over "
                      f"the whole record in the frequency domain, G the loop linearised at {POSES} poses of the "
                      "target, the corrections blended by the mean crank angle",
            "mu": MU, "measured": measured, "file": "compensated_table.csv", "rows": int(self.table.t.size),
            "iterations": self.iterations, "within_limits": self.within_limits,
            "limits": limits_report(self.checks), "correction_s": self.correction_s, "play_s": self.play_s,
            "played": "the plant's platform acceleration at every RK4 substep",
        }  # fmt: skip


def iteration_entry(i: int, quake: dict | None, source: str, res: PlaybackResult | None = None) -> dict:
    """One entry of ``compensation.iterations``: ``pga_ratio``, ``correlation``, ``rms_error_rel`` and
    ``sa_within_10pct`` of the worst compared axis (PGA ratio farthest from 1, least correlation and share,
    largest error), and per axis under ``axes``."""
    axes = {ax: {k: f[k] for k in FIGURES} for ax, f in (quake or {}).get("axes", {}).items()}
    out: dict = {"iteration": i, "source": source}
    if axes:
        vals = list(axes.values())
        out |= {
            "pga_ratio": max((v["pga_ratio"] for v in vals), key=lambda x: abs(x - 1.0)),
            "correlation": min(v["correlation"] for v in vals),
            "rms_error_rel": max(v["rms_error_rel"] for v in vals),
            "sa_within_10pct": min(v["sa_within_10pct"] for v in vals),
        }
    out["axes"] = axes
    if res is not None:
        out |= {"status": res.status, "peak_error_deg": res.metrics["peak_error_deg"],
                "saturated_s": res.metrics["saturated_s"]}  # fmt: skip
    return out


def target_angles(table: CrankTable, model: Model) -> np.ndarray:
    """(N, 3) crank angles (rad) of the table's target platform motion, at its rows: the closed-form IK of its
    (z_m, phi_deg, psi_deg) columns, on the branch of its own angles."""
    need = ("z_m", "phi_deg", "psi_deg")
    cols = [table.columns.get(c) for c in need]
    if any(c is None or not np.all(np.isfinite(c)) for c in cols):
        miss = [n for n, c in zip(need, cols, strict=True) if c is None or not np.all(np.isfinite(c))]
        raise InputError(f"compensation needs the table's platform pose columns (its target): {', '.join(miss)} "
                         "missing or with empty fields (a quake check or fit crank table has them)",
                         file=table.source)  # fmt: skip
    zpp = np.column_stack([cols[0], np.radians(cols[1]), np.radians(cols[2])])
    return model.inverse_orientation_height(zpp, branch=table.alpha)


def q_filter(freqs_hz: np.ndarray, period: float) -> np.ndarray:
    """The iteration's low-pass (the "Q filter" of learning control): 1 up to Q_PASS of the ticks' Nyquist
    frequency, a half cosine down to 0 at Q_STOP of it. Above, the played angles at the ticks barely see a
    correction that the accelerations between ticks see in full (the torque's staircase): correcting there
    traded a smaller angle error for larger acceleration spikes."""
    nyq = 0.5 / period
    x = np.clip((np.asarray(freqs_hz, float) / nyq - Q_PASS) / (Q_STOP - Q_PASS), 0.0, 1.0)
    return 0.5 * (1.0 + np.cos(np.pi * x))


class LoopInverse:
    """G^+ of the loop scheduled along the target's poses, for one tick count (the FFT length), built once.

    The loop's resonance moves with the pose (its inertia and gravity stiffness): linearised at
    one pose, its phase near the resonance is off by tens of degrees a few degrees away, and the
    iteration grows the error there. So G^+ is built at ``POSES`` poses of the target (those
    nearest the quantiles of its mean crank angle), each applied to the whole error, and the
    corrections blended per tick, linearly in the mean crank angle between the two nearest poses
    (exact for vertical motions, where the cranks move together).

    Parameters
    ----------
    model : the model of the table's torques (the feed-forward).
    settings : the drives and plant.
    gains : the PID gains in use (``PlaybackResult.gains``).
    target : (N, 3) target crank angles at the ticks (rad).
    """

    def __init__(self, model: Model, settings: PlaybackSettings, gains: Gains, target: np.ndarray) -> None:
        from scipy.fft import next_fast_len

        st = settings
        _, fd = plant_of(model, st)
        rotor = st.drive.reflected_inertia if st.drive.inertia_feedforward else None
        fd_ff = forward_dynamics(model, rotor) if st.feedforward else None
        n = target.shape[0]
        self.n_fft = int(next_fast_len(int(n * (1 + _PAD)), real=True))
        freqs = np.fft.rfftfreq(self.n_fft, st.servo_period_s)
        self.s = target.mean(axis=1)
        q = np.quantile(self.s, np.linspace(0.0, 1.0, POSES))
        self.poses = target[[int(np.argmin(np.abs(self.s - v))) for v in q]]
        self.knots = self.poses.mean(axis=1)
        # The correction reaches the rows through a cubic spline of its values at the ticks (``correct``),
        # so the feed-forward sees that spline's derivatives.
        deriv = spline_derivatives(freqs, st.servo_period_s)
        q = q_filter(freqs, st.servo_period_s)
        self.g_plus = []
        for a0 in self.poses:
            ff = plant_matrices(fd_ff, a0) if fd_ff is not None else None
            g = reference_response(fd, a0, gains, st.servo_period_s, freqs, ff, st.delay, st.friction.slope, deriv)
            gh = np.conj(np.swapaxes(g, 1, 2))
            self.g_plus.append(q[:, None, None] * np.linalg.solve(gh @ g + MU**2 * np.eye(3)[None], gh))

    @functools.cached_property
    def blend(self) -> np.ndarray:
        """(POSES, N) blend of the poses' corrections at each tick (linear in the mean crank angle)."""
        k, s = self.knots, self.s
        w = np.zeros((k.size, s.size))
        if np.ptp(k) == 0:
            w[0] = 1.0
            return w
        order = np.argsort(k)
        ks = k[order]
        i = np.clip(np.searchsorted(ks, s) - 1, 0, ks.size - 2)
        span = np.where(ks[i + 1] > ks[i], ks[i + 1] - ks[i], 1.0)
        fr = np.clip((s - ks[i]) / span, 0.0, 1.0)
        cols = np.arange(s.size)
        np.add.at(w, (order[i], cols), 1.0 - fr)
        np.add.at(w, (order[i + 1], cols), fr)
        return w

    def apply(self, e: np.ndarray) -> np.ndarray:
        """(N, 3) reference correction (rad) for the (N, 3) angle error at the ticks."""
        spec = np.fft.rfft(e, n=self.n_fft, axis=0)
        w = self.blend
        out = np.zeros_like(e)
        for wp, gp in zip(w, self.g_plus, strict=True):
            out += wp[:, None] * np.fft.irfft(np.einsum("fij,fj->fi", gp, spec), n=self.n_fft, axis=0)[: e.shape[0]]
        return out


def drive_columns(table: CrankTable, alpha_rows: np.ndarray, model: Model) -> tuple[dict, Evaluation]:
    """The crank-table columns of a drive table with angles ``alpha_rows`` at the table's rows: the model's
    evaluation of their spline (torques: its inverse dynamics), the platform columns and ``t_record_s`` of
    ``table`` (its target) kept."""
    ev = model.evaluate(Table(table.t, alpha_rows, source=table.source).sample(table.t))
    platform = {c: table.columns[c] for c in PLATFORM_COLUMNS if c in table.columns}
    return crank_table_columns(ev, table.columns.get("t_record_s"), platform), ev


def target_at(drive: CrankTable, target_rows: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(N, 3) target crank angles at the ticks: the spline of the target at the table's rows."""
    return Table(drive.t, target_rows).sample(t).alpha


def correct(
    drive: CrankTable, target_rows: np.ndarray, t: np.ndarray, played: np.ndarray, inverse: LoopInverse
) -> np.ndarray:
    """One correction step: the drive's new angles (rad) at its rows.

    Parameters
    ----------
    drive : the table that was played.
    target_rows : (rows, 3) target crank angles at its rows (``target_angles``).
    t : (N,) servo ticks.
    played : (N, 3) played angles at the ticks (rad): the model's, or a measured run's.
    inverse : G^+ of the loop.
    """
    from scipy.interpolate import CubicSpline

    dr = inverse.apply(target_at(drive, target_rows, t) - played)
    rows = np.clip(drive.t, t[0], t[-1])  # rows past the last tick keep its correction
    return drive.alpha + CubicSpline(t, dr, axis=0)(rows)


def measured_angles(run: CrankTable, t: np.ndarray) -> np.ndarray:
    """(N, 3) angles of a measured run at the ticks (linear between its samples: exact where they coincide).

    Raises InputError naming the file when the run does not cover the table's ticks.
    """
    tol = 1e-9 + 0.5 * (float(np.min(np.diff(run.t))) if run.t.size > 1 else 0.0)
    if run.t[0] > t[0] + tol or run.t[-1] < t[-1] - tol:
        raise InputError(f"the measured run covers t_s = {run.t[0]:.6g} .. {run.t[-1]:.6g} s, but the table is "
                         f"played from {t[0]:.6g} to {t[-1]:.6g} s (the run's t_s is the table's time)",
                         file=run.source)  # fmt: skip
    return np.column_stack([np.interp(t, run.t, run.alpha[:, k]) for k in range(3)])


def compensate(
    table: CrankTable,
    model: Model,
    settings: PlaybackSettings,
    limits: Limits | None,
    iterations: int,
    first: PlaybackResult | None = None,
    progress: Progress | None = None,
) -> Compensation:
    """Iterate the drive table ``iterations`` times on the closed-loop plant model.

    Parameters
    ----------
    table : an earthquake crank table (its platform columns are the target).
    model : the model of its torques; the plant is it with the settings' errors.
    settings, limits : as for ``play``.
    iterations : number of correction steps (>= 1).
    first : the table's own play, when already played (else played here).
    progress : hears the plays' progress.

    Returns
    -------
    Compensation (``iterations`` entries after the uncompensated one).
    """
    if not table.is_quake:
        raise InputError("--compensate is for earthquake tables (a t_record_s column and platform columns)",
                         file=table.source)  # fmt: skip
    if iterations < 1:
        raise InputError(f"expected at least one iteration, got {iterations}", key="--compensate")
    target = target_angles(table, model)
    t0 = time.perf_counter()
    res = first if first is not None else play(table, model, settings, limits, progress)
    plays = [res.stats["total_s"] if first is not None else time.perf_counter() - t0]
    entries = [iteration_entry(0, res.quake, "model play of the table", res)]
    inverse = LoopInverse(model, settings, res.gains, target_at(table, target, res.t))
    drive, corr_s, first_res = table, [], res
    for i in range(1, iterations + 1):
        _require_whole(res, i - 1)
        t1 = time.perf_counter()
        alpha = correct(drive, target, res.t, res.record.alpha, inverse)
        cols, ev = drive_columns(table, alpha, model)
        drive = table_of_columns(cols, f"{table.source} (compensated, iteration {i})")
        t2 = time.perf_counter()
        res = play(drive, model, settings, limits, progress)
        corr_s.append(t2 - t1)
        plays.append(time.perf_counter() - t2)
        entries.append(iteration_entry(i, res.quake, "model play of the compensated table", res))
    checks = check(ev, limits) if limits is not None else []
    return Compensation(drive, cols, ev, checks, entries, first_res, res, corr_s, plays)


def _require_whole(res: PlaybackResult, i: int) -> None:
    """Refuse to correct from a play that diverged part way (its error covers only part of the table)."""
    if res.stats["ticks_played"] < res.stats["ticks"]:
        what = "the table" if i == 0 else f"the table of iteration {i}"
        raise InfeasibleError(f"compensation stopped: {what} played only {res.stats['ticks_played']} of "
                              f"{res.stats['ticks']} ticks ({res.message[0]})")  # fmt: skip


def correct_measured(
    table: CrankTable,
    run: CrankTable,
    model: Model,
    settings: PlaybackSettings,
    limits: Limits | None,
    progress: Progress | None = None,
) -> Compensation:
    """The correction step on a measured run of ``table`` in place of the model's play.

    The run's angles at the servo ticks (``measured_angles``) are the played ones. Entries:
    the measured run's fidelity (the spline of its angles at the ticks through the model's
    kinematics: the encoders do not see between ticks), then the model's play of the corrected
    table (a prediction).
    """
    if not table.is_quake:
        raise InputError("--measured is for earthquake tables (a t_record_s column and platform columns)",
                         file=table.source)  # fmt: skip
    target = target_angles(table, model)
    t = tick_times(table, settings.servo_period_s)
    played = measured_angles(run, t)
    ev_run = model.evaluate(Table(run.t, run.alpha, source=run.source).sample(t))
    fid = quake_fidelity(table, t, ev_run, settings, settings.servo_period_s)
    entries = [iteration_entry(0, fid, f"measured run {run.source}")]
    gains = gains_of(plant_of(model, settings)[1], settings, table.alpha[0])
    t1 = time.perf_counter()
    inverse = LoopInverse(model, settings, gains, target_at(table, target, t))
    alpha = correct(table, target, t, played, inverse)
    cols, ev = drive_columns(table, alpha, model)
    drive = table_of_columns(cols, f"{table.source} (corrected by {run.source})")
    t2 = time.perf_counter()
    res = play(drive, model, settings, limits, progress)
    entries.append(iteration_entry(1, res.quake, "model play of the corrected table (prediction)", res))
    checks = check(ev, limits) if limits is not None else []
    return Compensation(drive, cols, ev, checks, entries, None, res, [t2 - t1], [time.perf_counter() - t2])
