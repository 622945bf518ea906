"""Defaults and tolerances of the earthquake reproduction, stated once.

- **Default limits** (:data:`DEFAULT_LIMITS`) apply only when a problem has no
  ``[limits]`` table; a ``[limits]`` table replaces them entirely.
"""

from __future__ import annotations

from typing import Any

from capaman_opt.limits import DEG, Limits

#: Limits used when a problem has no ``[limits]`` table. Crank range 45..135 deg and
#: stroke 0.04 m are MODEL.md's stated values (section 2). Torque 2 N m: about 2.5
#: times the paper's own example peak (0.81 N m, MODEL.md section 8), a small geared
#: motor's continuous rating. Speed 360 deg/s (60 rpm at the crank), twice the
#: example's peak crank rate (180 deg/s). Cone 30 deg: a common ball-joint cone half
#: angle. DK margin 1e-3 and force-system condition 1e4: the package defaults.
DEFAULT_LIMITS = Limits(
    torque=2.0,
    speed=360.0 * DEG,
    alpha_min=45.0 * DEG,
    alpha_max=135.0 * DEG,
    stroke=0.04,
    cone=30.0 * DEG,
    dk_margin=1e-3,
    cond_max=1e4,
    defaulted=frozenset(("torque", "speed", "alpha_min", "alpha_max", "stroke", "cone", "dk_margin", "cond_max")),
)
#: Bound on the condition number of the 3x3 translation-IK Jacobian d(x, y, z)/d(alpha):
#: beyond it the motion is too close to the alpha = 90 deg singularity to be trusted.
IK_COND_MAX = 1e3
#: IK residual that counts as converged (m): the exported table's DK equals the target to this.
IK_TOL = 1e-10
#: Relative tolerance of the scale bisections: the result L* is feasible and
#: L* (1 + SCALE_TOL) was found infeasible (monotone verdicts assumed).
SCALE_TOL = 1e-3
L_RANGE = (1e-4, 10.0)  # length scales tried by max_length_scale
T_RANGE = (1e-3, 100.0)  # time scales tried by min_time_scale
IK_CHUNK = 256  # samples per Model.inverse call in check()
MAX_IK_FAILURES = 256  # failed IK samples after which check() stops (each costs a full Newton budget)
# Processing defaults for the table: the displacement baseline is on (also the package
# default now), since the displacement drives the crank range and stroke: without it
# El Centro UP drifts by 0.2 m; with it its correlation with PEER's DT2 is 0.96.
QUAKE_PROCESSING: dict[str, Any] = {"displacement_baseline_order": 6}
DEFAULT_BAND = (0.1, 25.0)  # Hz: the band unless the user sets bandpass_hz (low-pass capped at 0.8 Nyquist)
#: The IK must reproduce the target displacement to this (m): the "ik" limit's bound.
IK_RESIDUAL_MAX = 1e-9
