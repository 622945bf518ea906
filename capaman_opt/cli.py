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
from collections.abc import Iterable

from capaman_opt import __version__
from capaman_opt.errors import CapamanError

# verb -> its one-line help. A verb's module (and the heavy libraries it needs) is imported
# only when that verb runs, so `capaman-opt --help` and `--version` start at once.
VERBS = {
    "simulate": "evaluate a crank motion: torques, pose, strokes, Fig. 4",
    "optimise": "optimal timing of a crank motion under limits; writes a crank table",
    "quake": "earthquake records on the table: feasibility check, best feasible fit",
    "playback": "play a crank table through PID drives with feed-forward: tracking error",
    "identify": "identify moving mass, inertia and friction from a logged run",
    "bench": "print throughput and solve-time figures, measured side by side",
}


def build_parser(verbs: Iterable[str] | None = None) -> argparse.ArgumentParser:
    """The argument parser; the verbs in ``verbs`` (default: all) get their full options.

    The others are listed with their help line only (enough for ``--help``).
    """
    full = set(VERBS if verbs is None else verbs)
    parser = argparse.ArgumentParser(
        prog="capaman-opt",
        description="Plan CaPaMan crank motions: inverse dynamics, optimal timing, earthquake reproduction.",
    )
    parser.add_argument("--version", action="version", version=f"capaman-opt {__version__}")
    parser.add_argument(
        "-v", "--verbose", action="store_true", help="log the solver steps (each IPOPT build and solve) to stderr"
    )
    sub = parser.add_subparsers(dest="verb", metavar="VERB")
    for verb, help_line in VERBS.items():
        if verb in full:
            importlib.import_module(f"capaman_opt.commands.{verb}").add_parser(sub)
        else:
            sub.add_parser(verb, help=help_line)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script (which ends with ``sys.exit`` of it); returns the exit code."""
    argv = sys.argv[1:] if argv is None else list(argv)
    verb = next((a for a in argv if not a.startswith("-")), None)  # the global options take no values
    parser = build_parser([verb] if verb in VERBS else [])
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
