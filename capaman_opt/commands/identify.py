"""``capaman-opt identify LOG.csv [--problem P.toml] [--validate LOG2.csv] [--out DIR]``: learn the machine's
moving mass, its inertia and the cranks' friction from a logged run.

Read the log (``t_s, alpha{k}_deg, tau{k}_Nm``; playback's ``played.csv`` too) -> smooth the angles
(``playback.identify.smooth``) -> least squares on the AD regressor (``playback.identify.identify``) ->
write ``DIR/identification.json``, ``DIR/identified.toml`` (``[robot]``, ``[payload]``,
``[playback.friction]`` that every verb reads) and ``DIR/torque_fit.png``. Default DIR:
``results/<log stem>_identify/``. Exit 0, 2 (bad input: file, line and column named), 3 (the data
excite nothing identifiable).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from capaman_opt.io import export, playback_problem, problem_file
from capaman_opt.io.result_dir import result_dir
from capaman_opt.model.params import Robot
from capaman_opt.playback import identify as idf

from . import out_dir


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Declare the verb's options."""
    p = sub.add_parser("identify", help="identify moving mass, inertia and friction from a logged run")
    p.add_argument("log", metavar="LOG.csv", help="log: t_s, alpha{k}_deg, tau{k}_Nm (or playback's played.csv)")
    p.add_argument("--problem", metavar="P.toml", help="problem file: [robot], [payload], [load], [playback.friction]")
    p.add_argument("--validate", metavar="LOG2.csv", help="a second log to check the identified model's torque on")
    p.add_argument("--out", metavar="DIR", help="output folder (default: results/<log stem>_identify/)")
    p.add_argument("--window", type=float, default=idf.DEFAULT_WINDOW_S, metavar="S",
                   help=f"Savitzky-Golay window in s (default {idf.DEFAULT_WINDOW_S:g})")  # fmt: skip
    p.set_defaults(func=run)


def _stem(path: str) -> str:
    p = Path(path)
    return p.parent.name if p.stem in ("played", "log") and p.parent.name else p.stem


def _entry(value: np.ndarray | float, std: np.ndarray | float) -> dict:
    v, s = np.asarray(value, float), np.asarray(std, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.where(np.abs(v) > 0, s / np.abs(v), np.nan)
    return {"value": v.tolist(), "std": s.tolist(), "rel_std": rel.tolist()}


def parameters_record(ident: idf.Identification) -> dict:
    """``parameters`` of identification.json: mass, com, inertia (about the mass centre), links, friction.

    The standard deviations of com and inertia are propagated to first order from those of m, m c
    and I_H (their correlations neglected, stated in the record).
    """
    th, sd = ident.theta, np.nan_to_num(ident.std, nan=np.nan)
    nb = len(idf.BODY_NAMES)
    m, com = ident.mass, ident.com
    com_std = np.sqrt((sd[1:4] / m) ** 2 + (th[1:4] * sd[0] / m**2) ** 2)
    ih_std = np.zeros((3, 3))
    for (i, j), s in zip(zip(*np.triu_indices(3), strict=True), sd[4:10], strict=True):
        ih_std[i, j] = ih_std[j, i] = s
    return {
        "mass_kg": _entry(m, sd[0]),
        "com_m": _entry(com, com_std),
        "inertia_kgm2": _entry(ident.inertia_c, ih_std) | {
            "about": "the mass centre, platform axes (std: of the inertia about H)",
            "about_H": ident.inertia_h.tolist()},
        "first_moment_kgm": _entry(th[1:4], sd[1:4]),
        "crank_inertia_kgm2": _entry(th[nb : nb + 3], sd[nb : nb + 3]),
        "friction": {"viscous_Nms": _entry(th[nb + 3 : nb + 6], sd[nb + 3 : nb + 6]),
                     "coulomb_Nm": _entry(th[nb + 6 : nb + 9], sd[nb + 6 : nb + 9]),
                     "omega_eps_radps": ident.omega_eps},
        "std_note": "from the residual variance and (W^T W)^-1 of the identified columns; NaN (null) where "
                    "a parameter is kept at the prior; com std to first order, correlations neglected",
    }  # fmt: skip


def toml_text(tables: dict, header: str) -> str:
    """TOML of nested tables of numbers, lists of numbers and strings (what identified.toml holds)."""

    def value(v: object) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (int, float)):
            return repr(float(v)) if math.isfinite(float(v)) else "0.0"
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        return "[" + ", ".join(value(x) for x in v) + "]"

    lines = [f"# {h}" for h in header.splitlines()]

    def table(name: str, d: dict) -> None:
        subs = [(k, v) for k, v in d.items() if isinstance(v, dict)]
        if len(subs) < len(d):  # a table of sub-tables only needs no header of its own
            lines.extend(["", f"[{name}]"])
        lines.extend(f"{k} = {value(v)}" for k, v in d.items() if not isinstance(v, dict))
        for k, v in subs:
            table(f"{name}.{k}", v)

    for name, d in tables.items():
        table(name, d)
    return "\n".join(lines) + "\n"


def run(args: argparse.Namespace) -> int:
    """Parse -> smooth -> identify -> write; returns 0 (raises for exit 2 or 3)."""
    problem = problem_file.load(Path(args.problem)) if args.problem else None
    settings, _ = playback_problem.read_settings(problem)
    robot = problem.robot if problem is not None else Robot()
    payload = problem.payload if problem is not None else None
    load = problem.load if problem is not None else None
    fr = settings.friction
    log = idf.read_log(args.log)
    val = idf.read_log(args.validate) if args.validate else None
    data = idf.smooth(log, args.window)
    val_data = idf.smooth(val, args.window) if val is not None else None
    reg = idf.Regressor(robot, load, fr.omega_eps_radps)
    prior = idf.prior_parameters(robot, payload, np.asarray(fr.viscous_Nms), np.asarray(fr.coulomb_Nm))
    ident = idf.identify(data, reg, prior, robot)
    tables, how = idf.identified_tables(ident, robot)
    fit = idf.torque_rms_error(reg, data, ident.theta)
    fit_val = idf.torque_rms_error(reg, val_data, ident.theta) if val_data is not None else None
    d = out_dir(args.out, f"{_stem(args.log)}_identify")
    from capaman_opt.plots import identify as plots

    fits = [("log " + Path(log.source).name, log.t[data.keep], data.tau, idf.predict(reg, data, ident.theta))]
    if val_data is not None:
        fits.append(("validation " + Path(val.source).name, val.t[val_data.keep], val_data.tau,
                     idf.predict(reg, val_data, ident.theta)))  # fmt: skip
    header = (f"capaman-opt identify {log.source}: the identified moving body ({how}), link inertias and\n"
              "friction. Use with any verb: capaman-opt <verb> --problem this file (or copy its tables).")  # fmt: skip
    rec = {
        "parameters": parameters_record(ident),
        "condition_number": ident.condition_number,
        "condition_number_identified": ident.condition_number_identified,
        "condition_scaling": "regressor columns scaled to unit Euclidean norm over the fitted samples",
        "torque_rms_error_Nm": {"log": fit["all_Nm"], "validate": None if fit_val is None else fit_val["all_Nm"]},
        "torque_fit": {"log": fit, "validate": fit_val},
        "identified": [n for n, b in zip(idf.PARAM_NAMES, ident.identified, strict=True) if b],
        "unidentifiable": ident.unidentifiable,
        "parameter_vector": {"names": list(idf.PARAM_NAMES), "units": list(idf.PARAM_UNITS),
                             "value": ident.theta.tolist(), "std": ident.std.tolist(), "prior": prior.tolist()},
        "consistency": ident.consistency,
        "smoothing": ident.smoothing,
        "samples_fitted": ident.samples,
        "not_estimated": "G_k (parallelogram weights), rod masses, geometry and load: the problem's",
        "identified_toml": {"file": "identified.toml", "body_split": how},
        "inputs": {"log": log.source, "log_torque_columns": f"{log.torque_columns}{{k}}_Nm",
                   "log_samples": int(log.t.size), "log_period_s": log.period,
                   "validate": val.source if val is not None else None,
                   "problem": problem.to_dict() if problem is not None else None},
        "versions": export.versions(),
    }  # fmt: skip
    with result_dir(d) as staged:  # the three files: one result
        export.save_figure(
            staged / "torque_fit.png", lambda: plots.torque_fit_figure(fits, "identified model: torque fit")
        )
        with export.atomic_open(staged / "identified.toml") as fh:
            fh.write(toml_text(tables, header))
        export.write_json(staged / "identification.json", rec)
    m = rec["parameters"]["mass_kg"]
    print(f"{_stem(args.log)}: moving mass {m['value']:.6g} kg (std {m['std']:.3g}); condition number "
          f"{ident.condition_number:.4g} (columns scaled); torque RMS error {fit['all_Nm']:.4g} N m"
          + (f", on {val.source}: {fit_val['all_Nm']:.4g} N m" if fit_val else ""))  # fmt: skip
    for u in ident.unidentifiable:
        print(f"  not identified: {u}")
    print(f"  wrote {d}/: identification.json, identified.toml, torque_fit.png")
    return 0
