"""The one meaning of a limit: per-sample margins, sides as data, the motor line, sentences.

Reference values are worked out by hand from the definitions of MODEL.md section 9.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from capaman_opt.errors import InputError
from capaman_opt.limits import (
    DEFAULTS,
    KINDS,
    MAX,
    MIN,
    Limits,
    sample_margins,
    sentence,
    torque_bound,
    within,
    worst,
)

DEG = math.pi / 180


def _alpha(deg_rows: list[list[float]]) -> np.ndarray:
    return np.radians(np.array(deg_rows, float))


def test_torque_margin_per_sample_and_worst() -> None:
    t = np.array([0.0, 0.1, 0.2])
    tau = np.array([[1.0, -2.5, 0.0], [0.5, 1.0, 0.0], [-1.9, 0.0, 0.0]])
    ms = sample_margins(Limits(torque=2.0), t, tau=tau)
    assert [(m.name, m.crank, m.side) for m in ms] == [("torque", k, MAX) for k in (1, 2, 3)]
    np.testing.assert_allclose(ms[1].rel, [(2 - 2.5) / 2, (2 - 1) / 2, 1.0])
    assert ms[1].exceeded().tolist() == [True, False, False]
    checks = worst(ms)
    c2 = checks[1]
    assert (c2.peak, c2.limit, c2.t_s, c2.index, c2.ok) == (2.5, 2.0, 0.0, 0, False)
    assert checks[0].peak == pytest.approx(1.9) and checks[0].t_s == pytest.approx(0.2)


def test_crank_range_keeps_the_nearer_side_as_data() -> None:
    lim = Limits(alpha_min=45 * DEG, alpha_max=135 * DEG)
    t = np.array([0.0, 1.0])
    alpha = _alpha([[44.0, 90.0, 90.0], [100.0, 134.0, 90.0]])
    checks = worst(sample_margins(lim, t, alpha=alpha))
    # crank 3 at 90 deg: 45 deg from either bound, relatively nearer the larger one (45/135 < 45/45)
    assert [(c.crank, c.side) for c in checks] == [(1, MIN), (2, MAX), (3, MAX)]
    c1, c2 = checks[0], checks[1]
    assert c1.peak == pytest.approx(44.0) and c1.limit == pytest.approx(45.0)
    assert c1.margin == pytest.approx(-1.0) and c1.margin_rel == pytest.approx(-1 / 45)
    assert c1.key == "alpha_min_deg" and c2.key == "alpha_max_deg"
    assert c1.label == "angle of crank 1 (min)" and c1.words == "angle of crank 1"
    assert c2.margin == pytest.approx(1.0) and c2.ok


def test_lower_bound_margin_and_ik_limits() -> None:
    t = np.arange(4.0)
    dk = np.array([[0.5, 0.2], [0.0005, 0.3], [0.01, 0.01], [0.002, 0.9]])
    res = np.array([1e-12, np.nan, 5e-9, 1e-10])
    ms = sample_margins(Limits(), t, dk_margin=dk, ik_residual=res, ik_residual_max=1e-9, ik_cond=np.ones(4))
    names = [m.name for m in ms]
    assert names == ["dk_margin", "ik"]  # ik_cond has no bound given: not checked
    dkm = ms[0]
    assert dkm.side == MIN
    np.testing.assert_allclose(dkm.value, [0.2, 0.0005, 0.01, 0.002])
    assert dkm.exceeded().tolist() == [False, True, False, False]
    ik = ms[1]
    assert ik.exceeded().tolist() == [False, True, True, False]  # a failed solve (NaN) counts as exceeded


def test_motor_line_and_torque_bound() -> None:
    lim = Limits(torque=1.5, stall_torque=2.0, no_load_speed=4.0)
    # at rest the torque limit binds; at half the no-load speed the line allows 1 N m; beyond it, nothing
    np.testing.assert_allclose(torque_bound(lim, np.array([0.0, 2.0, -2.0, 5.0])), [1.5, 1.0, 1.0, -0.5])
    t = np.array([0.0, 1.0])
    tau = np.array([[1.0, 0, 0], [0.9, 0, 0]])
    ad = np.array([[2.0, 0, 0], [2.0, 0, 0]])
    line = [m for m in sample_margins(lim, t, tau=tau, alpha_dot=ad) if m.name == "torque_speed" and m.crank == 1][0]
    np.testing.assert_allclose(line.value, [1.0 / 2 + 2.0 / 4, 0.9 / 2 + 2.0 / 4])
    assert within(lim, t, tau=tau, alpha_dot=ad).tolist() == [True, True]
    # x1.05: 1.05/2 + 2/4 = 1.025 > 1 at the first sample, 0.945/2 + 2/4 = 0.9725 at the second
    assert within(lim, t, tau=tau * 1.05, alpha_dot=ad).tolist() == [False, True]


def test_every_kind_has_words_unit_and_a_key() -> None:
    for name, kind in KINDS.items():
        assert kind.words and kind.keys, name
        assert set(kind.keys) <= {MAX, MIN}


def test_sentences() -> None:
    t = np.array([0.0, 4.31])
    tau = np.array([[0.0, 0.0, 0.0], [0.0, 2.36, 0.0]])
    c = worst(sample_margins(Limits(torque=2.0), t, tau=tau))[1]
    assert sentence(c, "at t = 4.31 s") == "torque of crank 2 exceeds 2 N m by 18 % (peak 2.36 N m) at t = 4.31 s"
    lim = Limits(alpha_min=45 * DEG, alpha_max=110 * DEG)
    lo = worst(sample_margins(lim, t[:1], alpha=_alpha([[44.2, 90, 90]])))[0]
    assert sentence(lo, "at t = 1.2 s") == "angle of crank 1 goes below 45 deg (to 44.2 deg) at t = 1.2 s"
    hi = worst(sample_margins(lim, t[:1], alpha=_alpha([[120, 90, 90]])))[0]
    assert (
        sentence(hi, "at waypoint 2", against_key=True)
        == "angle of crank 1 is 120 deg at waypoint 2, beyond alpha_max_deg = 110 deg"
    )
    dk = worst(sample_margins(Limits(), t[:1], dk_margin=np.array([0.0004])))[0]
    assert sentence(dk, "at t = 3 s") == "direct-kinematics validity margin falls to 0.0004 (needs >= 0.001) at t = 3 s"


def test_limits_errors_name_their_key_as_data() -> None:
    with pytest.raises(InputError) as e:
        Limits(torque=-1.0)
    assert (e.value.table, e.value.key) == ("limits", "torque_Nm")
    assert str(e.value) == "[limits] torque_Nm: expected a positive bound, got -1.0"
    located = e.value.located(file="p.toml", line=7)
    assert str(located) == "p.toml:7: [limits] torque_Nm: expected a positive bound, got -1.0"


def test_resolved_limits_keep_what_is_given_and_default_the_rest() -> None:
    lim = Limits.resolved({"torque_Nm": 1.2, "speed_degps": 200})
    assert lim.torque == 1.2 and lim.source("torque") == "problem"
    assert lim.speed == pytest.approx(200 * math.pi / 180) and lim.source("speed") == "problem"
    # the crank range, the stroke and the structural limits stand at the package's defaults
    for name in ("alpha_min", "alpha_max", "stroke", "cone", "dk_margin", "cond_max"):
        assert getattr(lim, name) == DEFAULTS[name] and lim.source(name) == "default"
    assert lim.given == {"torque", "speed"}
    assert Limits.resolved(None).given == frozenset() and Limits.resolved(None).bounds() == {
        n: DEFAULTS.get(n) for n in Limits().bounds()
    }
    assert Limits.resolved(lim) == lim and Limits.resolved(lim).defaulted == lim.defaulted
    with pytest.raises(InputError) as e:  # a given bound against a default one: named as data
        Limits.resolved({"alpha_min_deg": 140})
    assert e.value.key == "alpha_min_deg"
