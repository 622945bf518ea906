"""capaman_opt: inverse dynamics, optimal crank timing and earthquake reproduction for CaPaMan.

The model follows MODEL.md (frames, signs, units): SI and radians inside,
degrees and named units only at the edges (problem files, CLI, exports).

The names below are imported on first use (PEP 562), so that ``capaman-opt --help``
and ``--version`` start without loading CasADi, SciPy or matplotlib.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

_EXPORTS = {
    "CapamanError": "capaman_opt.errors",
    "InfeasibleError": "capaman_opt.errors",
    "InputError": "capaman_opt.errors",
    "SolverError": "capaman_opt.errors",
    "LimitCheck": "capaman_opt.limits",
    "Limits": "capaman_opt.limits",
    "check": "capaman_opt.limits",
    "Evaluation": "capaman_opt.model.model",
    "IKResult": "capaman_opt.model.model",
    "Model": "capaman_opt.model.model",
    "Cubic": "capaman_opt.motion",
    "Quintic": "capaman_opt.motion",
    "Sine": "capaman_opt.motion",
    "Table": "capaman_opt.motion",
    "Trajectory": "capaman_opt.motion",
    "Motion": "capaman_opt.motion",
    "Load": "capaman_opt.model.params",
    "Payload": "capaman_opt.model.params",
    "Robot": "capaman_opt.model.params",
}

__all__ = [*sorted(_EXPORTS), "__version__"]

if TYPE_CHECKING:  # pragma: no cover - for type checkers and IDEs
    from capaman_opt.errors import CapamanError, InfeasibleError, InputError, SolverError  # noqa: F401
    from capaman_opt.limits import LimitCheck, Limits, check  # noqa: F401
    from capaman_opt.model.model import Evaluation, IKResult, Model  # noqa: F401
    from capaman_opt.model.params import Load, Payload, Robot  # noqa: F401
    from capaman_opt.motion import Cubic, Motion, Quintic, Sine, Table, Trajectory  # noqa: F401


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'capaman_opt' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_EXPORTS])
