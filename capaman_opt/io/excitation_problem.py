"""The problem-file reader of ``capaman-opt optimise`` for ``[objective] kind = "excitation"``.

``[excitation]`` (every key optional): ``period_s`` (T, default 5), ``harmonics`` (L per crank,
default 4), ``periods`` (in the exported table, default 1), ``grid_points`` (NLP samples per
period, default 60), ``starts`` (default 3), ``max_iter`` (IPOPT iterations per start, default 60),
``seed`` (of the starts, default 0). Limits from ``[limits]`` (the crank range should be set).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from capaman_opt.io.problem_file import Problem

if TYPE_CHECKING:  # the excitation module pulls in scipy.signal (half a second): loaded only for an excitation
    from capaman_opt.playback.excitation import ExcitationSpec

EXCITATION_KEYS = ("period_s", "harmonics", "periods", "grid_points", "starts", "max_iter", "seed")


def is_excitation(problem: Problem) -> bool:
    """True when the problem asks for an excitation motion (``[objective] kind = "excitation"``)."""
    ob = problem.raw.get("objective")
    return isinstance(ob, dict) and ob.get("kind") == "excitation"


def read_spec(problem: Problem) -> ExcitationSpec:
    """The ``[excitation]`` settings (defaults for what is absent). Errors name file, line and key."""
    from capaman_opt.playback.excitation import ExcitationSpec

    ob = problem.section("objective")
    ob.expect(("kind",))
    for name in ("path", "timing", "motion"):
        if problem.has(name):
            raise problem.source.error(name, None, 'not used by kind = "excitation" (the motion is a Fourier series '
                                       "chosen by the optimiser; see [excitation])")  # fmt: skip
    sec = problem.section("excitation")
    sec.expect(EXCITATION_KEYS)
    d = ExcitationSpec()
    spec = ExcitationSpec(
        period_s=sec.number("period_s", d.period_s, positive=True),
        harmonics=sec.number("harmonics", d.harmonics, integer=True, lo=1, hi=20),
        periods=sec.number("periods", d.periods, integer=True, lo=1),
        grid_points=sec.number("grid_points", d.grid_points, integer=True, lo=8),
        starts=sec.number("starts", d.starts, integer=True, lo=1, hi=50),
        max_iter=sec.number("max_iter", d.max_iter, integer=True, lo=1),
        seed=sec.number("seed", d.seed, integer=True, lo=0),
    )
    sec.finish()
    if spec.grid_points < 4 * spec.harmonics:
        raise sec.error("grid_points", f"expected at least 4 samples per period of the highest harmonic "
                        f"({4 * spec.harmonics}), got {spec.grid_points}")  # fmt: skip
    return spec
