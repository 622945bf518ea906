"""The ``capaman-opt`` command line: parse -> one library call -> atomic write.

Each verb lives in ``capaman_opt.commands.<verb>`` with two functions:
``add_parser(subparsers)`` declares its options, ``run(args) -> int`` does the
work and returns the exit code. Exit codes: 0 success, 2 malformed input,
3 infeasible or not converged (see ``errors``).
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from capaman_opt import __version__
from capaman_opt.errors import CapamanError

VERBS = ("simulate", "optimise", "quake", "bench", "playback")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every verb's sub-parser."""
    parser = argparse.ArgumentParser(
        prog="capaman-opt",
        description="Plan CaPaMan crank motions: inverse dynamics, optimal timing, earthquake reproduction.",
    )
    parser.add_argument("--version", action="version", version=f"capaman-opt {__version__}")
    parser.add_argument(
        "-v", "--verbose", action="store_true", help="log the solver steps (each IPOPT build and solve) to stderr"
    )
    sub = parser.add_subparsers(dest="verb", metavar="VERB")
    for verb in VERBS:
        importlib.import_module(f"capaman_opt.commands.{verb}").add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.verb is None:
        parser.print_help()
        return 2
    logging.basicConfig(level=logging.WARNING, format="%(name)s: %(message)s")
    logging.getLogger("capaman_opt").setLevel(logging.INFO if args.verbose else logging.WARNING)
    try:
        return int(args.func(args))
    except CapamanError as e:
        print(f"capaman-opt {args.verb}: error: {e}", file=sys.stderr)
        return e.exit_code
    except KeyboardInterrupt:
        print("capaman-opt: interrupted; nothing was written for the unfinished step", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
