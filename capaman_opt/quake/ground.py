"""Record components -> processed ground motion per translation axis of H (record time).

Each record component is processed in *record* time (``processing.process``; quake
defaults in :func:`quake_processing`: a record its agency already processed is only
integrated, a raw one gets the full chain) and mapped to a translation axis of H (x, y or z).
**No start ramp**: ``process`` integrates from rest, so every processed record starts
with zero displacement and velocity.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from capaman_opt.errors import InputError
from capaman_opt.ground_motion.intensity import intensity, set_intensity
from capaman_opt.ground_motion.losses import component_losses
from capaman_opt.ground_motion.processing import ProcessingSettings, process
from capaman_opt.ground_motion.record import Record
from capaman_opt.quake.defaults import AGENCY_PROCESSING, DEFAULT_BAND, QUAKE_PROCESSING
from capaman_opt.quake.target import AXES, axis_peaks

# PEER names its verticals UP, -UP, DWN/DOWN, V, -V and VRT (the "-" is the file name's separator, not a sign)
_VERTICAL = re.compile(r"^-?(up|dwn|down|ud|v|vrt|vert|vertical|z|hnz?up)$", re.I)
_DOWN = re.compile(r"^(dwn|down)$", re.I)


@dataclass(frozen=True)
class RecordMotion:
    """Processed ground motion per mapped axis, in record time, SI.

    Attributes
    ----------
    t : (n,) record time from the window start (s).
    t0 : record time of the first sample (s), the window start.
    dt : sample step (s).
    axes : mapped axes in column order.
    accel, vel, disp : (n, m) ground acceleration (m/s^2), velocity (m/s), displacement (m).
    components : per mapped axis: file, component, units, sign, description, processed_by (the
        agency's processing the record came with, ``""`` for a raw record).
    settings : per mapped axis the processing record (``Ground.settings``).
    losses : per mapped axis the peaks before and after processing and what removed them
        (``losses.component_losses``).
    """

    t: np.ndarray
    t0: float
    dt: float
    axes: tuple[str, ...]
    accel: np.ndarray
    vel: np.ndarray
    disp: np.ndarray
    components: list[dict]
    settings: list[dict]
    losses: list[dict] = field(default_factory=list)

    def peaks(self) -> dict[str, dict[str, float]]:
        """Per axis: peak |disp| (m), |vel| (m/s), |accel| (m/s^2) in record units."""
        return axis_peaks(self.axes, self.disp, self.vel, self.accel)


def is_vertical(component: str) -> bool:
    """True for component names of a vertical channel (UP, -UP, DWN, V, VRT, ...; a CSV column's unit suffix
    such as ``UP_m/s^2`` or ``UP [g]`` is ignored)."""
    c = component.strip()
    return bool(_VERTICAL.match(c.replace(" ", "")) or _VERTICAL.match(re.split(r"[_\s\[(]", c)[0]))


def default_axes(components: Sequence[str]) -> list[str | None]:
    """The default axis of each component.

    One component: z if it is vertical (UP, DWN, ...), else x. Two or three: the
    horizontal ones take x then y in order, a vertical one takes z. More than three
    horizontal or two vertical components need explicit ``axes``.
    """
    out: list[str | None] = []
    horizontal = iter(("x", "y"))
    n_vertical = 0
    for c in components:
        if is_vertical(c):
            n_vertical += 1
            out.append("z")
        else:
            out.append(next(horizontal, None))
    if n_vertical > 1 or None in out:
        raise InputError(
            f"cannot map components {list(components)} by default (at most two horizontal and one "
            "vertical); give --axes, e.g. --axes x,y,z, with '-' to skip a component",
            key="axes",
        )
    return out


def parse_axes(spec: str | Sequence[str], n_components: int, components: Sequence[str] = ()) -> list[str | None]:
    """Parse ``"x,y,z"`` (or a list): one axis per component, ``-`` to skip one.

    Raises InputError for an unknown or repeated axis, or a count that differs from
    the number of components.
    """
    items = [s.strip() for s in spec.split(",")] if isinstance(spec, str) else [str(s).strip() for s in spec]
    out: list[str | None] = []
    for s in items:
        if s in ("-", "_", "skip"):
            out.append(None)
        elif s.lower() in AXES:
            out.append(s.lower())
        else:
            raise InputError(f"unknown axis {s!r}; expected x, y or z (or '-' to skip a component)", key="axes")
    named = [a for a in out if a is not None]
    if len(set(named)) != len(named):
        raise InputError(f"each axis may drive one component only, got {','.join(a or '-' for a in out)}", key="axes")
    if not named:
        raise InputError("no component is mapped to an axis", key="axes")
    comp = f" ({', '.join(components)})" if components else ""
    if len(out) > n_components:
        raise InputError(f"{len(out)} axes given but the records have {n_components} component(s){comp}", key="axes")
    if len(out) < n_components:
        raise InputError(
            f"{len(out)} axes given for {n_components} components{comp}; give one per component, '-' to skip one",
            key="axes",
        )
    return out


def quake_processing(user: dict | None, dt: float, processed: bool = False) -> ProcessingSettings:
    """Processing settings for the table: the defaults of the record's kind, then the user's.

    A record its agency already processed (``processed``: ``Record.processed_by`` is set, e.g.
    PEER NGA AT2, CSMIP/CGS V2) is kept as processed: every step is off but the integration
    (:data:`~capaman_opt.quake.defaults.AGENCY_PROCESSING`), and a key the user gives switches
    its step on. A raw record (a CSV without a processing note, another AT2) gets the package
    defaults and ``displacement_baseline_order = 6`` (PEER NGA practice; the displacement drives
    the crank range and stroke); unless the user sets ``bandpass_hz``, its band is
    0.1 .. min(25, 0.8 Nyquist) Hz, so a 50 Hz record (Nyquist 25 Hz) keeps a valid low-pass corner.
    """
    d = dict(AGENCY_PROCESSING if processed else QUAKE_PROCESSING)
    d.update(user or {})
    if "bandpass_hz" not in (user or {}) and not processed:
        d["bandpass_hz"] = (DEFAULT_BAND[0], min(DEFAULT_BAND[1], 0.4 / dt))
    return ProcessingSettings.from_dict(d)


def prepare(
    records: Sequence[Record],
    axes: Sequence[str | None] | str | None = None,
    processing: dict | None = None,
    window_s: tuple[float, float] | None = None,
) -> RecordMotion:
    """Process the record components and map them to translation axes of H.

    Parameters
    ----------
    records : the components, in order (e.g. the three of El Centro, or a V2 file's channels).
    axes : one axis (x, y, z) per component, None or '-' to skip; default :func:`default_axes`.
    processing : user processing settings (``ProcessingSettings`` field names); see
        :func:`quake_processing` for the defaults, which depend on each record's kind
        (kept as its agency processed it, or the raw chain).
    window_s : optional (start, end) record time (s) to keep before processing.

    Returns
    -------
    RecordMotion in record time. A component named DWN/DOWN is sign-flipped to
    positive up. Components are cut to the shortest one; they must share DT.
    """
    if not records:
        raise InputError("no record component given")
    used = _mapped(records, axes)
    dt = used[0][0].dt
    for r, _ in used[1:]:
        if abs(r.dt - dt) > 1e-9 * dt:
            raise InputError(
                f"{r.source}: component {r.component!r} has DT = {r.dt:g} s but {used[0][0].source} has "
                f"{dt:g} s; combined components must share their sample step"
            )
    i0, n = _window(min(r.n for r, _ in used), dt, window_s)
    t0 = i0 * dt
    acc, vel, disp, info, sets, losses = [], [], [], [], [], []
    for r, a in used:
        settings = quake_processing(processing, dt, processed=bool(r.processed_by))
        sign = -1.0 if (a == "z" and _DOWN.match(re.split(r"[_\s\[(]", r.component.strip())[0])) else 1.0
        raw = sign * np.asarray(r.accel[i0 : i0 + n], float)
        g = process(raw, dt, settings)
        losses.append({"file": r.source, "component": r.component, **component_losses(raw, dt, settings, g)})
        acc.append(g.accel)
        vel.append(g.vel)
        disp.append(g.disp)
        info.append(
            {
                "file": r.source,
                "component": r.component,
                "axis": a,
                "units": r.units,
                "sign": sign,
                "description": r.description,
                "processed_by": r.processed_by,
                "dt_s": r.dt,
                "npts": r.n,
            }
        )
        sets.append(g.settings)
    return RecordMotion(
        t=dt * np.arange(n),
        t0=t0,
        dt=dt,
        axes=tuple(a for _, a in used),
        accel=np.column_stack(acc),
        vel=np.column_stack(vel),
        disp=np.column_stack(disp),
        components=info,
        settings=sets,
        losses=losses,
    )


def _mapped(records: Sequence[Record], axes: Sequence[str | None] | str | None) -> list[tuple[Record, str]]:
    """The (record, axis) pairs of the mapped components, in order."""
    comps = [r.component or f"component {i + 1}" for i, r in enumerate(records)]
    if axes is None:
        mapping = default_axes(comps)
    elif isinstance(axes, str):
        mapping = parse_axes(axes, len(records), comps)
    else:
        mapping = parse_axes(list(a if a is not None else "-" for a in axes), len(records), comps)
    return [(r, a) for r, a in zip(records, mapping, strict=True) if a is not None]


def _window(n: int, dt: float, window_s: tuple[float, float] | None) -> tuple[int, int]:
    """(first sample, sample count) of the record window kept (the whole record by default)."""
    if window_s is None:
        return 0, n
    w0, w1 = float(window_s[0]), float(window_s[1])
    if not (math.isfinite(w0) and math.isfinite(w1) and 0 <= w0 < w1):
        raise InputError(f"expected [start, end] with 0 <= start < end (s), got {window_s}", key="record_window_s")
    i0 = int(math.ceil(w0 / dt - 1e-9))
    i1 = min(n, int(math.floor(w1 / dt + 1e-9)) + 1)
    if i1 - i0 < 8:
        raise InputError(
            f"[{w0:g}, {w1:g}] s keeps {max(i1 - i0, 0)} samples of a {n * dt:g} s record; need at least 8",
            key="record_window_s",
        )
    return i0, i1 - i0


def intensity_report(records: Sequence[Record], motion: RecordMotion) -> dict:
    """Arias intensity, D5-75, D5-95 and CAV of each mapped component, from the record as read (every sample
    of the file) and after processing (the checked window), and of the set (the larger horizontal's, as
    PEER lists them): the ``intensity`` entry of a check's report."""
    per, raw, done = [], [], []
    by_source = {(r.source, r.component): r for r in records}
    for j, (axis, c) in enumerate(zip(motion.axes, motion.components, strict=True)):
        rec = by_source.get((c["file"], c["component"]))
        as_read = intensity(rec.accel, rec.dt) if rec is not None else None
        processed = intensity(motion.accel[:, j], motion.dt)
        per.append({"file": c["file"], "component": c["component"], "axis": axis,
                    "as_read": as_read.to_dict() if as_read else None, "processed": processed.to_dict()})  # fmt: skip
        if as_read is not None:
            raw.append((axis, as_read))
        done.append((axis, processed))
    return {"components": per, "set": {"as_read": set_intensity(raw), "processed": set_intensity(done)},
            "set_rule": "each measure the larger horizontal component's (PEER's rule); the vertical's without one",
            "units": {"arias_mps": "m/s", "d5_75_s": "s", "d5_95_s": "s", "cav_mps": "m/s"}}  # fmt: skip
