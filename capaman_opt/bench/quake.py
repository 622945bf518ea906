"""Earthquake benchmarks for ``capaman-opt bench``: figures printed, never asserted.

- ``quake check`` end to end (processing, home pose, target, IK + inverse dynamics +
  every limit) on a 30 s record sampled at 50 Hz and at 200 Hz;
- the max_length_scale search on the 50 Hz record;
- ``quake fit`` on a 10 s record window.

The records are El Centro 1940 180 (the copy embedded in the package, 100 Hz),
cut to 30 s and resampled in record time to 50 Hz and 200 Hz, so the benchmark runs
from a clean clone.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from importlib import resources
from pathlib import Path

import numpy as np

from capaman_opt import quake
from capaman_opt.io.records import Record, read_record
from capaman_opt.model.model import Evaluation, Model
from capaman_opt.motion import Trajectory
from capaman_opt.quake import fit as quake_fit
from capaman_opt.quake.processing import Similitude, resample

LENGTH_SCALE = 0.25  # the horizontal problem's scale (time scale 0.5)


def _record(rate_hz: float, duration_s: float) -> Record:
    path = Path(str(resources.files("capaman_opt") / "data" / "records" / "RSN6_IMPVALL.I_I-ELC180.AT2"))
    r = read_record(path)[0]
    n = int(round(duration_s / r.dt)) + 1
    t = r.dt * np.arange(n)
    tn, a = resample(t, np.asarray(r.accel[:n]), rate_hz)
    return Record(a, 1.0 / rate_hz, r.source, r.component, r.units, r.description, r.header)


def _timed(f: Callable[[], object]) -> tuple[object, float]:
    t0 = time.perf_counter()
    out = f()
    return out, time.perf_counter() - t0


def run_check(print_line: Callable[[str], None], model: Model, rate_hz: float, duration_s: float = 30.0) -> None:
    """One ``quake check`` end to end, with the share of each stage."""
    rec = _record(rate_hz, duration_s)
    limits = quake.DEFAULT_LIMITS
    motion, t_proc = _timed(lambda: quake.prepare([rec], ["x"]))
    home, t_home = _timed(lambda: quake.resolve_home(motion, model, limits, None))
    target, t_tgt = _timed(lambda: quake.to_platform(motion, Similitude(LENGTH_SCALE), home))
    qc, t_chk = _timed(lambda: quake.check(target, model, limits))
    # the IK and inverse-dynamics shares, measured again on their own
    _, t_ik = _timed(lambda: model.inverse(target.positions(), alpha0=target.home_alpha))
    tr = Trajectory(target.t, qc.alpha, qc.alpha_dot, qc.alpha_ddot)
    ev, t_id = _timed(lambda: model.evaluate(tr))
    assert isinstance(ev, Evaluation)
    total = t_proc + t_home + t_tgt + t_chk
    n = len(target.t)
    print_line(
        f"quake check: {duration_s:g} s record at {rate_hz:g} Hz ({rec.n} samples, {n} table samples, L = "
        f"{LENGTH_SCALE:g}): {total:.2f} s end to end = processing {t_proc:.3f} + home pose {t_home:.2f} + "
        f"target {t_tgt:.3f} + check {t_chk:.2f} s (IK {t_ik:.2f} s, inverse dynamics {t_id:.2f} s, "
        f"{n / t_chk:.3g} samples/s); verdict {'feasible' if qc.feasible else 'infeasible'}"
    )


def run_search(print_line: Callable[[str], None], model: Model, rate_hz: float = 50.0) -> None:
    """The max_length_scale search on the 30 s record."""
    rec = _record(rate_hz, 30.0)
    limits = quake.DEFAULT_LIMITS
    motion = quake.prepare([rec], ["x"])
    home = quake.resolve_home(motion, model, limits, None)
    res, t = _timed(lambda: quake.max_length_scale(motion, model, limits, home))
    print_line(
        f"quake max_length_scale: 30 s record at {rate_hz:g} Hz: {res.value:.4g} in {len(res.trials)} checks, "
        f"{t:.1f} s ({t / len(res.trials):.2f} s per check)"
    )


def run_fit(print_line: Callable[[str], None], model: Model, window_s: float = 10.0) -> None:
    """``quake fit`` on a record window where the full reproduction is not feasible (time scale 0.2)."""
    rec = _record(100.0, window_s)
    limits = quake.DEFAULT_LIMITS
    motion = quake.prepare([rec], ["x"])
    home = quake.resolve_home(motion, model, limits, None)
    target = quake.to_platform(motion, Similitude(LENGTH_SCALE, 0.2), home)
    res, t = _timed(lambda: quake_fit.fit(target, model, limits))
    fd = res.fidelity.get("x", {})
    st = res.stats
    print_line(
        f"quake fit: {window_s:g} s record window (L = {LENGTH_SCALE:g}, T = 0.2, {len(target.t)} samples, "
        f"{target.t[-1]:.3g} s of table time): {t:.1f} s ({st.get('n_windows')} window(s), build "
        f"{st.get('build_time_s', float('nan')):.1f} s, solve {st.get('solve_time_s', float('nan')):.1f} s), "
        f"{res.status}; PGA ratio {fd.get('pga_ratio', float('nan')):.3f}, correlation "
        f"{fd.get('correlation', float('nan')):.4f}, RMS error {100 * fd.get('rms_error_rel', float('nan')):.1f} %"
    )


def run(print_line: Callable[[str], None] = print, quick: bool = False) -> None:
    """The earthquake benchmark lines (``quick``: shorter records and window, no search)."""
    model = Model()
    dur = 5.0 if quick else 30.0
    for rate in (50.0, 200.0):
        run_check(print_line, model, rate, dur)
    if not quick:
        run_search(print_line, model)
    run_fit(print_line, model, 2.0 if quick else 10.0)
