"""Identification of the moving mass, its inertia and the cranks' friction from a logged run.

The crank torque is linear in the parameters theta (``PARAM_NAMES``):

    tau = Y(alpha, alpha_dot, alpha_ddot) theta + tau_0(alpha, alpha_dot, alpha_ddot)

- the moving body at H (platform plus payload): m, the first moment m c and the inertia
  about H, I_H (platform axes; ``dynamics.inverse_dynamics_linear``);
- J_k, each parallelogram's inertia reduced to its crank (with any reflected rotor inertia);
- per crank the friction of MODEL.md section 11, c_v alpha_dot + c_c tanh(alpha_dot / omega_eps).

tau_0 holds what is not estimated: the parallelograms' weight G_k cos alpha_k, the rods'
masses and the external load, all the problem's. The regressor Y is taken by AD of the
CasADi torque graph (``Regressor``: one Function built once, mapped over the samples).

Rates and accelerations come from a zero-phase Savitzky-Golay smoothing of the logged
angles (``smooth``: a centred polynomial fit, differentiated; the ends, where the window
is not centred, are left out of the fit). The estimate is linear least squares on the
columns the data excite (``identify``), with physical consistency enforced (a constrained
least squares by IPOPT, taken only when the unconstrained answer breaks it).
"""

from __future__ import annotations

import csv
import functools
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import casadi as ca
import numpy as np
from scipy.linalg import qr
from scipy.signal import savgol_filter

from capaman_opt.caching import LRU
from capaman_opt.errors import InfeasibleError, InputError
from capaman_opt.io.crank_table import numbers_of
from capaman_opt.model.dynamics import BODY_NAMES, barycentric_vector, inverse_dynamics_linear
from capaman_opt.model.params import Load, Payload, Robot, composite_body
from capaman_opt.playback.drives import DEFAULT_OMEGA_EPS, Friction

K = (1, 2, 3)
J_NAMES = tuple(f"J_{k}" for k in K)
VISCOUS_NAMES = tuple(f"c_v{k}" for k in K)
COULOMB_NAMES = tuple(f"c_c{k}" for k in K)
PARAM_NAMES = BODY_NAMES + J_NAMES + VISCOUS_NAMES + COULOMB_NAMES
N_PARAMS = len(PARAM_NAMES)
PARAM_UNITS = ("kg",) + ("kg m",) * 3 + ("kg m^2",) * 6 + ("kg m^2",) * 3 + ("N m s/rad",) * 3 + ("N m",) * 3
# Torque columns of a log, in the order they are looked for: what acted on the plant at the tick
# (playback's played.csv), what the drive commanded (played.csv, a drive's log), a plain log's.
TORQUE_PREFIXES = ("tau_applied", "tau_cmd", "tau")
RANK_TOL = 1e-6  # a scaled regressor's direction with sigma / sigma_max below this is not identified
DEFAULT_WINDOW_S = 0.051  # s, Savitzky-Golay window (odd sample count at or below it)
POLYORDER = 4  # Savitzky-Golay polynomial degree
UNIFORM_TOL = 1e-3  # relative spread of the sample period a log may have


# ---------------------------------------------------------------------- the log
@dataclass(frozen=True)
class Log:
    """A logged run, SI.

    Attributes
    ----------
    t : (N,) servo tick times (s), uniform.
    alpha : (N, 3) measured crank angles (rad).
    tau : (N, 3) the drives' torque (N m).
    torque_columns : the column prefix the torque came from (``TORQUE_PREFIXES``).
    source : the file, for messages.
    """

    t: np.ndarray
    alpha: np.ndarray
    tau: np.ndarray
    torque_columns: str
    source: str

    @property
    def period(self) -> float:
        """Sample period (s)."""
        return float((self.t[-1] - self.t[0]) / (len(self.t) - 1))


def read_log(path: str | Path) -> Log:
    """Read a log CSV: ``t_s, alpha{k}_deg`` and a torque triple (``TORQUE_PREFIXES``, e.g. ``tau{k}_Nm``).

    Parameters
    ----------
    path : the CSV file; ``played.csv`` of ``capaman-opt playback`` qualifies (its
        ``tau_applied{k}_Nm``, the torque that acted at each tick, is taken).

    Returns
    -------
    Log. Raises InputError naming the file, line and column (missing column, empty or
    non-numeric field, NaN, time not increasing or not uniformly sampled).
    """
    p = Path(path)
    try:
        with open(p, newline="", encoding="utf-8") as fh:
            rows = [(i, r) for i, r in enumerate(csv.reader(fh), 1) if r and not r[0].lstrip().startswith("#")]
    except FileNotFoundError:
        raise InputError("no such log file", file=str(p)) from None
    except (OSError, csv.Error, UnicodeDecodeError) as e:
        raise InputError(f"cannot read the log ({e})", file=str(p)) from None
    if len(rows) < 2:
        raise InputError("expected a header and data rows", file=str(p))
    hline, header = rows[0]
    header = [h.strip() for h in header]
    prefix = next((q for q in TORQUE_PREFIXES if all(f"{q}{k}_Nm" in header for k in K)), "tau")
    need = ["t_s", *(f"alpha{k}_deg" for k in K), *(f"{prefix}{k}_Nm" for k in K)]
    missing = [c for c in need if c not in header]
    if missing:
        raise InputError(f"missing column(s) {', '.join(missing)}; expected {', '.join(need)}", file=str(p), line=hline)
    data = numbers_of(p, rows[1:], header, set(need))
    col = {h: data[:, j] for j, h in enumerate(header)}
    body_lines = [line for line, _ in rows[1:]]
    for c in need:  # every field of the columns used must hold a number
        bad = np.flatnonzero(~np.isfinite(col[c]))
        if bad.size:
            raise InputError(f"column {c} (column {header.index(c) + 1}): no value", file=str(p),
                             line=body_lines[bad[0]])  # fmt: skip
    t = col["t_s"]
    if t.size < 4 * POLYORDER:
        raise InputError(f"expected at least {4 * POLYORDER} samples, got {t.size}", file=str(p))
    dt = np.diff(t)
    bad = np.flatnonzero(dt <= 0)
    if bad.size:
        i = int(bad[0])
        raise InputError(f"column t_s (column {header.index('t_s') + 1}): time must increase ({t[i + 1]:.9g} s "
                         f"after {t[i]:.9g} s)", file=str(p), line=body_lines[i + 1])  # fmt: skip
    mean = (t[-1] - t[0]) / (t.size - 1)
    off = np.flatnonzero(np.abs(dt - mean) > UNIFORM_TOL * mean)
    if off.size:
        i = int(off[0])
        raise InputError(f"column t_s (column {header.index('t_s') + 1}): expected a uniform sample period "
                         f"({mean:.6g} s), got a step of {dt[i]:.6g} s", file=str(p),
                         line=body_lines[i + 1])  # fmt: skip
    alpha = np.radians(np.column_stack([col[f"alpha{k}_deg"] for k in K]))
    tau = np.column_stack([col[f"{prefix}{k}_Nm"] for k in K])
    return Log(t, alpha, tau, prefix, str(p))


# ---------------------------------------------------------------------- smoothing
@dataclass(frozen=True)
class Smoothed:
    """Angles, rates and accelerations of a log's interior samples (SI), and how they were obtained.

    Attributes
    ----------
    keep : (N,) bool, the samples used (the window's half-width left out at each end).
    alpha, alpha_dot, alpha_ddot : (n, 3) at the kept samples.
    tau : (n, 3) the logged torque there.
    method : a JSON-friendly description of the smoothing.
    """

    keep: np.ndarray
    alpha: np.ndarray
    alpha_dot: np.ndarray
    alpha_ddot: np.ndarray
    tau: np.ndarray
    method: dict


def smooth(log: Log, window_s: float = DEFAULT_WINDOW_S, polyorder: int = POLYORDER, hold: bool = True) -> Smoothed:
    """Zero-phase Savitzky-Golay smoothing and differentiation of the logged angles.

    Parameters
    ----------
    log : the run.
    window_s : window length (s); the odd sample count at or below it (at least polyorder + 3).
    polyorder : degree of the local polynomial.
    hold : the torque of tick j was held from t_j to t_j+1 (zero-order hold, MODEL.md section 11):
        the smoothed acceleration at t_j is the mean of those on either side, so the torque
        matched with it is the mean of the commands held before and after t_j.

    Returns
    -------
    Smoothed. The fit is centred (zero phase); the half-window at each end, where it is not,
    is dropped.
    """
    h = log.period
    n = max(polyorder + 3, int(window_s / h + 1e-9))
    n = n if n % 2 else n - 1
    n = max(n, polyorder + 3 + (polyorder + 3 + 1) % 2)
    if 2 * n > log.t.size:
        raise InputError(f"the log has {log.t.size} samples, too few for a {n}-sample smoothing window",
                         file=log.source)  # fmt: skip
    out = [savgol_filter(log.alpha, n, polyorder, deriv=d, delta=h, axis=0, mode="interp") for d in (0, 1, 2)]
    tau = log.tau.copy()
    if hold:
        tau[1:] = 0.5 * (log.tau[1:] + log.tau[:-1])
    keep = np.zeros(log.t.size, bool)
    keep[n // 2 : log.t.size - n // 2] = True
    method = {"method": "Savitzky-Golay (zero phase), derivatives of the local polynomial",
              "window_samples": n, "window_s": n * h, "polyorder": polyorder,
              "samples_dropped_each_end": n // 2,
              "torque": "mean of the commands held before and after each tick (zero-order hold)" if hold
              else "as logged"}  # fmt: skip
    return Smoothed(keep, *(o[keep] for o in out), tau[keep], method)


# ---------------------------------------------------------------------- the regressor
class Regressor:
    """Y and tau_0 of ``PARAM_NAMES`` for one robot: a CasADi Function built once, mapped over samples.

    Parameters
    ----------
    robot : geometry, rod masses and G_k (the body, J_k and friction are the unknowns).
    load : the constant external wrench of the problem, if any.
    omega_eps : the friction law's regularisation speed (rad/s).
    """

    def __init__(self, robot: Robot, load: Load | None = None, omega_eps: float = DEFAULT_OMEGA_EPS) -> None:
        self.robot, self.load, self.omega_eps = robot, load, omega_eps
        q, qd, qdd = (ca.SX.sym(n, 3) for n in ("alpha", "alpha_dot", "alpha_ddot"))
        theta = ca.SX.sym("theta", N_PARAMS)
        nb = len(BODY_NAMES)
        tau = inverse_dynamics_linear(robot, q, qd, qdd, theta[:nb], theta[nb : nb + 3], load)
        tau += theta[nb + 3 : nb + 6] * qd + theta[nb + 6 : nb + 9] * ca.tanh(qd / omega_eps)
        y = ca.jacobian(tau, theta)
        tau0 = ca.substitute(tau, theta, ca.DM.zeros(N_PARAMS))  # linear: tau = Y theta + tau_0
        self.fun = ca.Function("regressor", [q, qd, qdd], [ca.vec(y), tau0], ["alpha", "alpha_dot", "alpha_ddot"],
                               ["Y", "tau0"])  # fmt: skip
        self._maps = LRU(4)  # mapped Functions by sample count (a log and its validation log)

    def __call__(self, alpha: np.ndarray, alpha_dot: np.ndarray, alpha_ddot: np.ndarray) -> tuple[np.ndarray, ...]:
        """(N, 3, n_params) regressor rows and (N, 3) tau_0 of N samples (SI)."""
        n = alpha.shape[0]
        y, tau0 = self._maps.get(n, lambda: self.fun.map(n))(alpha.T, alpha_dot.T, alpha_ddot.T)
        y = np.asarray(y).reshape(3, N_PARAMS, n, order="F").transpose(2, 0, 1)
        return y, np.asarray(tau0).T

    def stacked(self, alpha: np.ndarray, alpha_dot: np.ndarray, alpha_ddot: np.ndarray) -> tuple[np.ndarray, ...]:
        """(3N, n_params) W and (3N,) tau_0, sample-major (rows t_0 crank 1..3, t_1 ...)."""
        y, tau0 = self(alpha, alpha_dot, alpha_ddot)
        return y.reshape(-1, N_PARAMS), tau0.reshape(-1)


def prior_parameters(robot: Robot, payload: Payload | None, viscous: np.ndarray, coulomb: np.ndarray) -> np.ndarray:
    """theta of the problem's model (its body, J_k, friction): the values kept where the data say nothing."""
    body = composite_body(robot, payload)
    return np.concatenate([barycentric_vector(body.mass, body.com, body.inertia), robot.J, viscous, coulomb])


def column_scale(w: np.ndarray) -> np.ndarray:
    """(n_params,) Euclidean norms of W's columns (1 for an all-zero column): W / scale has unit columns."""
    s = np.linalg.norm(w, axis=0)
    return np.where(s > 0, s, 1.0)


def scaled_condition(w: np.ndarray) -> float:
    """Condition number sigma_max / sigma_min of W with its columns scaled to unit Euclidean norm."""
    sv = np.linalg.svd(w / column_scale(w), compute_uv=False)
    return float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf


# ---------------------------------------------------------------------- physical consistency
def pseudo_inertia(theta: np.ndarray | ca.SX) -> np.ndarray | ca.SX:
    """The 4x4 pseudo-inertia [[tr(I_H)/2 1 - I_H, m c], [m c^T, m]] of the body parameters.

    It is positive definite exactly when m > 0 and the inertia about the mass centre is positive
    definite and satisfies the triangle inequality (Wensing, Kim, Slotine 2017).
    """
    sym = isinstance(theta, (ca.SX, ca.MX))
    lib = ca if sym else np
    xx, xy, xz, yy, yz, zz = (theta[i] for i in range(4, 10))
    half = (xx + yy + zz) / 2
    rows = [[half - xx, -xy, -xz, theta[1]], [-xy, half - yy, -yz, theta[2]], [-xz, -yz, half - zz, theta[3]],
            [theta[1], theta[2], theta[3], theta[0]]]  # fmt: skip
    return lib.vertcat(*[lib.horzcat(*r) for r in rows]) if sym else np.array(rows, dtype=float)


def consistency_violations(theta: np.ndarray, j_min: np.ndarray, rel: float = 1e-9) -> list[str]:
    """What in theta no rigid body and no friction can have, in words (empty when consistent).

    The pseudo-inertia may be singular (a thin plate, as the preset's platform, is a rigid body): its
    smallest eigenvalue must be >= -rel times its largest.
    """
    out = []
    if theta[0] <= 0:
        out.append(f"mass {theta[0]:.6g} kg is not positive")
    elif (lam := np.linalg.eigvalsh(pseudo_inertia(theta)))[0] < -rel * lam[-1]:  # the boundary (a plate) is a body
        out.append("the inertia about the mass centre is not positive definite or breaks the triangle inequality")
    nb = len(BODY_NAMES)
    for k in range(3):
        if theta[nb + k] < j_min[k]:
            out.append(f"J_{k + 1} = {theta[nb + k]:.6g} kg m^2 is below its links' point-mass part {j_min[k]:.6g}")
    for k, name in enumerate(VISCOUS_NAMES + COULOMB_NAMES):
        if theta[nb + 3 + k] < 0:
            out.append(f"{name} = {theta[nb + 3 + k]:.6g} is negative")
    return out


def link_point_mass_inertia(robot: Robot) -> np.ndarray:
    """(3,) the part of J_k the links' masses give alone: (m_b + m_d) (b/2)^2 + m_c b^2 (kg m^2)."""
    b = np.asarray(robot.crank_length_m)
    return (np.asarray(robot.crank_mass_kg) + np.asarray(robot.follower_mass_kg)) * (b / 2) ** 2 \
        + np.asarray(robot.coupler_mass_kg) * b**2  # fmt: skip


_TRIL = np.tril_indices(4)


def _body_of_pseudo(p4: ca.SX) -> ca.SX:
    """The body parameters (``BODY_NAMES``) of a pseudo-inertia: m, m c, I_H = tr(Sigma) 1 - Sigma."""
    sig = p4[:3, :3]
    i_h = ca.trace(sig) * ca.SX.eye(3) - sig
    return ca.vertcat(p4[3, 3], p4[0:3, 3], i_h[0, 0], i_h[0, 1], i_h[0, 2], i_h[1, 1], i_h[1, 2], i_h[2, 2])


@functools.cache
def _constrained_solver() -> ca.Function:
    """IPOPT on min |W_s x - y|^2 (through H = W_s^T W_s, g = W_s^T y) with the body written as a pseudo-inertia
    L L^T (L lower triangular: positive semi-definite by construction); the data are parameters, so the solver
    is built once per process. Body entries kept at the prior are equality constraints."""
    nb = len(BODY_NAMES)
    lv = ca.SX.sym("L", len(_TRIL[0]))
    rest = ca.SX.sym("rest", N_PARAMS - nb)  # J_k and friction, scaled
    hm = ca.SX.sym("H", N_PARAMS, N_PARAMS)
    g = ca.SX.sym("g", N_PARAMS)
    scale = ca.SX.sym("scale", N_PARAMS)
    low = ca.SX.zeros(4, 4)
    for n, (i, j) in enumerate(zip(*_TRIL, strict=True)):
        low[i, j] = lv[n]
    body = _body_of_pseudo(low @ low.T)
    x = ca.vertcat(body / scale[:nb], rest)
    nlp = {"x": ca.vertcat(lv, rest), "p": ca.vertcat(ca.vec(hm), g, scale),
           "f": 0.5 * ca.dot(x, hm @ x) - ca.dot(g, x), "g": body / scale[:nb]}  # fmt: skip
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-12,
            "ipopt.max_iter": 3000}  # fmt: skip
    return ca.nlpsol("identify_ls", "ipopt", nlp, opts)


def constrained_fit(ws: np.ndarray, y: np.ndarray, scale: np.ndarray, lbx: np.ndarray, ubx: np.ndarray,
                    x0: np.ndarray) -> tuple[np.ndarray, str]:  # fmt: skip
    """The scaled least-squares estimate under the consistency constraints (IPOPT), and IPOPT's status.

    ``lbx``/``ubx`` bound the scaled J_k and friction (and fix what is kept at the prior, body entries too);
    x0 is the scaled prior, the start.
    """
    solver = _constrained_solver()
    nb = len(BODY_NAMES)
    prior = x0 * scale
    p4 = pseudo_inertia(prior)
    # start strictly inside (a plate's pseudo-inertia, the preset's, is singular)
    p4 = p4 + 1e-3 * np.diag([np.trace(p4[:3, :3]) / 3] * 3 + [p4[3, 3]])
    l0 = np.linalg.cholesky(p4)[_TRIL]
    fixed = lbx[:nb] == ubx[:nb]
    lbg = np.where(fixed, lbx[:nb], -np.inf)
    ubg = np.where(fixed, ubx[:nb], np.inf)
    res = solver(x0=np.concatenate([l0, np.clip(x0[nb:], lbx[nb:], ubx[nb:])]),
                 p=np.concatenate([(ws.T @ ws).ravel(order="F"),
                                   ws.T @ y, scale]),
                 lbx=np.concatenate([np.full(l0.size, -np.inf), lbx[nb:]]),
                 ubx=np.concatenate([np.full(l0.size, np.inf), ubx[nb:]]), lbg=lbg, ubg=ubg)  # fmt: skip
    body = np.asarray(res["g"]).ravel()
    # IPOPT may end a hair outside a bound (its bound relaxation): the bounds are the answer's, exactly
    rest = np.clip(np.asarray(res["x"]).ravel()[l0.size :], lbx[nb:], ubx[nb:])
    return np.concatenate([body, rest]), str(solver.stats()["return_status"])


# ---------------------------------------------------------------------- the estimate
@dataclass
class Identification:
    """The estimate and what the data say about it (SI).

    Attributes
    ----------
    theta : (n_params,) the parameters ``PARAM_NAMES`` (the prior where not identified).
    std : (n_params,) standard deviations (NaN where not identified).
    identified : (n_params,) bool, the columns estimated from the data.
    unidentifiable : the combinations the data cannot separate, in words.
    condition_number : of the regressor, columns scaled to unit norm (all columns excited).
    condition_number_identified : the same over the identified columns.
    consistency : "unconstrained" (already consistent) or "constrained (...)", and what was broken.
    residual_rms_Nm : per crank, RMS of logged minus predicted torque on the fitted samples.
    samples : rows of the fit (3 per sample).
    smoothing : the smoothing used.
    prior : (n_params,) the problem's values.
    """

    theta: np.ndarray
    std: np.ndarray
    identified: np.ndarray
    unidentifiable: list[str]
    condition_number: float
    condition_number_identified: float
    consistency: dict
    residual_rms_Nm: np.ndarray
    samples: int
    smoothing: dict
    prior: np.ndarray
    omega_eps: float
    extra: dict = field(default_factory=dict)

    @property
    def mass(self) -> float:
        """The moving mass at H (kg)."""
        return float(self.theta[0])

    @property
    def com(self) -> np.ndarray:
        """(3,) its mass centre, from H, platform frame (m)."""
        return self.theta[1:4] / self.theta[0]

    @property
    def inertia_h(self) -> np.ndarray:
        """(3, 3) its inertia about H, platform axes (kg m^2)."""
        v = self.theta[4:10]
        return np.array([[v[0], v[1], v[2]], [v[1], v[3], v[4]], [v[2], v[4], v[5]]])

    @property
    def inertia_c(self) -> np.ndarray:
        """(3, 3) its inertia about its mass centre, platform axes (kg m^2)."""
        c = self.com
        return self.inertia_h - self.mass * (c @ c * np.eye(3) - np.outer(c, c))


def _combinations(vt: np.ndarray, sv: np.ndarray) -> list[str]:
    """The right singular directions of the scaled regressor below RANK_TOL, in words."""
    out = []
    for s, v in zip(sv, vt, strict=True):
        if s > RANK_TOL * sv[0]:
            continue
        big = np.flatnonzero(np.abs(v) >= 0.1 * np.abs(v).max())
        terms = " ".join(f"{'+' if v[i] >= 0 else '-'} {abs(v[i]):.3g} {PARAM_NAMES[i]}/s" for i in big)
        out.append(f"{terms.lstrip('+ ')} (s: column norms; sigma/sigma_max = {s / sv[0]:.2g})")
    return out


def identify(data: Smoothed, reg: Regressor, prior: np.ndarray, robot: Robot) -> Identification:
    """Least-squares estimate of ``PARAM_NAMES`` from a smoothed log.

    Parameters
    ----------
    data : the smoothed log.
    reg : the robot's regressor.
    prior : (n_params,) the problem's parameters, kept for what the data do not excite.
    robot : the robot (for the links' point-mass part of J_k, a lower bound).

    Returns
    -------
    Identification. Raises InfeasibleError when the data excite nothing identifiable, or not
    the moving mass, naming the parameters and why.
    """
    w, tau0 = reg.stacked(data.alpha, data.alpha_dot, data.alpha_ddot)
    y = data.tau.reshape(-1) - tau0
    scale = column_scale(w)
    zero = np.linalg.norm(w, axis=0) <= 1e-12 * max(np.linalg.norm(w), 1e-300)
    ws = w / scale
    sv_all = np.linalg.svd(ws, compute_uv=False)
    cond_all = float(sv_all[0] / sv_all[-1]) if sv_all[-1] > 0 else math.inf
    # Which columns to estimate: QR with column pivoting on the excited ones; the trailing pivots
    # past the numerical rank are kept at the prior.
    excited = np.flatnonzero(~zero)
    ident = np.zeros(N_PARAMS, bool)
    unident = [f"{PARAM_NAMES[i]}: its regressor column is zero (the motion does not excite it)"
               for i in np.flatnonzero(zero)]  # fmt: skip
    if excited.size:
        _, r, piv = qr(ws[:, excited], mode="economic", pivoting=True)
        d = np.abs(np.diag(r))
        rank = int(np.sum(d > RANK_TOL * d[0]))
        ident[excited[piv[:rank]]] = True
        if rank < excited.size:
            _, sv, vt = np.linalg.svd(ws[:, excited], full_matrices=False)
            full_vt = np.zeros((vt.shape[0], N_PARAMS))
            full_vt[:, excited] = vt
            unident += [f"{' '.join(PARAM_NAMES[i] for i in excited[piv[rank:]])} kept at the prior; the data "
                        "cannot separate " + c for c in _combinations(full_vt, sv)]  # fmt: skip
    if not ident.any() or not ident[0]:
        why = "; ".join(unident) or "no column is excited"
        raise InfeasibleError(f"the data excite nothing identifiable{' for the moving mass' if ident.any() else ''}"
                              f": {why}")  # fmt: skip
    # Unconstrained least squares on the identified columns, the others at the prior.
    fixed = ~ident
    y_free = y - w[:, fixed] @ prior[fixed]
    x_free, *_ = np.linalg.lstsq(ws[:, ident], y_free, rcond=None)
    theta = prior.copy()
    theta[ident] = x_free / scale[ident]
    j_min = link_point_mass_inertia(robot)
    broken = consistency_violations(theta, j_min)
    consistency = {"enforced": "pseudo-inertia positive semi-definite, as L L^T (m >= 0, inertia about the mass centre "
                   "positive semi-definite with the triangle inequality), J_k >= links' point-mass part, friction >= 0",
                   "broken_by_unconstrained": broken, "solution": "unconstrained"}  # fmt: skip
    if broken:
        nb = len(BODY_NAMES)
        lbx, ubx = np.full(N_PARAMS, -np.inf), np.full(N_PARAMS, np.inf)
        lbx[nb : nb + 3] = j_min / scale[nb : nb + 3]
        lbx[nb + 3 :] = 0.0
        lbx[0] = 0.0
        lbx[fixed] = ubx[fixed] = prior[fixed] / scale[fixed]
        x0 = prior / scale
        x, status = constrained_fit(ws, y, scale, lbx, ubx, x0)
        theta = x * scale
        consistency["solution"] = f"constrained least squares (IPOPT: {status})"
    resid = (y - w @ theta).reshape(-1, 3)
    dof = max(y.size - int(ident.sum()), 1)
    sigma2 = float(np.sum(resid**2) / dof)
    std = np.full(N_PARAMS, np.nan)
    wi = ws[:, ident]
    cov = sigma2 * np.linalg.inv(wi.T @ wi)
    std[ident] = np.sqrt(np.maximum(np.diag(cov), 0.0)) / scale[ident]
    sv_i = np.linalg.svd(wi, compute_uv=False)
    return Identification(
        theta=theta, std=std, identified=ident, unidentifiable=unident, condition_number=cond_all,
        condition_number_identified=float(sv_i[0] / sv_i[-1]), consistency=consistency,
        residual_rms_Nm=np.sqrt(np.mean(resid**2, axis=0)), samples=int(data.alpha.shape[0]),
        smoothing=data.method, prior=prior, omega_eps=reg.omega_eps,
    )  # fmt: skip


def predict(reg: Regressor, data: Smoothed, theta: np.ndarray) -> np.ndarray:
    """(n, 3) torque of the parameters theta on a smoothed log's samples (N m)."""
    y, tau0 = reg(data.alpha, data.alpha_dot, data.alpha_ddot)
    return y @ theta + tau0


def torque_rms_error(data: Smoothed, predicted: np.ndarray) -> dict:
    """RMS of logged minus ``predicted`` torque (``predict``), per crank and over all, and the logged peak (N m)."""
    err = data.tau - predicted
    return {"per_crank_Nm": np.sqrt(np.mean(err**2, axis=0)).tolist(), "all_Nm": float(np.sqrt(np.mean(err**2))),
            "peak_logged_Nm": float(np.max(np.abs(data.tau)))}  # fmt: skip


# ---------------------------------------------------------------------- as problem-file tables
def _try_robot(robot: Robot, **kw: object) -> Robot | None:
    try:
        return replace(robot, **kw)
    except InputError:
        return None


def _payload_or_none(mass: float, com: np.ndarray, inertia: np.ndarray) -> Payload | None:
    try:
        return Payload(float(mass), tuple(float(x) for x in com), _mat(inertia))
    except InputError:
        return None


def _mat(a: np.ndarray) -> tuple:
    a = 0.5 * (np.asarray(a, float) + np.asarray(a, float).T)
    return tuple(tuple(float(x) for x in row) for row in a)


def _shift(m: float, d: np.ndarray) -> np.ndarray:
    return m * (d @ d * np.eye(3) - np.outer(d, d))


def body_split(robot: Robot, mass: float, com: np.ndarray, inertia_c: np.ndarray) -> tuple[Robot, Payload | None, str]:
    """The identified body written as the robot's platform (mass centre at H) plus a payload.

    Parameters
    ----------
    robot : the problem's robot (its platform is the first choice of the platform part).
    mass, com, inertia_c : the identified body: kg, (3,) m from H, (3, 3) about its mass centre.

    Returns
    -------
    (robot, payload, how): the problem's platform and the rest as the payload when that rest
    is a rigid body; else the whole body as the platform (mass centre at H); else half of the
    mass as the platform at H and half as a point mass at 2 c (whose sum has mass centre c and
    inertia I_C when the platform's is I_C - m S(c)). Raises InputError when none is a rigid body.
    """
    m0, i0 = robot.platform_mass_kg, np.asarray(robot.platform_inertia_kgm2, float)
    mp = mass - m0
    if mp > 1e-9 * mass:
        cp = mass * com / mp
        # I_C = I0 + S_m0(-c) + I_p + S_mp(cp - c), all about the composite mass centre c
        ip = inertia_c - i0 - _shift(m0, -com) - _shift(mp, cp - com)
        pl = _payload_or_none(mp, cp, ip)
        if pl is not None:
            return robot, pl, "the problem's platform plus the identified rest as [payload]"
    if float(np.linalg.norm(com)) <= 1e-6:
        r = _try_robot(robot, platform_mass_kg=float(mass), platform_inertia_kgm2=_mat(inertia_c))
        if r is not None:
            return r, None, "the whole body as the platform (its mass centre is at H)"
    r = _try_robot(robot, platform_mass_kg=float(mass / 2), platform_inertia_kgm2=_mat(inertia_c - _shift(mass, com)))
    if r is not None:
        return r, Payload(float(mass / 2), tuple(float(2 * x) for x in com)), \
            "half the mass as the platform at H, half as a point mass at 2 c"  # fmt: skip
    raise InputError("the identified body cannot be written as a platform at H plus a payload")


def link_inertias(robot: Robot, crank_j: np.ndarray) -> Robot:
    """The robot with crank and follower centroidal inertias (equal shares) giving J_k = ``crank_j``.

    The links' masses stay (they set G_k, which is not estimated); the shares are clipped at 0.
    """
    rest = np.maximum((np.asarray(crank_j) - link_point_mass_inertia(robot)) / 2, 0.0)
    v = tuple(float(x) for x in rest)
    return replace(robot, crank_inertia_kgm2=v, follower_inertia_kgm2=v)


def identified_tables(ident: Identification, robot: Robot) -> tuple[dict, str]:
    """The ``[robot]``, ``[payload]`` and ``[playback.friction]`` tables of an identification, and the split used.

    Returns
    -------
    ({"robot": {...}, "payload": {...} or absent, "playback": {"friction": {...}}}, words), values
    keyed and in units as problem files read them.
    """
    nb = len(BODY_NAMES)
    r, pl, how = body_split(robot, ident.mass, ident.com, ident.inertia_c)
    r = link_inertias(r, ident.theta[nb : nb + 3])
    tables: dict = {"robot": r.to_dict()}
    if pl is not None:
        tables["payload"] = pl.to_dict()
    tables["playback"] = {"friction": {"viscous_Nms": ident.theta[nb + 3 : nb + 6].tolist(),
                                       "coulomb_Nm": ident.theta[nb + 6 : nb + 9].tolist(),
                                       "omega_eps_radps": ident.omega_eps}}  # fmt: skip
    return tables, how


# ---------------------------------------------------------------------- a whole run
def _entry(value: np.ndarray | float, std: np.ndarray | float) -> dict:
    v, s = np.asarray(value, float), np.asarray(std, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.where(np.abs(v) > 0, s / np.abs(v), np.nan)
    return {"value": v.tolist(), "std": s.tolist(), "rel_std": rel.tolist()}


def parameters_record(ident: Identification) -> dict:
    """``parameters`` of identification.json: mass, com, inertia (about the mass centre), links, friction.

    The standard deviations of com and inertia are propagated to first order from those of m, m c
    and I_H (their correlations neglected, stated in the record).
    """
    th, sd = ident.theta, np.nan_to_num(ident.std, nan=np.nan)
    nb = len(BODY_NAMES)
    m, com = ident.mass, ident.com
    com_std = np.sqrt((sd[1:4] / m) ** 2 + (th[1:4] * sd[0] / m**2) ** 2)
    ih_std = np.zeros((3, 3))
    for (i, j), s in zip(zip(*np.triu_indices(3), strict=True), sd[4:10], strict=True):
        ih_std[i, j] = ih_std[j, i] = s
    return {
        "mass_kg": _entry(m, sd[0]),
        "com_m": _entry(com, com_std),
        "inertia_kgm2": _entry(ident.inertia_c, ih_std) | {
            "about": "the mass centre, platform axes (std: of the inertia about H)",
            "about_H": ident.inertia_h.tolist()},
        "first_moment_kgm": _entry(th[1:4], sd[1:4]),
        "crank_inertia_kgm2": _entry(th[nb : nb + 3], sd[nb : nb + 3]),
        "friction": {"viscous_Nms": _entry(th[nb + 3 : nb + 6], sd[nb + 3 : nb + 6]),
                     "coulomb_Nm": _entry(th[nb + 6 : nb + 9], sd[nb + 6 : nb + 9]),
                     "omega_eps_radps": ident.omega_eps},
        "std_note": "from the residual variance and (W^T W)^-1 of the identified columns; NaN (null) where "
                    "a parameter is kept at the prior; com std to first order, correlations neglected",
    }  # fmt: skip


def toml_text(tables: dict, header: str) -> str:
    """TOML of nested tables of numbers, lists of numbers and strings (what identified.toml holds)."""

    def value(v: object) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (int, float)):
            return repr(float(v)) if math.isfinite(float(v)) else "0.0"
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        return "[" + ", ".join(value(x) for x in v) + "]"

    lines = [f"# {h}" for h in header.splitlines()]

    def table(name: str, d: dict) -> None:
        subs = [(k, v) for k, v in d.items() if isinstance(v, dict)]
        if len(subs) < len(d):  # a table of sub-tables only needs no header of its own
            lines.extend(["", f"[{name}]"])
        lines.extend(f"{k} = {value(v)}" for k, v in d.items() if not isinstance(v, dict))
        for k, v in subs:
            table(f"{name}.{k}", v)

    for name, d in tables.items():
        table(name, d)
    return "\n".join(lines) + "\n"


@dataclass
class IdentifyRun:
    """A whole ``identify``: the log (and validation log) smoothed, the estimate, its torque fits.

    ``fits`` are the (label, t, logged torque, predicted torque) curves of the torque-fit figure;
    ``tables``/``how`` the identified problem tables and the body split (``identified_tables``).
    """

    log: Log
    val: Log | None
    ident: Identification
    prior: np.ndarray
    tables: dict
    how: str
    fit: dict
    fit_val: dict | None
    fits: list
    problem: dict | None = None

    def toml(self) -> str:
        """The text of identified.toml."""
        header = (f"capaman-opt identify {self.log.source}: the identified moving body ({self.how}), link "
                  "inertias and\nfriction. Use with any verb: capaman-opt <verb> --problem this file (or copy "
                  "its tables).")
        return toml_text(self.tables, header)

    def to_dict(self) -> dict:
        """The record of identification.json (versions added by the writer)."""
        ident, log, val, fit, fit_val = self.ident, self.log, self.val, self.fit, self.fit_val
        return {
            "parameters": parameters_record(ident),
            "condition_number": ident.condition_number,
            "condition_number_identified": ident.condition_number_identified,
            "condition_scaling": "regressor columns scaled to unit Euclidean norm over the fitted samples",
            "torque_rms_error_Nm": {"log": fit["all_Nm"], "validate": None if fit_val is None else fit_val["all_Nm"]},
            "torque_fit": {"log": fit, "validate": fit_val},
            "identified": [n for n, b in zip(PARAM_NAMES, ident.identified, strict=True) if b],
            "unidentifiable": ident.unidentifiable,
            "parameter_vector": {"names": list(PARAM_NAMES), "units": list(PARAM_UNITS),
                                 "value": ident.theta.tolist(), "std": ident.std.tolist(),
                                 "prior": self.prior.tolist()},
            "consistency": ident.consistency,
            "smoothing": ident.smoothing,
            "samples_fitted": ident.samples,
            "not_estimated": "G_k (parallelogram weights), rod masses, geometry and load: the problem's",
            "identified_toml": {"file": "identified.toml", "body_split": self.how},
            "inputs": {"log": log.source, "log_torque_columns": f"{log.torque_columns}{{k}}_Nm",
                       "log_samples": int(log.t.size), "log_period_s": log.period,
                       "validate": val.source if val is not None else None, "problem": self.problem},
        }  # fmt: skip

    def lines(self, stem: str) -> list[str]:
        """The summary printed on stdout (the mass, the condition number, the torque fit, what is not identified)."""
        m = parameters_record(self.ident)["mass_kg"]
        first = (f"{stem}: moving mass {m['value']:.6g} kg (std {m['std']:.3g}); condition number "
                 f"{self.ident.condition_number:.4g} (columns scaled); torque RMS error {self.fit['all_Nm']:.4g} N m"
                 + (f", on {self.val.source}: {self.fit_val['all_Nm']:.4g} N m" if self.fit_val else ""))  # fmt: skip
        return [first, *(f"  not identified: {u}" for u in self.ident.unidentifiable)]


def identify_run(
    log_path: str, validate_path: str | None, robot: Robot, payload: Payload | None, load: Load | None,
    friction: Friction, window_s: float, problem: dict | None = None,
) -> IdentifyRun:
    """Read the log(s) -> smooth -> identify -> the torque fits: everything ``identify`` writes.

    ``friction`` is the problem's ``[playback.friction]`` (``viscous_Nms``, ``coulomb_Nm``,
    ``omega_eps_radps``): the prior of the friction and the Coulomb law's smoothing.
    """
    log = read_log(log_path)
    val = read_log(validate_path) if validate_path else None
    data = smooth(log, window_s)
    val_data = smooth(val, window_s) if val is not None else None
    reg = Regressor(robot, load, friction.omega_eps_radps)
    prior = prior_parameters(robot, payload, np.asarray(friction.viscous_Nms), np.asarray(friction.coulomb_Nm))
    ident = identify(data, reg, prior, robot)
    tables, how = identified_tables(ident, robot)
    pred = predict(reg, data, ident.theta)
    fit, fit_val = torque_rms_error(data, pred), None
    fits = [("log " + Path(log.source).name, log.t[data.keep], data.tau, pred)]
    if val_data is not None:
        pred_val = predict(reg, val_data, ident.theta)
        fit_val = torque_rms_error(val_data, pred_val)
        fits.append(("validation " + Path(val.source).name, val.t[val_data.keep], val_data.tau, pred_val))
    return IdentifyRun(log, val, ident, prior, tables, how, fit, fit_val, fits, problem)
