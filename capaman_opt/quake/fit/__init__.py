"""Best feasible reproduction of an earthquake target: an optimal-control fit (CasADi/IPOPT).

When the full record cannot be played within the motors' and joints' limits, ``fit``
finds the crank motion whose platform acceleration tracks the target best, with the
displacement drift bounded, subject to every limit of ``limits.Limits``.

Transcription (MODEL.md section 10: the machine is open-loop unstable, so torques are
never integrated forward; they are outputs of the inverse dynamics):

- a uniform control grid of step ``h = k dt`` (``dt`` the target's step, ``k`` integer);
- state per node: crank angle, rate and acceleration (alpha, alpha_dot, alpha_ddot);
  control per interval: a constant crank jerk. The triple integrator is integrated
  exactly between nodes (equality constraints), so the motion between nodes is an
  exact cubic (``nodes.NodeMotion``, a ``motion.Motion``) and the dense check
  evaluates exactly what the table will play;
- the tracking cost is evaluated at every target sample (nodes and, for ``k > 1``,
  the samples between them); platform acceleration of H is the second time
  derivative of the closed-form DK by AD (``kernel``);
- the limits are imposed at the nodes, backed off by ``backoff_rel`` so that the
  motion between nodes stays within the package's 0.1 % tolerance, then verified
  with ``limits.check`` on a dense evaluation (never claimed, always checked; ``result``);
- long records are solved in overlapping windows (``solve``); one NLP per window
  length (``window``, through ``capaman_opt.nlp``) is reused for every window.

The condition-number guard (``cond_max``) is not smooth and is not an NLP constraint;
it is verified densely like every other limit.

The drift bound applies to every translation axis (an unmapped one is tracked at home,
at rest, with ``unmapped_weight``): within it, the fit may shift the platform slowly
when that buys acceleration, e.g. raise it towards alpha = 90 deg, where the static
torque is lower. Tighten ``drift_bound_m`` or raise ``disp_weight`` to keep it centred.

Modules: ``settings`` (FitSettings), ``nodes`` (the node motion), ``kernel`` (per-node
cost and constraints), ``window`` (the NLP of a window, its bounds), ``solve`` (the
driver), ``result`` (dense check, fidelity, status).
"""

from __future__ import annotations

from capaman_opt.quake.fit.kernel import build_counts
from capaman_opt.quake.fit.nodes import NodeMotion
from capaman_opt.quake.fit.result import STATUSES, FitResult, spectrum_periods
from capaman_opt.quake.fit.settings import FitSettings
from capaman_opt.quake.fit.solve import fit

__all__ = ["STATUSES", "FitResult", "FitSettings", "NodeMotion", "build_counts", "fit", "spectrum_periods"]
