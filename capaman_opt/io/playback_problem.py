"""The ``[playback]`` and ``[drive]`` tables of a problem file, and crank tables as playback reads them.

``read_settings(problem)`` -> (PlaybackSettings, table path or None); every key is checked
by ``Section`` (an unknown one is refused with the nearest valid name, errors carry
file:line:key). Crank tables are read by ``io.crank_table.read_crank_table``.
``limits_for(problem, table)`` -> the limits a playback checks.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

from capaman_opt.errors import InputError
from capaman_opt.io.problem_file import Problem, Section
from capaman_opt.limits import FILE_KEYS, RESERVE_KEY, Limits
from capaman_opt.playback.drives import DEFAULT_OMEGA_EPS, Drive, Friction, PlaybackSettings

PLAYBACK_KEYS = (
    "table", "kp", "ki", "kd", "bandwidth_hz", "feedforward", "servo_period_s", "torque_limit_Nm",
    "encoder_counts", "delay", "friction", "mass_error", "payload_error_kg", "payload_error_com_m", "substeps",
    "max_error_deg", "periods_s",
)  # fmt: skip
FRICTION_KEYS = ("coulomb_Nm", "viscous_Nms", "omega_eps_radps")
DRIVE_KEYS = ("gear_ratio", "rotor_inertia_kgm2", "inertia_feedforward")
DEG = math.pi / 180.0


def read_settings(problem: Problem | None) -> tuple[PlaybackSettings, Path | None]:
    """The playback settings of a problem (defaults without one) and the table it names.

    Parameters
    ----------
    problem : a parsed problem file, or None for every default.

    Returns
    -------
    (settings, table) with ``table`` the ``[playback] table`` path resolved against the
    problem file's folder, or None. Raises InputError naming file:line, table and key.
    """
    if problem is None:
        return PlaybackSettings(), None
    sec = problem.section("playback")
    sec.expect(PLAYBACK_KEYS)
    kw: dict = {}
    for key in ("kp", "ki", "kd"):
        if key in sec:
            v = sec.vec3(key)
            if np.any(v < 0):
                raise sec.error(key, f"expected gains >= 0, got {v.tolist()}")
            kw[key] = tuple(float(x) for x in v)
    if "bandwidth_hz" in sec:
        if all(k in kw for k in ("kp", "ki", "kd")):
            raise sec.error("bandwidth_hz", "unused: kp, ki and kd are all given (give the bandwidth or the gains)")
        kw["bandwidth_hz"] = sec.number("bandwidth_hz", positive=True)
    _numbers(sec, kw)
    if "payload_error_com_m" in sec:
        kw["payload_error_com_m"] = tuple(float(x) for x in sec.array("payload_error_com_m", shape=(3,)))
    if "periods_s" in sec:
        p = sec.array("periods_s", shape=(2,))
        if not 0 < p[0] < p[1]:
            raise sec.error("periods_s", f"expected [shortest, longest] with 0 < shortest < longest, got {p.tolist()}")
        kw["periods_s"] = (float(p[0]), float(p[1]))
    if "friction" in sec:
        kw["friction"] = _friction(problem, sec)
    table = sec.string("table", None)
    sec.finish()
    kw["drive"] = _drive(problem.section("drive"))
    path = None
    if table is not None:
        base = problem.path.parent if problem.path else Path.cwd()
        path = Path(table) if Path(table).is_absolute() else Path(os.path.normpath(base / table))
    try:
        return PlaybackSettings(**kw), path
    except InputError as e:  # a check the getters did not make: the error names its table and key
        raise problem.source.locate(e, "playback") from None


def _numbers(sec: Section, kw: dict) -> None:
    if "feedforward" in sec:
        kw["feedforward"] = sec.boolean("feedforward")
    if "delay" in sec:
        kw["delay"] = sec.boolean("delay")
    if "servo_period_s" in sec:
        kw["servo_period_s"] = sec.number("servo_period_s", positive=True, hi=0.1)
    if "torque_limit_Nm" in sec:
        kw["torque_limit_Nm"] = sec.number("torque_limit_Nm", positive=True)
    if "encoder_counts" in sec:
        kw["encoder_counts"] = sec.number("encoder_counts", integer=True, lo=4)
    if "mass_error" in sec:
        v = sec.number("mass_error")
        if v <= -1:
            raise sec.error("mass_error", f"expected a relative error > -1 (0.2: the plant is 20 % heavier), got {v:g}")
        kw["mass_error"] = v
    if "payload_error_kg" in sec:
        kw["payload_error_kg"] = sec.number("payload_error_kg", nonnegative=True)
    if "substeps" in sec:
        kw["substeps"] = sec.number("substeps", integer=True, lo=1, hi=1000)
    if "max_error_deg" in sec:
        kw["max_error_deg"] = sec.number("max_error_deg", positive=True)


def _friction(problem: Problem, sec: Section) -> Friction:
    raw = sec.raw("friction")
    if not isinstance(raw, dict):
        raise sec.error("friction", f"expected a table {{ coulomb_Nm = ..., viscous_Nms = ... }}, got {raw!r}")
    # [playback.friction] as a sub-table or friction = { ... } inline: errors point at whichever line exists.
    fsec = (
        Section(problem.source, "playback.friction", raw)
        if problem.source.line_of("playback.friction", None) is not None
        else _InlineSection(sec, "friction", raw)
    )
    fsec.expect(FRICTION_KEYS)
    coulomb = fsec.vec3("coulomb_Nm", [0.0, 0.0, 0.0])
    viscous = fsec.vec3("viscous_Nms", [0.0, 0.0, 0.0])
    for key, v in (("coulomb_Nm", coulomb), ("viscous_Nms", viscous)):
        if np.any(v < 0):
            raise fsec.error(key, f"expected values >= 0, got {v.tolist()}")
    eps = fsec.number("omega_eps_radps", DEFAULT_OMEGA_EPS, positive=True)
    fsec.finish()
    return Friction(tuple(coulomb.tolist()), tuple(viscous.tolist()), float(eps))


class _InlineSection(Section):
    """An inline table (``friction = { ... }``): errors point at the line of its key in the parent table."""

    def __init__(self, parent: Section, key: str, data: dict) -> None:
        super().__init__(parent.src, f"{parent.name}.{key}", data)
        self.parent, self.key = parent, key

    def error(self, key: str | None, message: str) -> InputError:
        return self.parent.error(self.key, f"{key}: {message}" if key else message)


def _drive(sec: Section) -> Drive:
    sec.expect(DRIVE_KEYS)
    n = sec.vec3("gear_ratio", [1.0, 1.0, 1.0])
    if np.any(n <= 0):
        raise sec.error("gear_ratio", f"expected positive ratios, got {n.tolist()}")
    jr = sec.vec3("rotor_inertia_kgm2", [0.0, 0.0, 0.0])
    if np.any(jr < 0):
        raise sec.error("rotor_inertia_kgm2", f"expected inertias >= 0 kg m^2, got {jr.tolist()}")
    ff = sec.boolean("inertia_feedforward", True)
    sec.finish()
    return Drive(tuple(n.tolist()), tuple(jr.tolist()), bool(ff))


#: The records written beside a crank table, in the order looked at: optimise's, then quake's.
_RECORDS = ("crank_table.json", "report.json")


def limits_for(problem: Problem | None, table: str | Path | None) -> tuple[Limits, str]:
    """The limits a playback checks, and where they come from (for playback.json).

    The problem's ``[limits]`` when it gives any; else the limits recorded beside the
    table (``crank_table.json`` of optimise and simulate, ``report.json`` of quake: the
    limits the table was made under); else the package's defaults. Each way through
    ``Limits.resolved``, so the defaults stand for every key not given.
    """
    if problem is not None and problem.limits.given:
        return problem.limits, f"{problem.source.label} [limits]"
    if table is not None:
        for name in _RECORDS:
            rec = Path(table).with_name(name)
            values = _recorded(rec)
            if values is not None:
                try:
                    return Limits.resolved(values), str(rec)
                except (InputError, KeyError, TypeError, ValueError) as e:
                    msg = f"the limits recorded beside the table are not valid ({e})"
                    raise InputError(msg, file=str(rec)) from None
    return Limits.resolved(None), "defaults (no [limits] table)"


def _recorded(rec: Path) -> dict | None:
    """The problem-file limits a result record holds (``limits_used`` of quake, the problem's
    ``limits`` of optimise), or None when there is no such record."""
    try:
        d = json.loads(rec.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as e:
        raise InputError(f"cannot read the record beside the table ({e})", file=str(rec)) from None
    used = d.get("limits_used")
    problem = d.get("problem")
    candidates = (
        used.get("values", used) if isinstance(used, dict) else None,  # quake check {"source", "values"}; survey
        d.get("limits"),  # a table of problem-file keys (an output's own "limits", keyed by limit name, is not)
        problem.get("limits") if isinstance(problem, dict) else None,  # the problem as parsed
    )
    keys = {k for k, _f in FILE_KEYS.values()} | {RESERVE_KEY}
    return next((c for c in candidates if isinstance(c, dict) and c and set(c) <= keys), None)
