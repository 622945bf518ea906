"""Identification: how long ``identify`` takes on a 10 s log at 1 kHz (smoothing, regressor, fit).

The log is made here: a Fourier crank motion, its torque from the preset model plus friction
(no playback, so that the figure is the estimator's alone).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from capaman_opt.model.model import Model
from capaman_opt.playback import identify as idf
from capaman_opt.playback.excitation import Fourier


def run(print_line: Callable[[str], None] = print, quick: bool = False) -> None:
    """Print the identification line (``quick``: a 2 s log)."""
    duration = 2.0 if quick else 10.0
    rng = np.random.default_rng(0)
    L = 4
    wl = 2 * math.pi / 5.0 * np.arange(1, L + 1)
    a = rng.uniform(-1, 1, (3, L)) * 0.1 * wl / 4
    a -= a.mean(axis=1, keepdims=True)
    motion = Fourier(np.radians([70.0, 72.0, 68.0]), a, np.zeros((3, L)), 5.0)
    tr = motion.sample(np.arange(int(duration * 1000) + 1) / 1000.0)
    model = Model()
    tau = (
        model.torques(tr.alpha, tr.alpha_dot, tr.alpha_ddot) + 0.02 * tr.alpha_dot + 0.05 * np.tanh(tr.alpha_dot / 0.01)
    )
    log = idf.Log(tr.t, tr.alpha, tau, "tau", "bench")
    t0 = time.perf_counter()
    reg = idf.Regressor(model.robot)
    t1 = time.perf_counter()
    data = idf.smooth(log)
    t2 = time.perf_counter()
    prior = idf.prior_parameters(model.robot, None, np.zeros(3), np.zeros(3))
    ident = idf.identify(data, reg, prior, model.robot)
    t3 = time.perf_counter()
    print_line(
        f"identify: {duration:g} s log at 1 kHz ({tr.n} samples, {idf.N_PARAMS} parameters): {t3 - t0:.3f} s "
        f"(regressor Function built {1e3 * (t1 - t0):.0f} ms, smoothing {1e3 * (t2 - t1):.0f} ms, regressor "
        f"evaluation and fit {1e3 * (t3 - t2):.0f} ms); condition number {ident.condition_number:.3g}"
    )
