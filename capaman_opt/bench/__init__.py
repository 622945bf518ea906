"""Benchmarks: figures measured side by side in one run, printed, never asserted.

``startup`` (``capaman-opt --help``), ``model`` (DK + inverse dynamics throughput against a
NumPy twin), ``timing`` (timing solves against TOPP-RA), ``quake`` (record checks and fits
end to end), ``survey`` (records per minute with 1 and 2 Dask workers), ``identify`` (a 10 s
log at 1 kHz identified), ``compensate`` (a 40 s earthquake table compensated, per iteration).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable

SECTIONS = ("startup", "model", "timing", "quake", "survey", "identify", "compensate")


def run(
    print_line: Callable[[str], None] = print,
    sections: tuple[str, ...] = SECTIONS,
    quick: bool = False,
) -> None:
    """Run the benchmark sections in order; ``quick`` uses smaller sizes (for CI smoke runs).

    Parameters
    ----------
    print_line : where each figure line goes, as soon as it is measured.
    sections : some of ``SECTIONS``.
    quick : small sizes only.
    """
    for name in sections:
        importlib.import_module(f"capaman_opt.bench.{name}").run(print_line, quick=quick)
