"""Figure of an identification (matplotlib, Agg backend): logged against predicted crank torque.

``torque_fit_figure(fits)``: one row per crank, one column per log (the fitted one, and the
validation log when given); the logged torque in grey, the identified model's prediction in colour.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

COLORS = ("tab:blue", "tab:orange", "tab:green")


def torque_fit_figure(fits: list[tuple[str, np.ndarray, np.ndarray, np.ndarray]], title: str = "") -> Figure:
    """Logged vs predicted torque per crank.

    Parameters
    ----------
    fits : (label, t (n,) s, logged (n, 3) N m, predicted (n, 3) N m) per log.
    title : figure title.

    Returns
    -------
    A matplotlib Figure (the caller saves and closes it).
    """
    cols = len(fits)
    fig, axs = plt.subplots(3, cols, figsize=(6 * cols + 1, 7.5), sharex="col", squeeze=False, constrained_layout=True)
    for j, (label, t, logged, pred) in enumerate(fits):
        for k in range(3):
            ax = axs[k, j]
            rms = float(np.sqrt(np.mean((logged[:, k] - pred[:, k]) ** 2)))
            ax.plot(t, logged[:, k], color="0.6", lw=2.2, label=f"tau{k + 1} logged")
            ax.plot(t, pred[:, k], color=COLORS[k], lw=0.9, label=f"tau{k + 1} identified model")
            ax.set_title(f"{label}: crank {k + 1}, RMS error {1e3 * rms:.3g} mN m", fontsize=9)
            ax.set_ylabel("tau (N m)")
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=7, loc="best")
        axs[2, j].set_xlabel("t (s)")
    if title:
        fig.suptitle(title, fontsize=11)
    return fig
