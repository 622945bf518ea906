"""The closed loop at the servo rate: one CasADi Function per servo period, run with ``mapaccum``.

One tick of MODEL.md section 11, for all three cranks at once:

    alpha_m = q round(alpha / q)                    (encoder step q; exact when q = 0)
    e_j     = alpha_ref(t_j) - alpha_m
    D_j     = (e_j - e_{j-1}) / T_s
    I'      = I_{j-1} + T_s e_j
    u_raw   = f tau_ff(t_j) + kp e_j + ki I' + kd D_j
    u_j     = clip(u_raw, -tau_max, tau_max);  I_j = I' unless |u_raw| > tau_max (then I_{j-1})
    applied = u_j, or u_{j-1} with a one-period delay
    (alpha, alpha_dot) over [t_j, t_j + T_s): forward dynamics under the held torque, k RK4 substeps

The loop state is z = (alpha, alpha_dot, I, e_prev, u_prev) (15,); the tick Function
returns the next state and a record of the tick (state at t_j, acceleration right
after t_j, command, applied torque, saturation flags), followed by the state and
acceleration at the start of every RK4 substep (what an accelerometer on the platform
sees between ticks: RK4's first stage of each substep, so recording it costs nothing). ``run_loop`` plays the whole
table in chunks of ``CHUNK`` ticks, each one call of a cached ``mapaccum`` Function.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from capaman_opt.caching import LRU, PerModel
from capaman_opt.model.forward import ForwardDynamics
from capaman_opt.nlp import Progress

CHUNK = 2000  # ticks per mapaccum call: one progress report per chunk, and a bounded graph
_PARAMS = ("kp", "ki", "kd", "f", "tau_max", "q", "delay", "T", "c_v", "c_c", "omega_eps")
_PARAM_SIZES = (3, 3, 3, 1, 3, 1, 1, 1, 3, 3, 1)
REC = ("alpha", "alpha_dot", "alpha_ddot", "u", "u_applied", "saturated")  # 3 rows each in the tick record


@dataclass(frozen=True)
class LoopParams:
    """Numbers of one playback, SI (see the module docstring). Arrays (3,) per crank."""

    kp: np.ndarray
    ki: np.ndarray
    kd: np.ndarray
    feedforward: bool
    tau_max: np.ndarray  # a large number where there is no saturation
    encoder_step: float
    delay: bool
    period: float
    c_v: np.ndarray
    c_c: np.ndarray
    omega_eps: float

    def values(self) -> list:
        """The parameter inputs of the tick Function, in order."""
        return [
            self.kp, self.ki, self.kd, float(self.feedforward), self.tau_max, self.encoder_step,
            float(self.delay), self.period, self.c_v, self.c_c, self.omega_eps,
        ]  # fmt: skip


@dataclass(frozen=True)
class LoopRecord:
    """What the loop did at each tick t_j (arrays (N, 3), SI).

    Attributes
    ----------
    alpha, alpha_dot : plant state at t_j.
    alpha_ddot : plant acceleration just after t_j (under the applied torque).
    u : command computed at t_j (after saturation).
    u_applied : torque applied over [t_j, t_j + T_s) (u, or u_{j-1} with delay).
    saturated : bool, the command was clipped at t_j.
    ticks : number of ticks played (less than asked when the plant left the finite range).
    fine_alpha, fine_alpha_dot, fine_alpha_ddot : (N k, 3) the plant's state and acceleration at the
        start of each of the k RK4 substeps of every tick, in time order (t_j + i T_s / k); the first
        of each tick is the tick's own.
    substeps : k.
    """

    alpha: np.ndarray
    alpha_dot: np.ndarray
    alpha_ddot: np.ndarray
    u: np.ndarray
    u_applied: np.ndarray
    saturated: np.ndarray
    ticks: int
    fine_alpha: np.ndarray
    fine_alpha_dot: np.ndarray
    fine_alpha_ddot: np.ndarray
    substeps: int

    def window(self, a: int, b: int) -> LoopRecord:
        """The record of ticks a to b - 1."""
        b = min(b, self.ticks)
        a = min(a, b)
        k = self.substeps
        f = slice(a * k, b * k)
        return LoopRecord(self.alpha[a:b], self.alpha_dot[a:b], self.alpha_ddot[a:b], self.u[a:b],
                          self.u_applied[a:b], self.saturated[a:b], b - a, self.fine_alpha[f], self.fine_alpha_dot[f],
                          self.fine_alpha_ddot[f], k)  # fmt: skip


class ServoLoop:
    """Tick and chunk Functions of the closed loop for one plant and substep count, built once.

    Parameters
    ----------
    fd : the plant's forward dynamics.
    substeps : RK4 steps per servo period.
    """

    def __init__(self, fd: ForwardDynamics, substeps: int) -> None:
        self.fd, self.substeps = fd, int(substeps)
        z = ca.SX.sym("z", 15)
        r, ff = ca.SX.sym("alpha_ref", 3), ca.SX.sym("tau_ff", 3)
        p = [ca.SX.sym(n, s) for n, s in zip(_PARAMS, _PARAM_SIZES, strict=True)]
        delay, T, cv, cc, eps = p[6:]
        alpha, ad, integ, e_prev, u_prev = (z[3 * i : 3 * i + 3] for i in range(5))
        u, sat, integ_next, e = self._command(alpha, r, ff, integ, e_prev, p)
        u_app = delay * u_prev + (1 - delay) * u
        fric = (cv, cc, eps)
        a0 = fd.accel(alpha, ad, u_app, *fric)
        x = ca.vertcat(alpha, ad)
        h = T / self.substeps
        fine = []
        for i in range(self.substeps):
            a_i = a0 if i == 0 else fd.accel(x[0:3], x[3:6], u_app, *fric)
            fine += [x, a_i]  # the substep's state and acceleration: RK4's first stage, recorded
            x = _rk4(fd, x, u_app, h, fric, ca.vertcat(x[3:6], a_i))
        z_next = ca.vertcat(x, integ_next, e, u)
        rec = ca.vertcat(alpha, ad, a0, u, u_app, sat, *fine)
        names = ["z", "alpha_ref", "tau_ff", *_PARAMS]
        self.tick = ca.Function("servo_tick", [z, r, ff, *p], [z_next, rec], names, ["z_next", "record"])
        u0, _, _, e0 = self._command(alpha, r, ff, ca.DM.zeros(3), e_prev, p)
        self.command = ca.Function("servo_command", [z, r, ff, *p], [u0, e0], names, ["u", "e"])
        self._chunks = LRU(4)  # by tick count: CHUNK, and the last chunk of each record length

    @staticmethod
    def _command(alpha: ca.SX, r: ca.SX, ff: ca.SX, integ: ca.SX, e_prev: ca.SX, p: list) -> tuple:
        kp, ki, kd, f, tau_max, q, _delay, T, *_ = p
        q_safe = ca.if_else(q > 0, q, 1.0)
        alpha_m = ca.if_else(q > 0, q_safe * ca.floor(alpha / q_safe + 0.5), alpha)
        e = r - alpha_m
        d = (e - e_prev) / T
        i_try = integ + T * e
        u_raw = f * ff + kp * e + ki * i_try + kd * d
        sat = ca.fabs(u_raw) > tau_max
        u = ca.fmin(ca.fmax(u_raw, -tau_max), tau_max)
        integ_next = ca.if_else(sat, integ, i_try)  # anti-windup by clamping
        return u, sat, integ_next, e

    def chunk(self, n: int) -> ca.Function:
        """The tick Function accumulated over n ticks (cached by n)."""
        return self._chunks.get(n, lambda: self.tick.mapaccum(f"servo_{n}", n))

    def initial_state(
        self, alpha0: np.ndarray, alpha_dot0: np.ndarray, r0: np.ndarray, ff0: np.ndarray, prm: LoopParams
    ) -> np.ndarray:
        """z_0: the table's first state, I_{-1} = 0, e_{-1} = e_0, and u_{-1} = u_0 (with a delay the first
        command is held for two periods)."""
        z = np.concatenate([alpha0, alpha_dot0, np.zeros(9)])
        _, e0 = self.command(z, r0, ff0, *prm.values())
        z[9:12] = np.array(e0).ravel()
        u0, _ = self.command(z, r0, ff0, *prm.values())
        z[12:15] = np.array(u0).ravel()
        return z


def _rk4(fd: ForwardDynamics, x: ca.SX, u: ca.SX, h: ca.SX, fric: tuple, k1: ca.SX) -> ca.SX:
    def f(y: ca.SX) -> ca.SX:
        return ca.vertcat(y[3:6], fd.accel(y[0:3], y[3:6], u, *fric))

    k2 = f(x + h / 2 * k1)
    k3 = f(x + h / 2 * k2)
    k4 = f(x + h * k3)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


_LOOPS = PerModel(4)  # substep counts kept per plant: one per controller period and friction, a few a session


def servo_loop(fd: ForwardDynamics, substeps: int) -> ServoLoop:
    """The ServoLoop of this plant and substep count, built once and cached beside the forward dynamics."""
    return _LOOPS.get(fd, substeps, lambda: ServoLoop(fd, substeps))


def run_loop(
    loop: ServoLoop,
    z0: np.ndarray,
    alpha_ref: np.ndarray,
    tau_ff: np.ndarray,
    prm: LoopParams,
    progress: Progress | None = None,
) -> LoopRecord:
    """Play N ticks: chunks of ``CHUNK`` ticks, one CasADi call each.

    Parameters
    ----------
    loop : the plant's servo loop.
    z0 : (15,) initial loop state (``ServoLoop.initial_state``).
    alpha_ref, tau_ff : (N, 3) reference angles (rad) and feed-forward torques (N m) at the ticks.
    prm : loop parameters.
    progress : hears ``{"phase": "playback", "done": ticks done, "total": N}`` after each chunk.

    Returns
    -------
    LoopRecord. Stops early (``ticks`` < N) at the first chunk where the plant state is
    no longer finite; the record then holds only the finite ticks.
    """
    n = alpha_ref.shape[0]
    vals = prm.values()
    recs, z, done = [], np.asarray(z0, float), 0
    while done < n:
        m = min(CHUNK, n - done)
        zs, rec = loop.chunk(m)(z, alpha_ref[done : done + m].T, tau_ff[done : done + m].T, *vals)
        rec = np.array(rec).T
        zs = np.array(zs)
        ok = np.all(np.isfinite(rec), axis=1)
        if not ok.all():
            recs.append(rec[: int(np.argmin(ok))])
            break
        recs.append(rec)
        z = zs[:, -1]
        done += m
        if progress is not None:
            progress({"phase": "playback", "done": done, "total": n})
    k = loop.substeps
    r = np.vstack(recs) if recs else np.zeros((0, 18 + 9 * k))
    cols = {name: r[:, 3 * i : 3 * i + 3] for i, name in enumerate(REC)}
    fine = r[:, 18:].reshape(-1, 9)  # rows (tick, substep) in time order: alpha, alpha_dot, alpha_ddot
    return LoopRecord(
        alpha=cols["alpha"], alpha_dot=cols["alpha_dot"], alpha_ddot=cols["alpha_ddot"], u=cols["u"],
        u_applied=cols["u_applied"], saturated=cols["saturated"] > 0.5, ticks=r.shape[0],
        fine_alpha=fine[:, 0:3], fine_alpha_dot=fine[:, 3:6], fine_alpha_ddot=fine[:, 6:9], substeps=k,
    )  # fmt: skip
