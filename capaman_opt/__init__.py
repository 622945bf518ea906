"""capaman_opt: inverse dynamics, optimal crank timing and earthquake reproduction for CaPaMan.

The model follows MODEL.md (frames, signs, units): SI and radians inside,
degrees and named units only at the edges (problem files, CLI, exports).
"""

from __future__ import annotations

__version__ = "0.1.0"

from capaman_opt.errors import CapamanError, InfeasibleError, InputError, SolverError
from capaman_opt.limits import LimitCheck, Limits, check
from capaman_opt.model import Evaluation, IKResult, Model
from capaman_opt.model.params import Load, Payload, Robot
from capaman_opt.motion import Cubic, Quintic, Sine, Table, Trajectory

__all__ = [
    "CapamanError",
    "Cubic",
    "Evaluation",
    "IKResult",
    "InfeasibleError",
    "InputError",
    "LimitCheck",
    "Limits",
    "Load",
    "Model",
    "Payload",
    "Quintic",
    "Robot",
    "SolverError",
    "Sine",
    "Table",
    "Trajectory",
    "__version__",
    "check",
]
