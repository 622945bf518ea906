"""Earthquake benchmarks for ``capaman-opt bench``: each figure beside its anchor from the same run.

Nothing is asserted (machines are shared and noisy): each line gives the figure, the
anchor measured in the same run (the CasADi VM path, the previous algorithm, a cold
cache) or the issue's target, and the ratio. The records are the package's own (El Centro
1940, 100 Hz), so the benchmark runs from a plain install:

- **IK over a record**: the compiled Newton (``Model.inverse``) against the same solve on
  CasADi's virtual machine;
- **home-pose choice**: the batched, cached search against the one-ray-at-a-time search it
  replaced (same rays, same answer), cold and warm (target 0.1 s);
- **a time-scale search step**: with the record's IK reused against solving it again;
- **quake check end to end** (a fresh ``capaman-opt`` process, both scale searches): the
  41 s record at its own rate (target 2 s) and a 90 s record at 0.005 s (180 and 270
  components back to back, resampled to 200 Hz; targets 5 s, 500 MB), in a disk cache of
  the bench's own (the user's compiled libraries linked in): the first check of a record
  (its processed record removed before each run; the home's rooms from the runs before, as
  on a machine that has checked a record before; and, for the 41 s record, without them
  too) and again (its processed record read from the cache), against the same command on
  the VM path (``CAPAMAN_OPT_JIT=0``);
- **quake fit end to end**: the shipped 10 s window (target 5 s) with the compiled problems in
  the cache against no disk cache (``CAPAMAN_OPT_CACHE=off``: everything compiled first);
  with ``quick`` off, the whole 90 s record (target 2 min).
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from importlib import resources
from pathlib import Path

import numpy as np

from capaman_opt.model.model import Model

LENGTH_SCALE = 0.25  # the horizontal problem's scale (time scale 0.5)


def _record_path(component: str = "180") -> Path:
    return Path(str(resources.files("capaman_opt") / "data" / "records" / f"RSN6_IMPVALL.I_I-ELC{component}.AT2"))


def _problem_path(name: str) -> Path:
    """A shipped problem file (the repository's ``problems/``), or None-like missing path."""
    return Path(__file__).resolve().parents[2] / "problems" / f"{name}.toml"


def _timed(f: Callable[[], object], repeat: int = 1) -> tuple[object, float]:
    best, out = math.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = f()
        best = min(best, time.perf_counter() - t0)
    return out, best


def _cli(args: list[str], env: dict | None = None, repeat: int = 1,
         forget: Sequence[Path] = ()) -> tuple[float, float, int]:  # fmt: skip
    """Best wall time (s) and peak RSS (MB) of ``capaman-opt ARGS`` in a fresh process, and its exit code;
    the cache folders ``forget`` are removed before each run."""
    best, rss, code = math.inf, 0.0, 0
    for _ in range(repeat):
        for folder in forget:
            shutil.rmtree(folder, ignore_errors=True)
        t0 = time.perf_counter()
        # Through a small launcher: a child forked from this (large) benchmark process would count
        # this process's pages as its own peak memory before its exec.
        proc = subprocess.run(
            [sys.executable, "-c", _LAUNCHER, sys.executable, "-m", "capaman_opt.cli", *args],
            env={**os.environ, **(env or {})}, capture_output=True, text=True, check=False,
        )  # fmt: skip
        best = min(best, time.perf_counter() - t0)
        code, peak_kb = (int(x) for x in proc.stdout.split()[-2:])
        rss = max(rss, peak_kb / 1024.0)
    return best, rss, code


# Runs its arguments as a child and prints "exit-code peak-RSS-kB" of that child (the process itself,
# not its forks: wait4's own usage).
_LAUNCHER = """
import os, subprocess, sys
p = subprocess.Popen(sys.argv[1:], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
_, status, usage = os.wait4(p.pid, 0)
print(os.waitstatus_to_exitcode(status), usage.ru_maxrss)
"""


VM = {"CAPAMAN_OPT_JIT": "0"}


def _bench_cache(tmp: Path) -> Path:
    """A disk cache of the bench's own, with links to the compiled libraries of the user's: its processed
    records and rooms can be removed before a run (``_cli``'s ``forget``) without touching the user's."""
    from capaman_opt.model import compiled

    folder = tmp / "cache"
    folder.mkdir()
    for lib in compiled.cache_dir().glob("*.so"):
        (folder / lib.name).symlink_to(lib)
    return folder


# ---------------------------------------------------------------------- in-process figures
def _record_target(model: Model, seconds: float):  # -> (motion, home, target)
    from capaman_opt import quake
    from capaman_opt.io.records import read_record
    from capaman_opt.quake.similitude import Similitude

    rec = read_record(_record_path())[0]
    motion = quake.prepare([rec], ["x"], window_s=(0.0, seconds))
    home = quake.resolve_home(motion, model, quake.DEFAULT_LIMITS, None)
    return motion, home, quake.to_platform(motion, Similitude(LENGTH_SCALE), home)


def run_ik(print_line: Callable[[str], None], seconds: float) -> None:
    """The IK over a record's target: compiled against the VM, samples per second."""
    fast, vm = Model(), Model(compiled=False)
    _, _, target = _record_target(fast, seconds)
    pos, a0 = target.positions(), target.home_alpha
    fast.inverse(pos, alpha0=a0)
    r1, t1 = _timed(lambda: fast.inverse(pos, alpha0=a0), 3)
    r2, t2 = _timed(lambda: vm.inverse(pos, alpha0=a0), 1)
    diff = float(np.max(np.abs(r1.alpha - r2.alpha)))  # type: ignore[union-attr]
    n = len(pos)
    print_line(
        f"quake IK: {n} samples of a {seconds:g} s record: compiled {t1 * 1e3:.1f} ms ({t1 / n * 1e6:.2f} us/sample) "
        f"vs CasADi VM {t2 * 1e3:.0f} ms: {t2 / t1:.1f}x; same angles to {diff:.1e} rad"
    )


def _rooms_one_ray_at_a_time(model: Model, limits, rays) -> list[float]:
    """The search's rays solved one at a time, in chunks of 8 per IK call (the previous algorithm)."""
    from capaman_opt.quake import home as H

    return [H._ray_rooms(model, limits, [r], H.IK_COND_MAX)[0] for r in rays]


def _home_line(axes: list[str], quick: bool) -> str:
    """One axis set's home-pose figures (see ``run_home``)."""
    from capaman_opt import quake
    from capaman_opt.quake import home as H

    limits = quake.DEFAULT_LIMITS
    dem = {"x": 0.10, "y": 0.06, "z": 0.02}
    seen: list = []
    orig = H.axis_rooms

    def counting(model: Model, lim: object, rays: list, **kw: object) -> np.ndarray:
        seen.append(list(rays))  # the rays the search asks for, in order
        return orig(model, lim, rays, **kw)

    model = Model()
    H.axis_rooms = counting
    try:
        h, cold = _timed(lambda: quake.choose_home(model, limits, axes, dem))
    finally:
        H.axis_rooms = orig
    _, warm = _timed(lambda: quake.choose_home(model, limits, axes, dem), 3)
    one = Model()
    one.direct(np.full((1, 3), 1.2))  # the libraries loaded, as for the first model
    _, old = _timed(lambda: [_rooms_one_ray_at_a_time(one, limits, rays) for rays in seen])
    vm = ""
    if not quick:
        vm_model = Model(compiled=False)
        _, t_vm = _timed(lambda: [_rooms_one_ray_at_a_time(vm_model, limits, rays) for rays in seen])
        vm = f", on the VM {t_vm:.2f} s ({t_vm / cold:.0f}x)"
    return (
        f"{','.join(axes)}: {cold:.3f} s cold (the same rays one at a time {old:.2f} s, {old / cold:.1f}x{vm}), "
        f"{warm * 1e3:.1f} ms cached; home {math.degrees(h.alpha[0]):.2f} deg"  # type: ignore[union-attr]
    )


def run_home(print_line: Callable[[str], None], quick: bool = False) -> None:
    """The home-pose choice: batched and cached against the same rays one at a time (compiled, and on the VM)."""
    lines = [_home_line(axes, quick) for axes in (["x"], ["x", "y", "z"])]
    print_line("quake home pose (target 0.1 s): " + "; ".join(lines))


def run_search_step(print_line: Callable[[str], None], seconds: float) -> None:
    """A min_time_scale step with the record's IK reused against the same steps solving it again."""
    from capaman_opt import quake
    from capaman_opt.quake.feasibility import IKBase, check
    from capaman_opt.quake.similitude import Similitude

    model = Model()
    limits = quake.DEFAULT_LIMITS
    motion, home, target = _record_target(model, seconds)
    base = IKBase.of(check(target, model, limits))
    res, t_new = _timed(lambda: quake.min_time_scale(motion, model, limits, home, length_scale=LENGTH_SCALE,
                                                     reuse=base))  # fmt: skip
    scales = [tr["scale"] for tr in res.trials]  # type: ignore[union-attr]

    def again() -> None:
        for T in scales:
            tg = quake.to_platform(motion, Similitude(LENGTH_SCALE, T), home)
            check(tg, model, limits, max_failures=0)

    _, t_old = _timed(again)
    n = len(scales)
    print_line(
        f"quake min_time_scale: {n} steps on a {seconds:g} s record ({len(target.t)} samples): "
        f"{t_new / n * 1e3:.1f} ms a step with the IK reused vs {t_old / n * 1e3:.1f} ms solving it again "
        f"({t_old / t_new:.1f}x); value {res.value:.4g}"  # type: ignore[union-attr]
    )


# ---------------------------------------------------------------------- end to end
FORTUNA = Path(__file__).resolve().parents[2] / "tests" / "data" / "records" / "ce89486SampleInput.v2"


def _long_record(folder: Path, seconds: float = 90.0, rate_hz: float = 200.0) -> tuple[Path, str]:
    """A ``seconds`` record at 1/rate_hz as CSV (accel in g), and what it is.

    The CESMD record of the repository's tests (Fortuna 2022, 180 deg, 101 s at 0.01 s)
    resampled when it is there; else El Centro 180 then 270 back to back (no 90 s record
    ships with the package): fine for a check, but the join is no ground motion and a fit
    window across it does not converge.
    """
    from capaman_opt.ground_motion.processing import resample
    from capaman_opt.io.records import read_record

    if FORTUNA.is_file():
        recs, what = [read_record(FORTUNA)[0]], "Fortuna 2022 180 deg"
    else:
        recs, what = [read_record(_record_path(c))[0] for c in ("180", "270")], "El Centro 180 + 270"
    parts = [resample(r.dt * np.arange(r.n), np.asarray(r.accel, float), rate_hz)[1] for r in recs]
    a = np.concatenate(parts)[: int(round(seconds * rate_hz)) + 1] / 9.80665
    path = folder / f"record_{seconds:g}s_{rate_hz:g}hz.csv"
    t = np.arange(a.size) / rate_hz
    path.write_text("t_s,accel_g\n" + "".join(f"{ti:.6f},{ai!r}\n" for ti, ai in zip(t, a.tolist(), strict=True)))
    return path, what


def run_check_e2e(print_line: Callable[[str], None], quick: bool) -> None:
    """``quake check`` from the shell: the 41 s record, and (full) a 90 s record at 0.005 s."""
    with tempfile.TemporaryDirectory() as tmp:
        rec = str(_record_path())
        window = "0,5" if quick else "0,41"
        args = ["quake", "check", rec, "--axes", "x", "--length-scale", str(LENGTH_SCALE), "--record-window",
                window, "--out", f"{tmp}/c"]  # fmt: skip
        cache = _bench_cache(Path(tmp))
        env = {"CAPAMAN_OPT_CACHE": str(cache)}
        fresh = [cache / "processed"]  # the record processed again: its first check on this machine
        cold = [*fresh, cache / "rooms"]  # and the home's rays solved again: the machine's first check
        _cli(args, env)  # libraries compiled and loaded once, as on a machine that has run a check before
        t, mb, code = _cli(args, env, repeat=2 if quick else 3)
        t_new = _cli(args, env, repeat=1 if quick else 3, forget=fresh)[0]
        t_cold = _cli(args, env, repeat=1 if quick else 2, forget=cold)[0]
        t_vm = _cli(args, {**env, **VM}, forget=fresh)[0] if not quick else math.nan
        vm = "" if quick else f"; the VM path {t_vm:.2f} s ({t_vm / t_new:.1f}x the first check)"
        print_line(
            f"quake check end to end: El Centro 180, {window.split(',')[1]} s at its own rate (100 Hz), both scale "
            f"searches: {t_new:.2f} s the first check of the record (processed again, the home's rooms from earlier "
            f"runs), {t_cold:.2f} s with the rooms solved again too, {t:.2f} s again (processed record cached), "
            f"{mb:.0f} MB (target 2 s){vm}; exit {code}"
        )
        if quick:
            return
        long, what = _long_record(Path(tmp))
        args = ["quake", "check", str(long), "--axes", "x", "--length-scale", str(LENGTH_SCALE), "--out", f"{tmp}/l"]
        _cli(args, env)
        t, mb, code = _cli(args, env, repeat=2)
        t_new, mb_new, _ = _cli(args, env, repeat=2, forget=fresh)
        t_vm, mb_vm, _ = _cli(args, {**env, **VM}, forget=fresh)
        print_line(
            f"quake check end to end: {what}, 90 s at 0.005 s (18001 samples), both scale searches: {t_new:.2f} s, "
            f"{mb_new:.0f} MB the first check of the record, {t:.2f} s again (targets 5 s, 500 MB); the VM path "
            f"{t_vm:.1f} s ({t_vm / t_new:.1f}x the first check); exit {code}"
        )


def _wait_for_background_builds(print_line: Callable[[str], None]) -> float:
    """Wait while a fit's background compile (the -O1 Hessian kernel, for later runs) is under way: timed
    runs beside a compiler would measure the compiler, with the -O0 kernel. Returns the seconds waited."""
    from capaman_opt.model import compiled

    if not compiled.building():
        return 0.0
    print_line("quake fit end to end: waiting for the background -O1 build of the fit's Hessian kernel "
               "(first fit on this machine) before timing")  # fmt: skip
    return compiled.wait_for_builds()


def run_fit_e2e(print_line: Callable[[str], None], quick: bool) -> None:
    """``quake fit`` from the shell: the shipped 10 s window cached vs cold; (full) the whole 90 s record.

    ``quick``: a 2 s window, cached only (a smoke run).
    """
    problem = _problem_path("quake_elcentro_horizontal_fast")
    with tempfile.TemporaryDirectory() as tmp:
        if problem.is_file() and not quick:
            args = ["quake", "fit", "--problem", str(problem), "--out", f"{tmp}/f"]
        else:  # the same case from flags (an installed package has no problems/ folder)
            args = ["quake", "fit", str(_record_path()), "--axes", "x", "--length-scale", "0.25", "--time-scale",
                    "0.2", "--record-window", "0,2" if quick else "0,10", "--out", f"{tmp}/f"]  # fmt: skip
        what = "2 s window" if quick else "10 s window (L 0.25, T 0.2, 1201 nodes)"
        if quick:
            _cli(args)
            t, mb, code = _cli(args)
            print_line(f"quake fit end to end: El Centro 180, {what}: {t:.2f} s, {mb:.0f} MB; exit {code}")
            return
        t_cold, _, _ = _cli(args, {"CAPAMAN_OPT_CACHE": "off"})  # every library compiled, none kept
        _cli(args)
        waited = _wait_for_background_builds(print_line)
        t, mb, code = _cli(args, repeat=2)
        print_line(
            f"quake fit end to end: El Centro 180, {what}: {t:.2f} s, {mb:.0f} MB (target 5 s) with the compiled "
            f"problems cached; cold cache {t_cold:.1f} s ({t_cold / t:.1f}x)"
            + (f"; {waited:.0f} s waited for the background build first" if waited >= 1 else "")
            + f"; exit {code}"
        )
        if not FORTUNA.is_file():
            print_line("quake fit end to end: the whole 90 s record: skipped (no 90 s ground motion in the package)")
            return
        long, what = _long_record(Path(tmp))
        args = ["quake", "fit", str(long), "--axes", "x", "--length-scale", "0.25", "--time-scale", "0.2",
                "--out", f"{tmp}/l"]  # fmt: skip
        t, mb, code = _cli(args)
        print_line(
            f"quake fit end to end: {what}, the whole 90 s at its own rate (L 0.25, T 0.2: 18001 samples, 6 windows "
            f"of 4001 nodes): {t:.0f} s, {mb:.0f} MB (target 2 min; the issue's run was killed after 15 min); "
            f"exit {code}"
        )


def run(print_line: Callable[[str], None] = print, quick: bool = False) -> None:
    """The earthquake benchmark lines (``quick``: shorter records, no VM anchors, no 90 s runs)."""
    seconds = 5.0 if quick else 41.0
    run_ik(print_line, seconds)
    run_home(print_line, quick)
    run_search_step(print_line, seconds)
    run_check_e2e(print_line, quick)
    run_fit_e2e(print_line, quick)
