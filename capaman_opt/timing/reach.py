"""Min-time path retiming without an interior point: the reachability pass.

On a constant-a grid (``path_nlp``) every limit row of grid interval i -- torque, speed
and acceleration at both sides of its nodes and at its midpoint, with the package's exact
b(theta) and a on the interval, and the speed bound on b at the nodes -- is linear in the
pair (b_i, b_i+1): the feasible pairs of each interval form a polygon. Least time then
needs no interior point (Pham & Pham, "A new approach to time-optimal path
parameterization based on reachability analysis", IEEE T-RO 34(3), 2018: TOPP-RA):

1. a backward pass gives the controllable sets K_i, the b_i from which the end can be
   reached within the limits. Each is an interval, found exactly by eliminating b_i+1
   (Fourier-Motzkin) from interval i's half-planes and b_i+1 in K_i+1;
2. a forward pass takes, node by node, the largest b_i+1 in K_i+1 that interval i's rows
   allow from b_i.

Where raising b_i never lowers what interval i allows for b_i+1, the result is the pointwise
largest feasible b, hence the least time, in O(N). This transcription also has rows that
add b_i and b_i+1 with one sign (the midpoint speed; rows next to a crank at rest), where the
greedy profile can zig-zag and lose up to ~3e-4 of the time: ``chain`` finishes from it to the
exact optimum. The controllable sets also tell where no timing exists (an empty set).

The rows (``stages``), the projections and both sweeps run compiled from C (``native``: built
once per machine, cached on disk). Without a C compiler the projections run in NumPy and the
sweeps as CasADi Functions on its VM, chunk by chunk: the same steps, with bit-identical results
(``tests/timing/test_native``).
"""

from __future__ import annotations

import functools
import threading
from dataclasses import dataclass

import casadi as ca
import numpy as np

from capaman_opt.model import compiled
from capaman_opt.timing import native
from capaman_opt.timing.schedules import CONST, LINEAR, RAMP_IN, RAMP_OUT, Grid

BIG = 1e30  # stands for an infinite bound (0 * BIG stays 0 in the sweeps, 0 * inf would not)
CHUNK = 128  # stages per call of a compiled sweep
FLAGS = frozenset({"speed", "accel"})  # limit kinds beyond torque whose rows are half-planes in (b_i, b_i+1)
SAME = 1e-12  # rows whose normalised coefficients agree to this are one direction (the tightest is kept)
# Coefficients below this (rows normalised to max |coefficient| = 1) are zero: at one-sided points next
# to a crank at rest alpha' is ~1e-12, and its row would tie b_i+1 to b_i by a factor 1e-11 that the
# greedy profile takes literally (b_i+1 ~ 0). The rows move by less than 1e-8 of b: below IPOPT's tolerance.
ZERO = 1e-8
EMPTY_TOL = 1e-9  # relative slack of the emptiness tests and of the final check of every row


def applicable(grid: Grid, flags: frozenset) -> bool:
    """True when the pass solves min-time exactly: constant a (and ramps) on every interval, and
    no limit beyond torque, speed and acceleration (the motor line, jerk and torque rate are not
    linear in b)."""
    return not np.any(grid.types == LINEAR) and flags <= FLAGS


@dataclass(frozen=True)
class Family:
    """The rows of one limit family: value = u b_i + w b_i+1 + gamma in [lo, hi], per point and crank.

    Attributes
    ----------
    name : the row family ("torque", "speed", "accel").
    points : (P,) constraint points of the rows.
    u, w, gamma : (P, 3) coefficients.
    lo, hi : the bounds (-inf / inf when absent).
    """

    name: str
    points: np.ndarray
    u: np.ndarray
    w: np.ndarray
    gamma: np.ndarray
    lo: float
    hi: float

    def values(self, b: np.ndarray, ip: np.ndarray) -> np.ndarray:
        """(P, 3) row values for node values b (ip: the interval of every constraint point)."""
        i = ip[self.points]
        return self.u * b[i, None] + self.w * b[i + 1, None] + self.gamma


def ab_coefficients(types: np.ndarray, theta: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, ...]:
    """a and b(theta) at points of intervals as (ca0, ca1, cb0, cb1): a = ca0 b_i + ca1 b_i+1,
    b(theta) = cb0 b_i + cb1 b_i+1 (constant a: a = (b_i+1 - b_i) / 2h; ramps: ``path_nlp._weights``)."""
    cst, ro, ri = types == CONST, types == RAMP_OUT, types == RAMP_IN
    z = np.zeros_like(theta)
    ca0 = np.where(cst, -0.5 / h, np.where(ri, -2 / 3 * np.cbrt(1 - theta) / h, z))
    ca1 = np.where(cst, 0.5 / h, np.where(ro, 2 / 3 * np.cbrt(theta) / h, z))
    cb0 = np.where(cst, 1 - theta, np.where(ri, (1 - theta) ** (4 / 3), z))
    cb1 = np.where(cst, theta, np.where(ro, theta ** (4 / 3), z))
    return ca0, ca1, cb0, cb1


def family(name: str, points: np.ndarray, coef_ab: tuple, alpha: np.ndarray, beta: np.ndarray,
           gamma: np.ndarray, bounds: tuple[float, float]) -> Family:  # fmt: skip
    """The rows alpha a + beta b + gamma in ``bounds`` at ``points`` (coef_ab: ``ab_coefficients`` there)."""
    ca0, ca1, cb0, cb1 = (c[:, None] for c in coef_ab)
    return Family(name, points, alpha * ca0 + beta * cb0, alpha * ca1 + beta * cb1, gamma, *bounds)


# ---------------------------------------------------------------------- half-planes
@dataclass(frozen=True)
class Stages:
    """Interval i's rows as half-planes p b_i + q b_i+1 <= s (each normalised to max(|p|, |q|) = 1),
    padded to W per interval (0 b_i + 0 b_i+1 <= BIG), and the bounds lb, ub on b at the nodes."""

    p: np.ndarray
    q: np.ndarray
    s: np.ndarray
    lb: np.ndarray
    ub: np.ndarray


def _normalise(p: np.ndarray, q: np.ndarray, s: np.ndarray) -> None:
    """Scale rows to max(|p|, |q|) = 1 in place, coefficients below ``ZERO`` set to 0."""
    nrm = np.maximum(np.abs(p), np.abs(q))
    nz = nrm > 0
    p[nz], q[nz], s[nz] = p[nz] / nrm[nz], q[nz] / nrm[nz], s[nz] / nrm[nz]
    p[np.abs(p) < ZERO], q[np.abs(q) < ZERO] = 0.0, 0.0


def _uniform(families: list[Family], ip: np.ndarray, n: int) -> list[int] | None:
    """Points per interval of each family when every family has the same number on every interval,
    laid out interval by interval (the grids of ``path_nlp``: then no sort is needed); else None."""
    counts = []
    for f in families:
        k, rem = divmod(len(f.points), n)
        if rem or not np.array_equal(ip[f.points], np.repeat(np.arange(n), k)):
            return None
        counts.append(k)
    return counts


def _stages_uniform(families: list[Family], counts: list[int], n: int, lb: np.ndarray, ub: np.ndarray) -> Stages:
    """``stages`` on a uniform layout: the rows of a point, one per crank, side by side, and the copies
    one direction across cranks (cranks that move alike) merged into the tightest, without a sort."""
    blocks = []
    for f, k in zip(families, counts, strict=True):
        for sign, bound in ((1.0, f.hi), (-1.0, f.lo)):
            if np.isfinite(bound):
                p, q, s = sign * f.u, sign * f.w, sign * (bound - f.gamma)  # (n k, 3)
                _normalise(p, q, s)
                keep = np.ones(p.shape, bool)
                for j in range(1, p.shape[1]):
                    for i in range(j):
                        same = keep[:, i] & keep[:, j] & (np.abs(p[:, j] - p[:, i]) < SAME) & (
                            np.abs(q[:, j] - q[:, i]) < SAME)  # fmt: skip
                        s[:, i] = np.where(same, np.minimum(s[:, i], s[:, j]), s[:, i])
                        keep[:, j] &= ~same
                blocks.append(tuple(a.reshape(n, 3 * k) for a in (p, q, s, keep)))
    if not blocks:
        z = np.zeros((n, 1))
        return Stages(z, z.copy(), np.full((n, 1), BIG), lb, ub)
    P, Q, S, K = (np.hstack([b[j] for b in blocks]) for j in range(4))
    P, Q, S, K = _pack(K, P, Q, S, fill=0.0)
    S = np.where(K, S, BIG)
    return Stages(P, Q, S, np.asarray(lb, float), np.minimum(np.asarray(ub, float), BIG))


def _stages_native(lib, families: list[Family], counts: list[int], n: int, lb: np.ndarray, ub: np.ndarray) -> Stages:
    """``_stages_uniform`` compiled (``native.stage_rows``: the same rows in the same order)."""
    cat = [np.concatenate([getattr(f, a).ravel() for f in families] or [np.zeros(0)]) for a in ("u", "w", "gamma")]
    size = n * max(6 * sum(counts), 1)
    P, Q, S = np.empty(size), np.empty(size), np.empty(size)
    width = native.call(lib.stage_rows, n, len(families), np.asarray(counts), *cat,
                        np.array([f.lo for f in families], float), np.array([f.hi for f in families], float),
                        ZERO, SAME, BIG, P, Q, S)  # fmt: skip
    if width < 0:
        raise MemoryError("reachability pass: out of memory")
    P, Q, S = (a[: n * width].reshape(n, width) for a in (P, Q, S))
    return Stages(P, Q, S, np.asarray(lb, float), np.minimum(np.asarray(ub, float), BIG))


def stages(families: list[Family], ip: np.ndarray, n: int, lb: np.ndarray, ub: np.ndarray) -> Stages:
    """The half-planes of every interval from the limit families (each finite bound is one)."""
    counts = _uniform(families, ip, n)
    lib = native.library()
    if counts is not None and lib is not None:
        return _stages_native(lib, families, counts, n, lb, ub)
    if counts is not None:
        return _stages_uniform(families, counts, n, lb, ub)
    iv, p, q, s = [], [], [], []
    for f in families:
        rows_i = np.repeat(ip[f.points], 3).reshape(-1, 3)
        for sign, bound in ((1.0, f.hi), (-1.0, f.lo)):
            if np.isfinite(bound):  # sign * (u b_i + w b_i+1 + gamma) <= sign * bound
                iv.append(rows_i.ravel())
                p.append((sign * f.u).ravel())
                q.append((sign * f.w).ravel())
                s.append((sign * (bound - f.gamma)).ravel())
    if not iv:
        z = np.zeros((n, 1))
        return Stages(z, z.copy(), np.full((n, 1), BIG), lb, ub)
    iv, p, q, s = (np.concatenate(x) for x in (iv, p, q, s))
    _normalise(p, q, s)
    # One row per direction and interval, the tightest (cranks that move alike give each row three times).
    key = np.round(np.stack([p, q]) / SAME).astype(np.int64)
    order = np.lexsort((s, key[1], key[0], iv))
    first = np.ones(order.size, bool)
    first[1:] = (np.diff(iv[order]) != 0) | np.any(np.diff(key[:, order], axis=1) != 0, axis=0)
    order = order[first]
    iv = iv[order]
    counts = np.bincount(iv, minlength=n)
    width = int(counts.max())
    col = np.arange(iv.size) - np.concatenate([[0], np.cumsum(counts)[:-1]])[iv]
    P, Q, S = np.zeros((n, width)), np.zeros((n, width)), np.full((n, width), BIG)
    P[iv, col], Q[iv, col], S[iv, col] = p[order], q[order], s[order]
    return Stages(P, Q, S, np.asarray(lb, float), np.minimum(np.asarray(ub, float), BIG))


def _pack(mask: np.ndarray, *arrays: np.ndarray, fill: float) -> tuple[np.ndarray, ...]:
    """The entries of each row where ``mask`` holds, moved to the front (the rest ``fill``)."""
    order = np.argsort(~mask, axis=1, kind="stable")
    k = max(int(mask.sum(axis=1).max()), 1)
    order = order[:, :k]
    keep = np.take_along_axis(mask, order, axis=1)
    return tuple(np.where(keep, np.take_along_axis(a, order, axis=1), fill) for a in arrays) + (keep,)


def projections(st: Stages) -> tuple[np.ndarray, ...]:
    """Per interval, what does not depend on K_i+1: bounds (lpre, hpre) on b_i from its rows
    alone (the projection of the polygon, Fourier-Motzkin over pairs of rows bounding b_i+1 from
    above and below, with the rows in b_i only and the node bounds), and the bounds (jlo, jhi)
    on b_i+1 from the rows in b_i+1 only; ``bad``: intervals whose rows cannot all hold."""
    p, q, s = st.p, st.q, st.s
    with np.errstate(divide="ignore", invalid="ignore"):
        rx, ry = s / p, s / q
    xo, yo = (q == 0) & (p != 0), (p == 0) & (q != 0)
    hpre = np.minimum(st.ub[:-1], np.min(np.where(xo & (p > 0), rx, BIG), axis=1))
    lpre = np.maximum(st.lb[:-1], np.max(np.where(xo & (p < 0), rx, -BIG), axis=1))
    jhi = np.min(np.where(yo & (q > 0), ry, BIG), axis=1)
    jlo = np.max(np.where(yo & (q < 0), ry, -BIG), axis=1)
    bad = np.any((p == 0) & (q == 0) & (s < -EMPTY_TOL * (1 + np.abs(s))), axis=1)
    both = (p != 0) & (q != 0)
    up, down = both & (q > 0), both & (q < 0)
    # The polygon is convex: its projection on b_i is [lpre, hpre] as found so far wherever some b_i+1 meets
    # its rows at both ends. Only the other intervals need the pairs (their cost is the pass's largest part).
    need = ~(_meets(p, q, s, up, down, hpre) & _meets(p, q, s, up, down, lpre))
    if not need.any():
        return lpre, hpre, jlo, jhi, bad
    p, q, s, up, down = p[need], q[need], s[need], up[need], down[need]
    p1, q1, s1, k1 = _pack(up, p, q, s, fill=0.0)
    p2, q2, s2, k2 = _pack(down, p, q, s, fill=0.0)
    # (-q2) * row1 + q1 * row2 eliminates b_i+1: e b_i <= f.
    e = q1[:, :, None] * p2[:, None, :] - q2[:, None, :] * p1[:, :, None]
    f = q1[:, :, None] * s2[:, None, :] - q2[:, None, :] * s1[:, :, None]
    pair = k1[:, :, None] & k2[:, None, :]
    flat = np.abs(e) < ZERO
    with np.errstate(divide="ignore", invalid="ignore"):
        r = f / e
    hpre[need] = np.minimum(hpre[need], np.min(np.where(pair & ~flat & (e > 0), r, BIG), axis=(1, 2)))
    lpre[need] = np.maximum(lpre[need], np.max(np.where(pair & ~flat & (e < 0), r, -BIG), axis=(1, 2)))
    bad[need] |= np.any(pair & flat & (f < -EMPTY_TOL * (1 + np.abs(f))), axis=(1, 2))
    return lpre, hpre, jlo, jhi, bad


def _meets(p: np.ndarray, q: np.ndarray, s: np.ndarray, up: np.ndarray, down: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Per interval, whether some b_i+1 meets its rows in both b_i and b_i+1 (``up``: q > 0, bounds on
    b_i+1 from above; ``down``: from below) at b_i = x."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        y = (s - p * x[:, None]) / q
    return np.max(np.where(down, y, -np.inf), axis=1) <= np.min(np.where(up, y, np.inf), axis=1)


# ---------------------------------------------------------------------- the sweeps
def _reduce(op, first: ca.SX, v: ca.SX) -> ca.SX:
    out = first
    for k in range(v.numel()):
        out = op(out, v[k])
    return out


def kernels(width: int) -> tuple[ca.Function, ca.Function]:
    """The backward and forward sweeps over ``CHUNK`` stages of ``width`` rows, compiled (once per machine).

    backward: (lo, hi) of K_i+1 and a stage's data [lpre, hpre, jlo, jhi, UA, UBl, UBh, LA, LBl,
    LBh] -> (lo, hi) of K_i, with the bound of each row on b_i at b_i+1 = c being A - Bl c_lo - Bh c_hi
    (rows with a positive coefficient of b_i bound it from above: U; the others from below: L).
    forward: b_i and [hi of K_i+1, FA, FB] -> b_i+1 = min(hi, min(FA - FB b_i)).
    """
    return _kernels(width, compiled.enabled())


@functools.lru_cache(maxsize=4)
def _kernels(width: int, jit: bool) -> tuple[ca.Function, ca.Function]:
    # keyed by whether compiling is on (CAPAMAN_OPT_JIT): the compiled sweeps are not the VM's bit for bit
    w = width
    k = ca.SX.sym("K", 2)
    d = ca.SX.sym("d", 4 + 6 * w)
    lpre, hpre, jlo, jhi = d[0], d[1], d[2], d[3]
    ua, ubl, ubh, la, lbl, lbh = (d[4 + j * w : 4 + (j + 1) * w] for j in range(6))
    clo, chi = ca.fmax(k[0], jlo), ca.fmin(k[1], jhi)
    hi = _reduce(ca.fmin, hpre, ua - ubl * clo - ubh * chi)
    lo = _reduce(ca.fmax, lpre, la - lbl * clo - lbh * chi)
    back = ca.Function("reach_backward", [k, d], [ca.vertcat(lo, hi)])
    x = ca.SX.sym("b")
    e = ca.SX.sym("e", 1 + 2 * w)
    nxt = _reduce(ca.fmin, e[0], e[1 : 1 + w] - e[1 + w :] * x)
    fwd = ca.Function("reach_forward", [x, e], [nxt])
    return compiled.compile_function(back.mapaccum(CHUNK)), compiled.compile_function(fwd.mapaccum(CHUNK))


class _Buffers(threading.local):
    """Per thread, a Function's evaluation buffer bound once to arrays of its input and output shapes:
    a sweep calls its Function tens of times per solve, and making the buffer is most of a call."""

    def __init__(self) -> None:
        self.by_fun: dict[tuple[int, int], tuple] = {}

    def get(self, fun: ca.Function, chunk: int) -> tuple:
        got = self.by_fun.get((id(fun), chunk))
        if got is None or got[0] is not fun:
            state = np.zeros(fun.size1_in(0))
            data = np.zeros((chunk, fun.size1_in(1)))
            out = np.zeros((chunk, fun.size1_out(0)))
            buf, trigger = fun.buffer()
            buf.set_arg(0, memoryview(state))
            buf.set_arg(1, memoryview(data))
            buf.set_res(0, memoryview(out))
            got = (fun, buf, trigger, state, data, out)
            self.by_fun[(id(fun), chunk)] = got
        return got


_BUFFERS = _Buffers()


def sweep(fun: ca.Function, state: np.ndarray, data: np.ndarray, chunk: int = CHUNK) -> np.ndarray:
    """Run a sweep (``fun``: ``mapaccum`` over ``chunk`` stages) over the rows of ``data`` in order
    (zero rows pad the last chunk; their results are dropped)."""
    n = len(data)
    _, _, trigger, st, buf_in, buf_out = _BUFFERS.get(fun, chunk)
    out = np.empty((n, len(state)))
    st[:] = state
    for j in range(0, n, chunk):
        k = min(chunk, n - j)
        buf_in[:k] = data[j : j + k]
        if k < chunk:
            buf_in[k:] = 0.0
        trigger()
        out[j : j + k] = buf_out[:k]
        st[:] = buf_out[k - 1]
    return out


def width_for(n: int) -> int:
    return max(40, 8 * -(-n // 8))  # one library for every problem up to 40 rows per interval


@dataclass
class Reach:
    """What the pass found.

    Attributes
    ----------
    b : (N+1,) b at the nodes (1/s^2) of the least-time timing, None when there is none.
    lo, hi : (N+1,) the controllable sets K_i.
    empty : the node where the controllable set (or an interval's rows) is empty, or None.
    residual : the largest row excess of the solution, relative (rounding: ~1e-15).
    """

    b: np.ndarray | None
    lo: np.ndarray
    hi: np.ndarray
    empty: int | None
    residual: float = 0.0


def _backward(st: Stages, pre: tuple, back: ca.Function, w: int) -> tuple[np.ndarray, np.ndarray]:
    lpre, hpre, jlo, jhi, _ = pre
    n, width = st.p.shape
    p, q, s = st.p, st.q, st.s
    both = (p != 0) & (q != 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        a, c = np.where(both, s / p, 0.0), np.where(both, q / p, 0.0)
    data = np.zeros((n, 4 + 6 * w))
    data[:, 0], data[:, 1], data[:, 2], data[:, 3] = lpre, hpre, jlo, jhi
    for j, (side, fill) in enumerate(((p > 0, BIG), (p < 0, -BIG))):
        m = both & side
        base = 4 + 3 * j * w
        data[:, base : base + width] = np.where(m, a, fill)
        data[:, base + width : base + w] = fill
        data[:, base + w : base + w + width] = np.where(m & (q > 0), c, 0.0)
        data[:, base + 2 * w : base + 2 * w + width] = np.where(m & (q < 0), c, 0.0)
    k = sweep(back, np.array([st.lb[-1], st.ub[-1]]), data[::-1])[::-1]
    lo = np.concatenate([k[:, 0], [st.lb[-1]]])
    hi = np.concatenate([k[:, 1], [st.ub[-1]]])
    return lo, hi


def _forward(st: Stages, hi: np.ndarray, fwd: ca.Function, w: int, b0: float) -> np.ndarray:
    n, width = st.p.shape
    p, q, s = st.p, st.q, st.s
    up = q > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        fa, fb = np.where(up, s / q, BIG), np.where(up, p / q, 0.0)
    data = np.zeros((n, 1 + 2 * w))
    data[:, 0] = hi[1:]
    data[:, 1 : 1 + w] = BIG
    data[:, 1 : 1 + width], data[:, 1 + w : 1 + w + width] = fa, fb
    return np.concatenate([[b0], sweep(fwd, np.array([b0]), data)[:, 0]])


def reach(st: Stages) -> Reach:
    """The least-time b on the grid: backward pass of controllable sets, forward greedy pass (compiled,
    ``native.reach_pass``, when it is; else the projections in NumPy and the sweeps as CasADi Functions)."""
    lib = native.library()
    if lib is not None:
        return _reach_native(lib, st)
    n, width = st.p.shape
    w = width_for(width)
    back, fwd = kernels(w)
    pre = projections(st)
    lpre, hpre, jlo, jhi, bad = pre
    lo, hi = _backward(st, pre, back, w)
    tol = EMPTY_TOL * (1 + np.abs(hi))
    band_empty = np.maximum(lo[1:], jlo) > np.minimum(hi[1:], jhi) + tol[1:]
    empty = np.flatnonzero((lo > hi + tol) | np.append(bad | band_empty, False))
    if empty.size:
        return Reach(None, lo, hi, int(empty[-1]))  # the last one: the sets before it follow from it
    b = _forward(st, hi, fwd, w, float(hi[0]))
    b = np.clip(b, st.lb, st.ub)
    res = st.p * b[:-1, None] + st.q * b[1:, None] - st.s
    scale = np.abs(st.s) + np.abs(st.p * b[:-1, None]) + np.abs(st.q * b[1:, None]) + 1e-300
    real = st.s < BIG / 2
    resid = float(np.max(np.where(real, res / scale, 0.0), initial=0.0))
    return Reach(b, lo, hi, None, resid)


def _reach_native(lib, st: Stages) -> Reach:
    n, w = st.p.shape
    lo, hi, b, resid = np.empty(n + 1), np.empty(n + 1), np.empty(n + 1), np.zeros(1)
    empty = native.call(lib.reach_pass, n, w, st.p, st.q, st.s, st.lb, st.ub, ZERO, EMPTY_TOL, BIG, lo, hi, b, resid)
    if empty == -2:
        raise MemoryError("reachability pass: out of memory")
    if empty >= 0:
        return Reach(None, lo, hi, empty)
    return Reach(b, lo, hi, None, float(resid[0]))
