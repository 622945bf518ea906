"""``capaman-opt bench [--quick] [--only SECTIONS]``: print benchmark figures (nothing is asserted)."""

from __future__ import annotations

import argparse

from capaman_opt.bench import SECTIONS
from capaman_opt.bench import run as run_sections
from capaman_opt.errors import InputError


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Declare the verb's options."""
    p = sub.add_parser("bench", help="print throughput and solve-time figures, measured side by side")
    p.add_argument("--quick", action="store_true", help="small sizes only (a smoke run)")
    p.add_argument("--only", metavar="SECTIONS", default=",".join(SECTIONS), help=f"comma list of {','.join(SECTIONS)}")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the chosen sections and print their lines as they come."""
    chosen = tuple(s.strip() for s in args.only.split(",") if s.strip())
    bad = [s for s in chosen if s not in SECTIONS]
    if bad:
        raise InputError(f"--only: unknown section(s) {', '.join(bad)}; expected some of {', '.join(SECTIONS)}")
    run_sections(lambda line: print(line, flush=True), chosen, quick=args.quick)
    return 0
