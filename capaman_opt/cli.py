"""The ``capaman-opt`` command line: parse -> one library call -> atomic write.

Each verb lives in ``capaman_opt.commands.<verb>`` with two functions:
``add_parser(subparsers)`` declares its options, ``run(args) -> int`` does the
work and returns the exit code. Exit codes: 0 success, 2 malformed input,
3 infeasible or not converged (see ``errors``).
"""

from __future__ import annotations

import argparse
import atexit
import importlib
import logging
import os
import sys
import threading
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
    """Entry point of the console script; returns the exit code."""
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


def entry() -> None:
    """The console script: ``main``, then the process ends without freeing its objects.

    The interpreter's finalisation frees every CasADi object a verb built (NLP solvers,
    derivative graphs, loaded libraries): 0.05-0.1 s at the end of an ``optimise`` or a
    ``quake check``, for nothing, since every file is written and closed by then. So once
    ``main`` has returned, the exit handlers run and the standard streams are flushed, and the
    process exits at once. While another thread is alive (a Dask client's, say) the
    interpreter ends as usual, which waits for it.
    """
    code = main()  # argparse's SystemExit (--help, --version, a usage error) ends as usual
    if threading.active_count() > 1:
        sys.exit(code)
    atexit._run_exitfuncs()  # logging's flush, temporary folders: what the interpreter would run
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except OSError:  # e.g. a closed pipe: the interpreter's own exit code for an unflushable stdout
        code = 120
    os._exit(code)


if __name__ == "__main__":  # pragma: no cover
    entry()
