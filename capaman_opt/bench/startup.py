"""Start-up: how long ``capaman-opt --help`` and ``--version`` take, as a user runs them.

Each figure is a fresh process, the best of a few runs, printed beside its anchors from the
same run: a bare Python start, and a process that imports every verb's core (what
``--help`` cost when the verbs' modules were all imported up front).
"""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Callable


def _best(code: str, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)
        best = min(best, time.perf_counter() - t0)
    return best


def run(print_line: Callable[[str], None] = print, quick: bool = False) -> None:
    """Print the start-up lines (``quick``: fewer repeats)."""
    rep = 2 if quick else 5
    bare = _best("pass", rep)
    cli = "import sys; from capaman_opt.cli import main; sys.argv = ['capaman-opt', '{}']; "
    helps = _best(cli.format("--help") + "\ntry:\n    main()\nexcept SystemExit:\n    pass", rep)
    version = _best(cli.format("--version") + "\ntry:\n    main()\nexcept SystemExit:\n    pass", rep)
    everything = _best(
        "import capaman_opt.timing, capaman_opt.quake, capaman_opt.quake.fit, capaman_opt.playback, "
        "capaman_opt.plots.quake, capaman_opt.plots.timing, capaman_opt.io.quake_problem",
        rep,
    )
    print_line(f"startup: bare python {bare:.3f} s | all verbs' cores imported {everything:.3f} s")
    print_line(
        f"startup: capaman-opt --help {helps:.3f} s ({everything / helps:.1f}x faster than importing every core), "
        f"--version {version:.3f} s"
    )
