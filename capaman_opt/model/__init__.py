"""The model: parameters, closed-form kinematics, the paper's inverse dynamics, and ``Model``.

``params`` holds the robot, payload and load (frozen dataclasses, SI); ``kinematics``
and ``dynamics`` build the CasADi expressions of one sample (MODEL.md sections 3-7);
``model.Model`` turns them into CasADi Functions, built once per parameter set and
mapped over trajectories.
"""

from __future__ import annotations

from capaman_opt.model.model import Evaluation, IKResult, Model
from capaman_opt.model.params import Load, Payload, Robot

__all__ = ["Evaluation", "IKResult", "Load", "Model", "Payload", "Robot"]
