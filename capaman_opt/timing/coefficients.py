"""The torque along a path in (a, b) form, and what the limits allow there.

With b(sigma) = sigma_dot^2 and a(sigma) = sigma_ddot (Verscheure et al., IEEE TAC 54(10),
2009) the crank torques are linear in (a, b)::

    tau(sigma) = m(sigma) a + c(sigma) b + g(sigma),
    g = tau(alpha, 0, 0),  m = tau(alpha, 0, alpha') - g,  c = tau(alpha, alpha', alpha'') - g,

computed with the model's own CasADi ``tau_fun`` (exact: tau is linear in alpha_ddot and
quadratic in alpha_dot). ``max_feasible_b`` is the maximum velocity curve;
``least_feasible_duration`` the least uniform stretch of a timing within the limits.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from capaman_opt.caching import PerModel
from capaman_opt.limits import Limits, torque_bound, within
from capaman_opt.model import compiled
from capaman_opt.model.model import Model
from capaman_opt.timing.paths import CrankPath

_COEF = PerModel(2)  # model -> its coefficient Functions (with and without the rates; compiled once)
_COEF_MAPS = PerModel(8)  # model -> that Function mapped, by sample count: a few grid sizes at a time
COEF_NAMES = ("g", "m", "c", "dg", "dm", "dc")


def _coef_function(model: Model) -> ca.Function:
    """(alpha, alpha', alpha'', alpha''') -> g, m, c and their sigma-derivatives, from ``model.tau_fun``
    (compiled to C, as the model's own numeric Functions are)."""
    return _COEF.get(model, "coefficients", lambda: _build_coef_function(model))


def _static_function(model: Model) -> ca.Function:
    """(alpha, alpha', alpha'') -> g, m, c in one Function: compiled with its common subexpressions merged,
    its three torques share the kinematics (a third of the instructions of three calls of ``tau_fun``)."""
    return _COEF.get(model, "static", lambda: _build_coef_function(model, rates=False))


def _build_coef_function(model: Model, rates: bool = True) -> ca.Function:
    al, d1, d2, d3 = (ca.SX.sym(n, 3) for n in ("alpha", "d1", "d2", "d3"))
    z = ca.SX.zeros(3)
    tau = model.tau_fun
    g = tau(al, z, z)
    m0 = tau(al, z, d1)
    c0 = tau(al, d1, d2)
    if not rates:
        f = ca.Function("path_coefficients_static", [al, d1, d2], [g, m0 - g, c0 - g], ["alpha", "d1", "d2"],
                        list(COEF_NAMES[:3]))  # fmt: skip
        return compiled.compile_function(f, merge=True) if model.compiled else f
    # Derivatives along the path by forward AD (for torque-rate limits).
    dg = ca.jtimes(g, al, d1)
    dm = ca.jtimes(m0, ca.vertcat(al, d1), ca.vertcat(d1, d2)) - dg
    dc = ca.jtimes(c0, ca.vertcat(al, d1, d2), ca.vertcat(d1, d2, d3)) - dg
    f = ca.Function(
        "path_coefficients", [al, d1, d2, d3], [g, m0 - g, c0 - g, dg, dm, dc],
        ["alpha", "d1", "d2", "d3"], list(COEF_NAMES),
    )  # fmt: skip
    return compiled.compile_function(f) if model.compiled else f


def path_coefficients(
    model: Model, path: CrankPath, sigma: np.ndarray, side: np.ndarray | None = None, rates: bool = True
) -> dict:
    """Coefficients of tau = m a + c b + g along a path.

    Parameters
    ----------
    model : the model.
    path : the path.
    sigma : (n,) path parameters; ``side`` (n,) -1/+1 for one-sided values at breakpoints.
    rates : also the sigma-derivatives of g, m, c (for jerk and torque-rate limits).

    Returns
    -------
    dict of (n, 3) arrays: ``alpha``, ``d1``, ``d2``, ``d3`` (path derivatives, rad),
    ``g``, ``m``, ``c`` (N m) and, with ``rates``, ``dg``, ``dm``, ``dc`` (their
    sigma-derivatives, N m). Evaluated by compiled code, so a microsecond or two per point.
    """
    sigma = np.atleast_1d(np.asarray(sigma, float))
    al, d1, d2, d3 = path.derivs(sigma) if side is None else path.side_derivs(sigma, side)
    res = {"alpha": al, "d1": d1, "d2": d2, "d3": d3}
    n = len(sigma)
    if not rates:
        mapped = _COEF_MAPS.get(model, ("static", n), lambda: _static_function(model).map(n, "serial"))
        res.update(zip(COEF_NAMES, compiled.buffer_call(mapped, [al, d1, d2], n), strict=False))
        return res
    mapped = _COEF_MAPS.get(model, n, lambda: _coef_function(model).map(n, "serial"))
    out = compiled.buffer_call(mapped, [al, d1, d2, d3], n)
    res.update(zip(COEF_NAMES, out, strict=True))
    return res


def jerk_and_torque_rate(
    model: Model, path: CrankPath, sched, t: np.ndarray, side: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(n, 3) crank jerk (rad/s^3) and torque rate (N m/s) of a path timing, exactly.

    jerk = d1 s3 + 3 d2 sd a + d3 sd^3 and dtau/dt = sd (dm a + dc b + 2 c a + dg) + m s3,
    with sd, a, s3 the first three time derivatives of sigma, d1..d3 the path derivatives
    and dm, dc, dg the sigma-derivatives of the torque coefficients.
    """
    sigma, sd, a, s3 = sched.state3(t, side)
    c = path_coefficients(model, path, sigma, side)
    b = sd**2
    jerk = c["d1"] * s3[:, None] + 3 * c["d2"] * (sd * a)[:, None] + c["d3"] * (sd**3)[:, None]
    rate = (
        c["dm"] * (sd * a)[:, None] + c["m"] * s3[:, None] + c["dc"] * (sd * b)[:, None]
        + 2 * c["c"] * (sd * a)[:, None] + c["dg"] * sd[:, None]
    )  # fmt: skip
    return jerk, rate


# ---------------------------------------------------------------------- the phase plane
def feasible(coef: dict, limits: Limits, b: np.ndarray) -> np.ndarray:
    """(n,) True where some a meets the torque, speed, acceleration and torque-speed limits at b (1/s^2).

    Each limit bounds m a + rest in a band |.| <= bound; the torque band is
    ``limits.torque_bound`` at the speed |alpha'| sqrt(b) (torque limit and motor line).
    """
    g, m, c, d1, d2 = (coef[k] for k in ("g", "m", "c", "d1", "d2"))
    bb = b[:, None]
    lo = np.full(len(b), -np.inf)
    hi = np.full(len(b), np.inf)
    ok = np.ones(len(b), bool)

    def band(coef_a: np.ndarray, rest: np.ndarray, bound: np.ndarray) -> None:
        nonlocal lo, hi, ok
        for k in range(3):
            ca_, r, bd = coef_a[:, k], rest[:, k], bound[:, k]
            small = np.abs(ca_) < 1e-12
            ok &= ~small | (np.abs(r) <= bd)
            with np.errstate(divide="ignore", invalid="ignore"):
                e1, e2 = (-bd - r) / ca_, (bd - r) / ca_
            lo = np.where(small, lo, np.maximum(lo, np.minimum(e1, e2)))
            hi = np.where(small, hi, np.minimum(hi, np.maximum(e1, e2)))

    speed = np.abs(d1) * np.sqrt(bb)
    if limits.torque is not None or limits.stall_torque is not None:
        bound = torque_bound(limits, speed)
        ok &= np.all(bound >= 0, axis=1)  # beyond the no-load speed no torque is left
        band(m, c * bb + g, np.maximum(bound, 0))
    ok &= within(limits, b, alpha_dot=speed)
    if limits.accel is not None:
        band(d1, d2 * bb, np.full_like(speed, limits.accel))
    return ok & (lo <= hi)


def max_feasible_b(coef: dict, limits: Limits, iters: int = 50) -> np.ndarray:
    """The maximum velocity curve: the largest b = sigma_dot^2 at which some a meets the
    torque, speed, acceleration and torque-speed limits at each point.

    Parameters
    ----------
    coef : ``path_coefficients`` at n points.
    limits : the limits (SI).
    iters : bisection steps (0: the scan only, enough to tell where no b is feasible).

    Returns
    -------
    (n,) b_max (1/s^2); -1 where no (a, b >= 0) is feasible; inf where b is unbounded.
    The feasible b need not start at 0 (where alpha' = 0, only a large enough b may hold
    the torque), so b is scanned over 0 and 1e-6..1e10 1/s^2 before the bisection.
    """
    n = len(coef["g"])
    scan = np.concatenate([[0.0], np.logspace(-6, 10, 97)])
    # Every scan value at every point in one call (the points repeated, scan value by scan value).
    keys = ("g", "m", "c", "d1", "d2")
    tiled = {k: np.tile(coef[k], (len(scan), 1)) for k in keys}
    ok = feasible(tiled, limits, np.repeat(scan, n)).reshape(len(scan), n).T
    last = len(scan) - 1 - np.argmax(ok[:, ::-1], axis=1)  # largest feasible scan value
    unbounded = ok[:, -1]
    lo = scan[last]
    hi = scan[np.minimum(last + 1, len(scan) - 1)]
    for _ in range(iters):
        mid = (lo + hi) / 2
        f = feasible(coef, limits, mid)
        lo, hi = np.where(f, mid, lo), np.where(f, hi, mid)
    return np.where(~ok.any(axis=1), -1.0, np.where(unbounded, np.inf, lo))


def least_feasible_duration(model: Model, schedule, limits: Limits) -> float | None:
    """The least duration to which ``schedule`` can be stretched uniformly within the
    torque, speed, acceleration and torque-speed limits (s); None if no stretch is feasible.

    Under a uniform stretch of duration D0 to D, with s = (D0 / D)^2, the torque is
    g + (tau - g) s, the speed scales with sqrt(s), the acceleration with s: exact.
    """
    t, side = schedule.dense_times(10)
    tr = schedule.sample_sided(t, side)
    tau = model.torques(tr.alpha, tr.alpha_dot, tr.alpha_ddot)
    g = model.torques(tr.alpha, np.zeros_like(tr.alpha), np.zeros_like(tr.alpha))
    d = tau - g

    s_lo, s_hi = 1e-8, 1e8  # the stretches searched (s outside: None)
    if limits.stall_torque is None:
        # Every bound is then linear in s or in sqrt(s): the largest feasible s per sample in closed form.
        with np.errstate(divide="ignore", invalid="ignore"):
            caps = [np.full(1, np.inf)]
            if limits.torque is not None:
                if np.any(np.abs(g) > limits.torque):
                    return None  # the static torque alone breaks the limit
                caps.append(np.where(d != 0, (limits.torque - np.sign(d) * g) / np.abs(d), np.inf))
            if limits.speed is not None:
                caps.append((limits.speed / np.abs(tr.alpha_dot)) ** 2)
            if limits.accel is not None:
                caps.append(limits.accel / np.abs(tr.alpha_ddot))
        lo = float(min(np.min(c) for c in caps))
        if not s_lo <= lo <= s_hi:
            return None
        return schedule.duration / math.sqrt(lo)

    def ok(s: float) -> bool:
        values = {"tau": g + d * s, "alpha_dot": tr.alpha_dot * math.sqrt(s), "alpha_ddot": tr.alpha_ddot * s}
        return bool(np.all(within(limits, t, **values)))

    # The motor line (its bound falls with the speed, ~sqrt(s)): a scan, then bisection.
    grid = np.logspace(math.log10(s_lo), math.log10(s_hi), 161)
    j = next((k for k, s in enumerate(grid) if not ok(s)), None)  # the first stretch that fails ends the scan
    if j is None or j == 0:
        return None
    lo, hi = grid[j - 1], grid[j]
    for _ in range(60):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return schedule.duration / math.sqrt(lo)
