"""Exports: crank tables (CSV) and their records (JSON), written atomically.

Column names carry their units (MODEL.md: degrees and named units only at the
edges). Every file is written to a temporary name in the target folder and
renamed into place, so a crash never leaves a half-written table; no NaN or
infinity is ever written.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import platform
import tempfile
from collections.abc import Callable, Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import orjson

from capaman_opt.errors import CapamanError
from capaman_opt.model.model import Evaluation

K = (1, 2, 3)
# The columns of the model issue's contract, in order; more may follow.
TRAJECTORY_COLUMNS = (
    ["t_s"]
    + [f"alpha{k}_deg" for k in K]
    + [f"alphadot{k}_degps" for k in K]
    + [f"alphaddot{k}_degps2" for k in K]
    + [f"tau{k}_Nm" for k in K]
    + [f"tauP{k}_Nm" for k in K]
    + [f"tauM{k}_Nm" for k in K]
    + ["x_m", "y_m", "z_m", "theta_deg", "phi_deg", "psi_deg"]
    + [f"s{k}_m" for k in K]
)


def trajectory_columns(ev: Evaluation) -> dict[str, np.ndarray]:
    """The exported columns of an evaluation, by name, in export units.

    Returns
    -------
    dict name -> (N,) array, in the order of ``TRAJECTORY_COLUMNS``, followed by
    extra columns (platform velocities and accelerations, cone angle).
    """
    deg = np.degrees
    tr = ev.traj
    cols: dict[str, np.ndarray] = {"t_s": ev.t}
    for k in range(3):
        cols[f"alpha{k + 1}_deg"] = deg(tr.alpha[:, k])
    for k in range(3):
        cols[f"alphadot{k + 1}_degps"] = deg(tr.alpha_dot[:, k])
    for k in range(3):
        cols[f"alphaddot{k + 1}_degps2"] = deg(tr.alpha_ddot[:, k])
    for name, arr in (("tau", ev.tau), ("tauP", ev.tau_P), ("tauM", ev.tau_M)):
        for k in range(3):
            cols[f"{name}{k + 1}_Nm"] = arr[:, k]
    for i, n in enumerate(("x_m", "y_m", "z_m")):
        cols[n] = ev.pose[:, i]
    for i, n in enumerate(("theta_deg", "phi_deg", "psi_deg")):
        cols[n] = deg(ev.pose[:, 3 + i])
    for k in range(3):
        cols[f"s{k + 1}_m"] = ev.s[:, k]
    # Extras beyond the contract: platform rates, useful to whoever checks a table.
    for i, n in enumerate(("xdot_mps", "ydot_mps", "zdot_mps")):
        cols[n] = ev.pose_dot[:, i]
    for i, n in enumerate(("thetadot_degps", "phidot_degps", "psidot_degps")):
        cols[n] = deg(ev.pose_dot[:, 3 + i])
    for i, n in enumerate(("xddot_mps2", "yddot_mps2", "zddot_mps2")):
        cols[n] = ev.pose_ddot[:, i]
    cols["cone_deg"] = deg(ev.cone)
    return cols


@contextlib.contextmanager
def atomic_open(path: Path, mode: str = "w") -> Iterator[io.IOBase]:
    """Open a temporary file beside ``path``; rename it over ``path`` only on success."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; a table is for others to read too
    try:
        with os.fdopen(fd, mode, newline="" if "b" not in mode else None) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def write_csv(path: Path, columns: dict[str, np.ndarray], blank_nan: tuple[str, ...] = ()) -> None:
    """Write named columns as CSV, each value's shortest decimal that reads back to the same float64.

    Parameters
    ----------
    path : target file (replaced atomically).
    columns : name -> (N,) array; all of the same length.
    blank_nan : columns where NaN means "no value" and is written as an empty
        field; a non-finite value anywhere else is an error (never exported).
    """
    names = list(columns)
    data = np.column_stack([np.asarray(columns[n], dtype=float) for n in names])
    bad = ~np.isfinite(data)
    for j, n in enumerate(names):
        if n in blank_nan:
            bad[:, j] &= ~np.isnan(data[:, j])
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise CapamanError(f"refusing to export a non-finite value: column {names[j]}, row {i + 1}")
    with atomic_open(path, "wb") as fh:
        fh.write((",".join(names) + "\n").encode())
        for start in range(0, len(data), _CSV_CHUNK_ROWS):
            fh.write(_csv_rows(data[start : start + _CSV_CHUNK_ROWS]))


_CSV_CHUNK_ROWS = 4096  # rows formatted per write: bounded memory on long tables, few write calls


def _csv_rows(block: np.ndarray) -> bytes:
    """CSV lines of a (n, m) float64 block: each value's shortest round-trip decimal, NaN as an empty field.

    orjson formats the block (Ryu's shortest round trip, as ``repr`` but in 0.05 us a value instead
    of 0.8 us: a 1 kHz table of a 40 s record has 1.6 M values); its ``[[a,b],[c,d]]`` becomes
    ``a,b\nc,d\n``. The text of a value may differ from ``repr``'s (``1e-7`` for ``1e-07``,
    ``0.000025`` for ``2.5e-05``): it reads back to the same float. NaN comes out as ``null``: only
    the blank-NaN columns can hold one here (``write_csv`` refused the others), and no number's
    text contains ``null``, so blanking the text is the same as blanking the values.
    """
    if block.size == 0:
        return b"\n" * block.shape[0]
    text = orjson.dumps(np.ascontiguousarray(block, dtype=np.float64), option=orjson.OPT_SERIALIZE_NUMPY)
    body = text[2:-2].replace(b"],[", b"\n") + b"\n"
    return body.replace(b"null", b"") if b"null" in body else body


def write_json(path: Path, obj: Any) -> None:
    """Write JSON atomically; NaN/inf are refused (strict JSON)."""
    text = json.dumps(_clean(obj), indent=2, allow_nan=False)
    with atomic_open(path) as fh:
        fh.write(text + "\n")


def write_bytes(path: Path, data: bytes) -> None:
    """Write bytes (a PNG drawn beforehand, say) atomically."""
    with atomic_open(path, "wb") as fh:
        fh.write(data)


def save_figure(path: Path, draw: Callable[[], Any], dpi: float = 110) -> None:
    """Render the matplotlib figure made by ``draw()`` to PNG atomically (``plots.png_bytes``: the one PNG
    writer), then close it (a pyplot figure; a bare ``Figure`` has nothing to close)."""
    import sys

    import matplotlib

    matplotlib.use("Agg")
    from capaman_opt.plots import png_bytes

    fig = draw()
    try:
        write_bytes(path, png_bytes(fig, dpi))
    finally:
        # Only a pyplot figure needs closing, and pyplot is then loaded: importing it for a bare
        # Figure would cost a quarter of a second of start-up.
        plt = sys.modules.get("matplotlib.pyplot")
        if plt is not None:
            plt.close(fig)


def versions() -> dict[str, str]:
    """Versions of the package, CasADi, NumPy and Python, and the time of the run."""
    import casadi

    from capaman_opt import __version__

    return {
        "capaman_opt": __version__,
        "casadi": casadi.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
        "created_utc": datetime.now(UTC).isoformat(timespec="seconds"),
    }


def peaks(columns: dict[str, np.ndarray]) -> dict[str, dict[str, float]]:
    """Per column: max, min, the largest |value| and its time (``t_s`` column)."""
    t = columns["t_s"]
    out = {}
    for n, v in columns.items():
        if n == "t_s":
            continue
        v = np.asarray(v, float)
        finite = np.isfinite(v)
        if not finite.any():
            continue
        vv = np.where(finite, v, 0.0)
        i = int(np.argmax(np.abs(vv)))
        out[n] = {
            "max": float(np.max(v[finite])),
            "min": float(np.min(v[finite])),
            "peak_abs": abs(float(vv[i])),
            "t_s": float(t[i]),
        }
    return out


def _clean(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, np.ndarray):
        return _clean(x.tolist())
    if isinstance(x, (np.floating, float)):
        f = float(x)
        if not math.isfinite(f):
            return None if math.isnan(f) else ("inf" if f > 0 else "-inf")
        return f
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.bool_,)):
        return bool(x)
    if isinstance(x, Path):
        return str(x)
    return x
