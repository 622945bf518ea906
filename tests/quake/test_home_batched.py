"""The batched, cached home search gives the rays solved one at a time, and reuses what it solved."""

from __future__ import annotations

import math

import numpy as np
import pytest

from capaman_opt import Model
from capaman_opt import quake as q
from capaman_opt.limits import Limits
from capaman_opt.quake import home

DEG = math.pi / 180.0


@pytest.fixture(scope="module")
def model() -> Model:
    return Model()


# ---------------------------------------------------------------- the home pose
def test_batched_rooms_equal_one_ray_at_a_time(model: Model) -> None:
    lim = q.DEFAULT_LIMITS
    rays = [home.Ray(tuple(np.full(3, a * DEG)), ax, sg) for a in (58.0, 66.5) for ax in "xyz" for sg in (1.0, -1.0)]
    together = home._ray_rooms(model, lim, rays, home.IK_COND_MAX)
    alone = [home._ray_rooms(model, lim, [r], home.IK_COND_MAX)[0] for r in rays]
    np.testing.assert_array_equal(together, alone)
    assert np.all(together > 0)


def test_home_choice_is_cached(model: Model, monkeypatch: pytest.MonkeyPatch) -> None:
    lim = Limits(**{**vars(q.DEFAULT_LIMITS), "stroke": 0.037})  # limits of their own: a cold cache
    first = q.choose_home(model, lim, ["x", "z"], {"x": 0.1, "z": 0.03})
    calls: list[int] = []
    orig = Model.inverse
    monkeypatch.setattr(Model, "inverse", lambda self, *a, **k: calls.append(1) or orig(self, *a, **k))
    again = q.choose_home(model, lim, ["x", "z"], {"x": 0.1, "z": 0.03})
    assert calls == [] and again.room == first.room
    np.testing.assert_array_equal(again.alpha, first.alpha)
