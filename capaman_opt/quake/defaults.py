"""Defaults and tolerances of the earthquake reproduction, stated once.

- **Default limits** (:data:`DEFAULT_LIMITS`): ``limits.DEFAULTS``, the one policy of every
  verb; a ``[limits]`` table sets the keys it gives and these stand for the rest.
"""

from __future__ import annotations

from typing import Any

from capaman_opt.limits import Limits

#: The package's default limits (``limits.DEFAULTS``), for runs without a problem file.
DEFAULT_LIMITS = Limits.resolved(None)
#: Bound on the condition number of the 3x3 translation-IK Jacobian d(x, y, z)/d(alpha):
#: beyond it the motion is too close to the alpha = 90 deg singularity to be trusted.
IK_COND_MAX = 1e3
#: The approach to an unreachable span (``feasibility.approach_windows``): the reachable samples next to
#: it whose IK condition number exceeds this times its value at home. There the IK amplifies the target's
#: rates at least twice as much as at home in some direction (alpha_dot = J^-1 v), and more on each
#: sample nearer the fold, where the accelerations (J^-1 (a - Jdot alpha_dot)) grow as the square: the
#: demand there is the fold's, not the record's. On problems/quake_oak_out_of_reach.toml it leaves out
#: 20 samples (0.024 s) each side of the span, where the torque rises from 2 to 147 N m.
APPROACH_COND_RATIO = 2.0
#: IK residual that counts as converged (m): the exported table's DK equals the target to this.
IK_TOL = 1e-10
#: Relative tolerance of the scale bisections: the result L* is feasible and
#: L* (1 + SCALE_TOL) was found infeasible (monotone verdicts assumed).
SCALE_TOL = 1e-3
L_RANGE = (1e-4, 10.0)  # length scales tried by max_length_scale
T_RANGE = (1e-3, 100.0)  # time scales tried by min_time_scale
IK_CHUNK = 256  # samples per Model.inverse call in check()
MAX_IK_FAILURES = 256  # failed IK samples after which check() stops (each costs a full Newton budget)
# Processing defaults for the table (raw records): the displacement baseline is on (also the package
# default now), since the displacement drives the crank range and stroke: without it
# El Centro UP drifts by 0.2 m; with it its correlation with PEER's DT2 is 0.96.
QUAKE_PROCESSING: dict[str, Any] = {"displacement_baseline_order": 6}
#: Processing of a record its agency already processed (PEER NGA AT2, CSMIP/CGS V2, a CSV with a
#: processing note): none but the trapezoid integration the table needs, since the agency filtered and
#: baseline-corrected it with corners chosen per record. Measured on PEER's download: it reproduces
#: PEER's own DT2 (correlation >= 0.99999, peak within 0.1 %) where the raw chain gave 0.963 and 0.946
#: on El Centro #6 140 and UP and removed 9.9 % and 12 % of their PGA. A [processing] key the user
#: gives switches its step on (e.g. bandpass_hz alone filters and nothing else).
AGENCY_PROCESSING: dict[str, Any] = {
    "demean": False, "baseline_order": None, "taper_fraction": 0.0, "bandpass_hz": None,
    "displacement_baseline_order": None,
}  # fmt: skip
DEFAULT_BAND = (0.1, 25.0)  # Hz: the band unless the user sets bandpass_hz (low-pass capped at 0.8 Nyquist)
#: The IK must reproduce the target displacement to this (m): the "ik" limit's bound.
IK_RESIDUAL_MAX = 1e-9
