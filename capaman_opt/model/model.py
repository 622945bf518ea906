"""The CaPaMan model: CasADi Functions built once per parameter set, evaluated on trajectories.

``Model(robot, payload, load)`` builds, once:

- ``dk``: alpha -> pose, s, H, R, margin (direct kinematics, MODEL.md section 5);
- ``id``: (alpha, alpha_dot, alpha_ddot) -> everything of the inverse dynamics
  (MODEL.md section 7) and the motion kinematics;
- ``ik_zpp``: closed-form IK from (z, phi, psi);
- ``inverse``: Newton on the DK for any 3 of the 6 pose coordinates, warm-started along
  a sequence (``_ik_newton``: one sample's solve as a CasADi graph, compiled to C with the
  model, mapped with ``mapaccum``).

Mapped versions for N samples are cached by N, so a trajectory of any length is
evaluated in one call, never sample by sample in Python.
"""

from __future__ import annotations

import hashlib
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from capaman_opt.caching import LRU
from capaman_opt.errors import InputError
from capaman_opt.model import compiled as compiled_mod
from capaman_opt.model.dynamics import condition_numbers, inverse_dynamics
from capaman_opt.model.kinematics import (
    POSE_NAMES,
    direct_kinematics,
    ik_height_margin,
    ik_orientation_height,
    rotation,
)
from capaman_opt.model.params import Load, Payload, Robot
from capaman_opt.motion import Trajectory

_ID_OUT = (
    "tau", "tau_P", "tau_M", "F", "pose", "pose_dot", "pose_ddot", "omega", "omega_dot",
    "s", "s_dot", "H", "H_ddot", "R", "margin", "A", "C",
)  # fmt: skip


@dataclass
class Evaluation:
    """A trajectory with everything the model says about it. Arrays are (N, ...), SI.

    Attributes
    ----------
    traj : the trajectory evaluated.
    pose, pose_dot, pose_ddot : (N, 6) x, y, z (m), theta, phi, psi (rad) and rates.
    omega, omega_dot : (N, 3) platform angular velocity / acceleration, base frame.
    s, s_dot : (N, 3) prismatic strokes (m), rates (m/s).
    tau, tau_P, tau_M : (N, 3) crank torques (N m).
    F : (N, 6) rod forces F_1y, F_1z, F_2y, F_2z, F_3y, F_3z on the platform (N).
    H : (N, 3, 3) joint points H_k (base frame, m); ``H[:, :, k]`` is leg k.
    R : (N, 3, 3) platform rotation matrices.
    margin : (N, 2) DK validity margins (> 0 where the pose is real).
    cond : (N,) condition number of the 6x6 Newton-Euler system.
    """

    traj: Trajectory
    pose: np.ndarray
    pose_dot: np.ndarray
    pose_ddot: np.ndarray
    omega: np.ndarray
    omega_dot: np.ndarray
    s: np.ndarray
    s_dot: np.ndarray
    tau: np.ndarray
    tau_P: np.ndarray
    tau_M: np.ndarray
    F: np.ndarray
    H: np.ndarray
    H_ddot: np.ndarray
    R: np.ndarray
    margin: np.ndarray
    cond: np.ndarray
    extra: dict = field(default_factory=dict)

    @property
    def t(self) -> np.ndarray:
        """(N,) sample times (s)."""
        return self.traj.t

    @property
    def cone(self) -> np.ndarray:
        """(N,) angle between the rods (Z) and the platform normal (rad)."""
        return cone_angle(self.R)


def cone_angle(R: np.ndarray) -> np.ndarray:
    """(N,) spherical-joint cone angle of (N, 3, 3) platform orientations: the angle between
    the rods (base Z) and the platform normal (rad)."""
    return np.arccos(np.clip(R[:, 2, 2], -1.0, 1.0))


def pose_rotation(pose: np.ndarray) -> np.ndarray:
    """(3, 3) the platform rotation R = Rz(theta) Ry(phi) Rx(psi) of a pose (x, y, z, theta, phi, psi)."""
    th, ph, ps = (float(a) for a in np.asarray(pose, float)[3:6])
    return np.array(rotation(th, ph, ps), float)


def rotation_angle(R: np.ndarray, R0: np.ndarray) -> np.ndarray:
    """(N,) angle (rad, 0..pi) of the rotation from ``R0`` (3, 3) to each of ``R`` (N, 3, 3): that of
    R0^T R, as atan2 of its sine (half the norm of the skew part) and cosine ((trace - 1) / 2),
    exact for small angles too (arccos of the trace alone loses half the digits there)."""
    m = np.einsum("ji,njk->nik", np.asarray(R0, float), np.asarray(R, float))
    skew = np.stack([m[:, 2, 1] - m[:, 1, 2], m[:, 0, 2] - m[:, 2, 0], m[:, 1, 0] - m[:, 0, 1]], axis=1)
    return np.arctan2(0.5 * np.linalg.norm(skew, axis=1), 0.5 * (np.trace(m, axis1=1, axis2=2) - 1.0))


@dataclass(frozen=True)
class IKResult:
    """Inverse kinematics of a sequence of targets.

    Attributes
    ----------
    alpha : (N, 3) crank angles (rad).
    residual : (N,) max abs error of the targeted pose coordinates (m or rad).
    cond : (N,) condition number of the 3x3 Jacobian of the targeted coordinates.
    converged : (N,) bool, residual below the tolerance.
    """

    alpha: np.ndarray
    residual: np.ndarray
    cond: np.ndarray
    converged: np.ndarray


MAP_CACHE_SIZE = 32  # mapped Functions kept per Model
COND_CACHE_SIZE = 4  # force-system condition arrays kept (see Model.condition_numbers)
_THREAD_MIN = 20_000  # samples from which one map splits its batch over threads (below, thread start-up costs more)
_THREADS = max(1, min(os.cpu_count() or 1, 8))


class Model:
    """CasADi Functions of the CaPaMan model for one parameter set, built once.

    Parameters
    ----------
    robot : geometry and masses (default: the prototype preset).
    payload : optional specimen on the platform.
    load : optional constant external wrench.
    compiled : evaluate numerically with the Functions compiled to C (``model.compiled``:
        built once per machine, cached on disk); None (default) compiles unless
        ``CAPAMAN_OPT_JIT=0`` or no C compiler is found; False uses CasADi's VM.

    The SX Functions (``dk``, ``id``, ``tau_fun``, ``ik_zpp``) are for symbolic work (AD,
    NLPs); ``mapped`` (and every batch method) evaluates their compiled twins.
    """

    def __init__(
        self,
        robot: Robot | None = None,
        payload: Payload | None = None,
        load: Load | None = None,
        compiled: bool | None = None,
    ) -> None:
        self.robot = robot or Robot()
        self.compiled = compiled_mod.enabled() if compiled is None else bool(compiled and compiled_mod.enabled())
        self.payload = payload
        self.load = load
        alpha = ca.SX.sym("alpha", 3)
        ad = ca.SX.sym("alpha_dot", 3)
        add = ca.SX.sym("alpha_ddot", 3)
        dk = direct_kinematics(self.robot, alpha)
        dk_names = ("pose", "s", "H", "R", "margin")
        self.dk = ca.Function("dk", [alpha], [ca.vec(dk[n]) for n in dk_names], ["alpha"], list(dk_names))
        idy = inverse_dynamics(self.robot, alpha, ad, add, payload, load)
        self.id = ca.Function(
            "inverse_dynamics",
            [alpha, ad, add],
            [ca.vec(idy[n]) for n in _ID_OUT],
            ["alpha", "alpha_dot", "alpha_ddot"],
            list(_ID_OUT),
        )
        self.tau_fun = ca.Function("tau", [alpha, ad, add], [idy["tau"]], ["alpha", "alpha_dot", "alpha_ddot"], ["tau"])
        zpp = ca.SX.sym("zpp", 3)
        branch = ca.SX.sym("branch", 3)
        self.ik_zpp = ca.Function(
            "ik_zpp",
            [zpp, branch],
            [ik_orientation_height(self.robot, zpp, branch), ik_height_margin(self.robot, zpp)],
            ["zpp", "branch"],
            ["alpha", "margin"],
        )
        self._ik_cache: dict[tuple[int, ...], ca.Function] = {}
        # Mapped Functions per (name, sample count): bounded, since every record length is a new count.
        self._map_cache = LRU(MAP_CACHE_SIZE)
        self._numeric: dict[str, ca.Function] = {}
        self._defined: dict[str, ca.Function] = {}
        # Condition numbers by force system: a time-scale search evaluates the same poses again and again.
        self._cond_cache = LRU(COND_CACHE_SIZE)

    # ------------------------------------------------------------------ mapping
    def numeric(self, name: str) -> ca.Function:
        """The Function ``name`` for numeric evaluation: compiled to C when ``compiled``, else the SX one."""
        if name not in self._numeric:
            fun = self._defined[name] if name in self._defined else getattr(self, name)
            self._numeric[name] = compiled_mod.compile_function(fun, merge=True) if self.compiled else fun
        return self._numeric[name]

    def define(self, name: str, build: Callable[[], ca.Function]) -> ca.Function:
        """Add a Function of this robot (``build()``, called once per model) that ``run(name, ...)`` then
        evaluates as the model's own: compiled when ``compiled``, mapped, cached, long batches chunked.
        Returns the (symbolic) Function."""
        if name not in self._defined:
            self._defined[name] = build()
        return self._defined[name]

    def mapped(self, name: str, n: int) -> ca.Function:
        """The Function ``name`` mapped over n samples, for numeric evaluation (cached).

        Long batches run on every core (CasADi's thread map): the samples are independent.
        (``run`` evaluates batches longer than ``compiled.EVAL_CHUNK`` through one map of that
        size, chunk by chunk, on a thread pool.)
        """
        fun = self.numeric(name)
        mode = ("thread", _THREADS) if n >= _THREAD_MIN and _THREADS > 1 else ("serial",)
        return self._map_cache.get((name, n), lambda: fun.map(n, *mode))

    def run(self, name: str, *inputs: np.ndarray) -> list[np.ndarray]:
        """Evaluate the Function ``name`` on N samples, sample-major arrays in and out.

        Parameters
        ----------
        name : "dk", "id", "tau_fun" or "ik_zpp".
        *inputs : (N, k_i) arrays, one per input of the Function.

        Returns
        -------
        (N, m_j) arrays, one per output. The arrays are handed to the (compiled, mapped)
        Function as buffers: no conversion through CasADi matrices, which would cost more
        than the evaluation itself.
        """
        n = np.shape(inputs[0])[0]
        if n <= compiled_mod.EVAL_CHUNK or any(np.ndim(x) != 2 for x in inputs):
            return compiled_mod.buffer_call(self.mapped(name, n), list(inputs), n)
        # long batches: one map of a fixed size, chunk by chunk (a map per length costs more than the evaluation)
        # (on every core: the pool's threads outlive the call, so two chunks already gain ~2x on two cores)
        chunk = compiled_mod.EVAL_CHUNK
        return compiled_mod.chunked_call(self.mapped(name, chunk), chunk, list(inputs), n, threads=_THREADS)

    def cache_info(self) -> dict[str, int]:
        """How many mapped Functions (and their bound) and IK Functions this model holds."""
        return {"mapped": len(self._map_cache), "mapped_max": self._map_cache.maxsize, "ik": len(self._ik_cache)}

    # ------------------------------------------------------------------ kinematics
    def direct(self, alpha: np.ndarray) -> dict[str, np.ndarray]:
        """Direct kinematics of N crank-angle triples.

        Parameters
        ----------
        alpha : (N, 3) or (3,) crank angles (rad).

        Returns
        -------
        dict of arrays: ``pose`` (N, 6), ``s`` (N, 3), ``H`` (N, 3, 3) with
        ``H[:, :, k]`` the point of leg k, ``R`` (N, 3, 3), ``margin`` (N, 2).
        """
        a = _as_samples(alpha, "alpha")
        pose, s, H, R, margin = self.run("dk", a)
        return {"pose": pose, "s": s, "H": _mats(H), "R": _mats(R), "margin": margin}

    def require_reachable(self, alpha: np.ndarray, labels: Sequence[str], table: str = "[motion]") -> None:
        """Refuse crank angles where the direct kinematics has no real pose.

        Parameters
        ----------
        alpha : (N, 3) crank angles (rad).
        labels : N words naming each sample in messages ("waypoint 2", "t = 0.25 s").
        table : the problem-file table the angles come from.

        Raises InputError naming the first such sample, its angles and its margin.
        """
        a = _as_samples(alpha, "alpha")
        with np.errstate(invalid="ignore"):
            margin = np.min(self.direct(a)["margin"], axis=1)  # NaN where a bound cannot be evaluated
        bad = np.flatnonzero(~(margin > 0))
        if bad.size:
            i = int(bad[0])
            raise InputError(
                f"{table} {labels[i]}: crank angles {np.degrees(a[i]).round(4).tolist()} deg are not reachable: "
                f"the direct kinematics has no real pose there (validity margin {margin[i]:.3g}, expected > 0)"
            )

    def inverse_orientation_height(self, zpp: np.ndarray, branch: str | np.ndarray = "low") -> np.ndarray:
        """Closed-form IK from (z, phi, psi) (MODEL.md section 6).

        Parameters
        ----------
        zpp : (N, 3) or (3,) z (m), phi, psi (rad).
        branch : "low" (alpha <= 90 deg), "high" (alpha >= 90 deg), or an
            (N, 3) array of previous crank angles to pick the nearest branch per leg.

        Returns
        -------
        (N, 3) crank angles (rad). Raises InputError naming the sample and leg
        where the height cannot be reached.
        """
        q = _as_samples(zpp, "zpp")
        n = q.shape[0]
        if isinstance(branch, str):
            if branch not in ("low", "high"):
                raise InputError(f"branch: expected 'low', 'high' or previous angles, got {branch!r}")
            sign = np.full((n, 3), 1.0 if branch == "low" else -1.0)
        else:
            prev = _as_samples(branch, "branch")
            sign = np.where(prev <= math.pi / 2, 1.0, -1.0)
        alpha, margin = self.run("ik_zpp", q, sign)
        bad = np.argwhere(~(margin >= 0))
        if bad.size:
            i, k = bad[0]
            raise InputError(
                f"sample {i}: leg {k + 1} cannot reach height z={q[i, 0]:.6g} m with "
                f"phi={q[i, 1]:.6g}, psi={q[i, 2]:.6g} rad (|sin alpha| would be "
                f"{1 - margin[i, k]:.6g} > 1)"
            )
        return alpha

    def _ik_function(self, coords: tuple[int, ...]) -> ca.Function:
        """The one-sample translation/pose IK of ``coords`` for numeric use (compiled when ``compiled``).

        ``(prev, seed, use_seed, target) -> (alpha, F, J)``: Newton on the closed-form DK from
        ``seed`` when ``use_seed`` else from ``prev`` (the previous sample's solution, so that a
        ``mapaccum`` warm-starts along a sequence), then the residual F = pose[coords] - target
        and the 3x3 Jacobian J (column-major) at the solution.
        """
        if coords not in self._ik_cache:
            fun = _ik_newton(self.robot, coords)
            self._ik_cache[coords] = compiled_mod.compile_function(fun) if self.compiled else fun
        return self._ik_cache[coords]

    def inverse(
        self,
        target: np.ndarray,
        coords: Sequence[str] = ("x", "y", "z"),
        alpha0: np.ndarray | None = None,
        tol: float = 1e-10,
        starts: np.ndarray | None = None,
    ) -> IKResult:
        """IK from any 3 of the 6 pose coordinates, by Newton on the closed-form DK.

        The solve is warm-started along the sequence: sample i starts from the
        solution of sample i - 1 (one ``mapaccum`` call for the whole sequence, of a
        Newton solve compiled to C with the model, see :func:`_ik_newton`).

        Parameters
        ----------
        target : (N, 3) or (3,) target values of ``coords`` (m, rad).
        coords : three names among x, y, z, theta, phi, psi.
        alpha0 : (3,) starting guess for the first sample (default 62 deg each:
            below the alpha = 90 deg singularity, MODEL.md section 6); with ``starts``,
            (len(starts), 3), one guess per sequence.
        tol : residual that counts as converged.
        starts : indices of the samples that start a new warm-started sequence (from
            their ``alpha0`` row) instead of continuing from the previous sample; default
            ``[0]``. Many independent sequences (e.g. rays from several home poses) are
            then solved in one call.

        Returns
        -------
        IKResult with per-sample residual and Jacobian conditioning.
        """
        idx = []
        for c in coords:
            if c not in POSE_NAMES:
                raise InputError(f"coords: {c!r} is not a pose coordinate; expected one of {POSE_NAMES}")
            idx.append(POSE_NAMES.index(c))
        if len(set(idx)) != 3:
            raise InputError(f"coords: expected three distinct pose coordinates, got {tuple(coords)}")
        tgt = _as_samples(target, "target")
        n = tgt.shape[0]
        first = np.array([0]) if starts is None else np.asarray(starts, int).reshape(-1)
        if first.size == 0 or first[0] != 0:
            raise InputError("starts: expected the indices of the sequences' first samples, beginning with 0")
        a0 = np.full(3, math.radians(62.0)) if alpha0 is None else np.asarray(alpha0, float)
        seed = np.zeros((n, 3))
        seed[first] = np.broadcast_to(a0, (first.size, 3))
        use = np.zeros((n, 1))
        use[first] = 1.0
        fun = self._ik_function(tuple(idx))
        size = min(n, compiled_mod.EVAL_CHUNK)  # long sequences: chunk by chunk, each from the last state
        acc = self._map_cache.get(("ik_acc", tuple(idx), size), lambda: fun.mapaccum(size))
        alpha, f, jac = compiled_mod.chunked_call(acc, size, [seed[0], seed, use, tgt], n, accumulate=True)
        with np.errstate(invalid="ignore"):
            residual = np.max(np.abs(f), axis=1)
        residual = np.where(np.isfinite(residual), residual, np.inf)
        return IKResult(alpha, residual, condition_3x3(jac), residual <= tol)

    # ------------------------------------------------------------------ dynamics
    def evaluate(self, traj: Trajectory) -> Evaluation:
        """Kinematics and the paper's inverse dynamics on every sample of a trajectory.

        Parameters
        ----------
        traj : the crank motion.

        Returns
        -------
        Evaluation (arrays N x ..., SI). Raises InputError naming the first sample
        time where the motion leaves the DK's validity region.
        """
        out = self.run("id", traj.alpha, traj.alpha_dot, traj.alpha_ddot)
        d = dict(zip(_ID_OUT, out, strict=True))
        margin = d["margin"]
        bad = np.flatnonzero(~(np.min(margin, axis=1) > 0))
        if bad.size:
            i = bad[0]
            raise InputError(
                f"t = {traj.t[i]:.6g} s: crank angles "
                f"{np.degrees(traj.alpha[i]).round(4).tolist()} deg leave the direct "
                f"kinematics' validity region (margins {margin[i].round(6).tolist()}, "
                "expected > 0)"
            )
        return Evaluation(
            traj=traj,
            pose=d["pose"],
            pose_dot=d["pose_dot"],
            pose_ddot=d["pose_ddot"],
            omega=d["omega"],
            omega_dot=d["omega_dot"],
            s=d["s"],
            s_dot=d["s_dot"],
            tau=d["tau"],
            tau_P=d["tau_P"],
            tau_M=d["tau_M"],
            F=d["F"],
            H=_mats(d["H"]),
            H_ddot=_mats(d["H_ddot"]),
            R=_mats(d["R"]),
            margin=margin,
            cond=self.condition_numbers(d["A"]),
            extra={"C": d["C"]},
        )

    def condition_numbers(self, a_flat: np.ndarray) -> np.ndarray:
        """2-norm condition numbers of the 6x6 force systems ``a_flat`` (N, 36), remembered by their content.

        The matrices depend on the pose only, so the steps of a time-scale search (the same
        crank angles at other rates) ask for the same ones: the condition numbers (a third of an
        evaluation's cost) are then looked up by a hash of the matrices' bytes. A fresh copy is returned.
        """
        a = np.ascontiguousarray(a_flat, dtype=float)
        key = (a.shape, hashlib.blake2b(a.data, digest_size=16).digest())
        return self._cond_cache.get(key, lambda: condition_numbers(a)).copy()

    def torques(self, alpha: np.ndarray, alpha_dot: np.ndarray, alpha_ddot: np.ndarray) -> np.ndarray:
        """Crank torques (N, 3) in N m for (N, 3) angles, rates, accelerations (SI)."""
        a = _as_samples(alpha, "alpha")
        return self.run("tau_fun", a, _as_samples(alpha_dot, "alpha_dot"), _as_samples(alpha_ddot, "alpha_ddot"))[0]


def _as_samples(x: np.ndarray, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.ndim == 1:
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != 3:
        raise InputError(f"{name}: expected shape (N, 3), got {np.shape(x)}")
    if a.shape[0] == 0:
        raise InputError(f"{name}: expected at least one sample")
    return a


def _mats(a: np.ndarray) -> np.ndarray:
    """(N, 9) 3x3 matrices flattened column-major (CasADi's order) -> (N, 3, 3)."""
    return np.ascontiguousarray(a.reshape(-1, 3, 3).transpose(0, 2, 1))


# ---------------------------------------------------------------------- inverse kinematics
IK_ABSTOL = 1e-12  # Newton stops when |F|_inf <= this ...
IK_ABSTOL_STEP = 1e-12  # ... or when the step |dx|_inf <= this (then the step is not taken)
IK_MAX_ITER = 50
# Newton's iterations in blocks, each skipped as a whole once converged (a Switch): a sample that
# converges in 3-4 iterations costs those and a few skipped blocks, not 50 Switch calls.
IK_BLOCKS = (1, 1, 1, 1, 2, 4, 8, 16, 16)


def _norm_inf(v: ca.SX) -> ca.SX:
    """max_i |v_i| from 0 with fmax, which skips NaN (as CasADi's own Newton does)."""
    r = ca.SX(0)
    for i in range(v.shape[0]):
        r = ca.fmax(r, ca.fabs(v[i]))
    return r


def _ik_newton(robot: Robot, coords: tuple[int, ...]) -> ca.Function:
    """One sample's IK of ``coords``: CasADi's ``rootfinder("newton")`` iteration, as a graph C can hold.

    CasADi's Newton rootfinder cannot be generated as C, so its loop is written out:
    ``IK_MAX_ITER`` iterations in blocks (``IK_BLOCKS``), each block a ``Switch`` that is
    skipped once converged; the stopping tests are Newton's own (residual, then step,
    both infinity norms, the step not taken when it stops). The iteration that stops
    evaluated F and J at the final angles, so they are carried out with them (evaluated
    again only after the last iteration, when none stopped). Inputs ``(prev, seed,
    use_seed, target)``, outputs ``(alpha, F, J)`` (see ``Model._ik_function``).
    """
    x, tgt = ca.SX.sym("alpha", 3), ca.SX.sym("target", 3)
    pose = direct_kinematics(robot, x)["pose"]
    sel = ca.vertcat(*[pose[i] for i in coords])
    res, jac = sel - tgt, ca.vec(ca.jacobian(sel, x))
    dx = ca.solve(ca.reshape(jac, 3, 3), res)
    stop = ca.logic_or(_norm_inf(res) <= IK_ABSTOL, _norm_inf(dx) <= IK_ABSTOL_STEP)
    it = ca.Function("ik_iter", [x, tgt], [ca.if_else(stop, x, x - dx), stop, res, jac])
    s = ca.SX.sym("state", 16)  # alpha (3), done (1), F (3), J (9)
    idle = ca.Function("ik_idle", [s, tgt], [s])
    switches = {}
    for k in sorted(set(IK_BLOCKS)):
        st = s
        for _ in range(k):
            xn, stp, f, j = it(st[0:3], tgt)
            st = ca.if_else(st[3], st, ca.vertcat(xn, stp, f, j))
        block = ca.Function(f"ik_block{k}", [s, tgt], [st])
        switches[k] = ca.Function.conditional(f"ik_switch{k}", [block], idle)  # case 0: not done yet
    prev, seed, use, t = ca.MX.sym("prev", 3), ca.MX.sym("seed", 3), ca.MX.sym("use_seed"), ca.MX.sym("target", 3)
    state = ca.vertcat(ca.if_else(use, seed, prev), ca.MX.zeros(13))
    for k in IK_BLOCKS:
        state = switches[k](state[3], state, t)
    # no iteration stopped (IK_MAX_ITER reached): F and J were evaluated before the last step
    fj = ca.Function("ik_fj", [s, tgt], [ca.vertcat(s[0:4], ca.substitute(ca.vertcat(res, jac), x, s[0:3]))])
    final = ca.Function.conditional("ik_final", [fj], idle)(state[3], state, t)
    return ca.Function("ik_" + "".join(str(i) for i in coords), [prev, seed, use, t], [final[0:3], final[4:7],
                       final[7:16]], ["prev", "seed", "use_seed", "target"], ["alpha", "F", "J"])  # fmt: skip


def condition_3x3(jac: np.ndarray) -> np.ndarray:
    """2-norm condition numbers of N 3x3 matrices, in closed form (no per-matrix LAPACK call).

    Parameters
    ----------
    jac : (N, 9) matrices, flattened in either order (the singular values of J and J^T agree).

    Returns
    -------
    (N,) sigma_max / sigma_min; inf where the matrix is singular or not finite.

    The two largest eigenvalues of A = J^T J come from the trigonometric formula for a
    symmetric 3x3 matrix (accurate relative to the largest); the smallest singular value
    from |det J| / (sigma_1 sigma_2), which keeps its accuracy when it is small (relative
    error ~ eps * cond, where the eigenvalue formula alone loses eps * cond^2).
    """
    m = np.asarray(jac, float).reshape(-1, 3, 3)
    a = np.einsum("nki,nkj->nij", m, m)
    q = np.trace(a, axis1=1, axis2=2) / 3.0
    p1 = a[:, 0, 1] ** 2 + a[:, 0, 2] ** 2 + a[:, 1, 2] ** 2
    p2 = (a[:, 0, 0] - q) ** 2 + (a[:, 1, 1] - q) ** 2 + (a[:, 2, 2] - q) ** 2 + 2.0 * p1
    p = np.sqrt(p2 / 6.0)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        b = (a - q[:, None, None] * np.eye(3)) / np.where(p > 0, p, 1.0)[:, None, None]
        r = np.clip(_det3(b) / 2.0, -1.0, 1.0)
        phi = np.arccos(r) / 3.0
        e1 = q + 2.0 * p * np.cos(phi)
        e3 = q + 2.0 * p * np.cos(phi + 2.0 * math.pi / 3.0)
        e2 = np.maximum(3.0 * q - e1 - e3, 0.0)
        det = np.abs(_det3(m))
        cond = e1 * np.sqrt(e2) / det  # = s1^2 s2 / (s1 s2 s3) = s1 / s3
    ok = np.isfinite(cond) & (det > 0)
    return np.where(ok, cond, np.inf)


def _det3(m: np.ndarray) -> np.ndarray:
    """Determinants of (N, 3, 3) matrices by cofactors (vectorised; LAPACK per matrix is slower)."""
    return (
        m[:, 0, 0] * (m[:, 1, 1] * m[:, 2, 2] - m[:, 1, 2] * m[:, 2, 1])
        - m[:, 0, 1] * (m[:, 1, 0] * m[:, 2, 2] - m[:, 1, 2] * m[:, 2, 0])
        + m[:, 0, 2] * (m[:, 1, 0] * m[:, 2, 1] - m[:, 1, 1] * m[:, 2, 0])
    )
