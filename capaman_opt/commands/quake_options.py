"""The record options every quake verb shares (``check``, ``fit``, ``survey``), declared once.

Their destinations are the field names of ``io.quake_problem.Options`` (the one list of
them); this module stays light so that ``--help`` imports nothing heavy.
"""

from __future__ import annotations

import argparse


def add_record_options(p: argparse.ArgumentParser) -> None:
    """Declare the options that say how records become a platform target (not ``records``/``--problem``)."""
    p.add_argument("--axes", help="axis of each component, e.g. x,y,z ('-' skips one); default: by component name")
    p.add_argument("--length-scale", metavar="L", help="table length / ground length (default 1)")
    p.add_argument("--time-scale", metavar="T", help="table time / record time (default sqrt(L))")
    p.add_argument("--amplitude-scale", metavar="A", help="acceleration factor instead of L (L = A T^2, T = 1)")
    p.add_argument("--units", help="acceleration unit of CSV records without one (g, m/s^2, cm/s^2)")
    p.add_argument("--rate", metavar="HZ", help="solve rate in table time (default: the record's own samples)")
    p.add_argument("--home-alpha-deg", metavar="A", help="home crank angle(s), one or a1,a2,a3 (default: chosen)")
    p.add_argument("--record-window", metavar="T0,T1", help="keep record time T0..T1 s only")
    p.add_argument("--allow-singular-home", action="store_true",
                   help="accept a home at, beyond or too near the alpha = 90 deg singularity")  # fmt: skip


def option_values(args: argparse.Namespace) -> dict:
    """The values of every ``io.quake_problem.Options`` field but ``records`` and ``problem``, from ``args``
    (a flag a verb does not declare, e.g. ``--no-search`` of ``fit``, takes the field's default)."""
    from dataclasses import MISSING, fields

    from capaman_opt.io.quake_problem import Options

    out = {}
    for f in fields(Options):
        if f.name in ("records", "problem"):
            continue
        out[f.name] = getattr(args, f.name, None if f.default is MISSING else f.default)
    out["no_search"] = bool(out.get("no_search"))
    out["allow_singular_home"] = bool(out.get("allow_singular_home"))
    return out
