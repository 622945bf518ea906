"""The figures' process warm-up (``plots.warm_up``, run by ``Prefork(then=...)`` before the job comes)."""

from __future__ import annotations

import subprocess
import sys

from capaman_opt.commands.prefork import Prefork

FIGURE = """
import hashlib, sys
from matplotlib.figure import Figure
from capaman_opt.plots import png_bytes, warm_up
if sys.argv[1] == "warm":
    warm_up()
fig = Figure(figsize=(6, 4))
axs = fig.subplots(2, 1, sharex=True)
for k, a in enumerate(axs):
    a.plot([0.0, 0.5, 1.0], [0.0, k + 1.0, 0.5], label=f"crank {k + 1}")
    a.set_title(f"({'ab'[k]}) panel", fontsize=10, loc="left")
    a.set_ylabel("tau (N m)")
fig.legend(fontsize=7, ncol=2, loc="lower center")
fig.suptitle("title", fontsize=11)
print(hashlib.sha256(png_bytes(fig, 80)).hexdigest())
"""


def _png_hash(mode: str) -> str:
    p = subprocess.run([sys.executable, "-c", FIGURE, mode], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    return p.stdout.strip()


def test_the_warm_up_leaves_the_next_figure_unchanged() -> None:
    # The warm-up draws in the process that will draw the real figures: it must leave no state
    # (rcParams, fonts) that changes a pixel of them. Fresh processes, with and without it.
    cold = _png_hash("cold")
    assert len(cold) == 64 and _png_hash("warm") == cold


def test_the_child_warms_up_before_its_job(monkeypatch) -> None:
    # ``then`` runs in the child after its imports: the job sees what it left (here a module flag).
    monkeypatch.setenv("CAPAMAN_OPT_FORK", "1")
    with Prefork(("json",), then=lambda: sys.modules["json"].__dict__.setdefault("_warmed", True)) as child:
        child.submit(_flag)
        assert child.result() is True
    assert not hasattr(sys.modules["json"], "_warmed")  # it ran there, not here


def _flag() -> bool:
    return bool(getattr(sys.modules["json"], "_warmed", False))
