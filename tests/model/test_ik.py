"""The compiled IK gives the numbers of CasADi's virtual machine; independent sequences in one call;
failures reported; the closed-form 3x3 condition number against LAPACK's SVD."""

from __future__ import annotations

import math

import numpy as np
import pytest

from capaman_opt import Model
from capaman_opt.model.model import condition_3x3

DEG = math.pi / 180.0
HOME = np.full(3, 69.0 * DEG)


@pytest.fixture(scope="module")
def model() -> Model:
    return Model()


def _ray_target(model: Model, n: int = 300) -> np.ndarray:
    p0 = model.direct(HOME)["pose"][0, :3]
    tgt = np.tile(p0, (n, 1))
    s = np.linspace(0.0, 6.0, n)
    tgt[:, 0] += 0.02 * np.sin(2.1 * s)
    tgt[:, 1] += 0.008 * np.sin(1.3 * s)
    tgt[:, 2] -= 0.003 * np.sin(0.7 * s)
    return tgt


# ---------------------------------------------------------------- the compiled IK
def test_compiled_ik_matches_the_virtual_machine(model: Model) -> None:
    tgt = _ray_target(model)
    fast, vm = model.inverse(tgt, alpha0=HOME), Model(compiled=False).inverse(tgt, alpha0=HOME)
    assert fast.converged.all() and vm.converged.all()
    np.testing.assert_allclose(fast.alpha, vm.alpha, rtol=0, atol=1e-13)
    np.testing.assert_allclose(fast.cond, vm.cond, rtol=1e-12)
    # and the angles reproduce the target through the direct kinematics
    np.testing.assert_allclose(model.direct(fast.alpha)["pose"][:, :3], tgt, rtol=0, atol=1e-11)


def test_independent_sequences_in_one_call(model: Model) -> None:
    """``starts``: each sequence warm-started from its own guess, as if solved alone."""
    a, b = _ray_target(model, 40), _ray_target(model, 25)[::-1]
    g1, g2 = HOME, HOME + 0.02
    both = model.inverse(np.vstack([a, b]), alpha0=np.vstack([g1, g2]), starts=np.array([0, 40]))
    np.testing.assert_array_equal(both.alpha[:40], model.inverse(a, alpha0=g1).alpha)
    np.testing.assert_array_equal(both.alpha[40:], model.inverse(b, alpha0=g2).alpha)


def test_ik_failure_is_reported_not_hidden(model: Model) -> None:
    tgt = _ray_target(model, 50)
    tgt[30:, 0] += 0.5  # far out of the workspace
    r = model.inverse(tgt, alpha0=HOME)
    assert r.converged[:30].all() and not r.converged[30:].any()
    assert np.all(r.residual[30:] > 1e-6)


def test_closed_form_condition_number_matches_the_svd() -> None:
    rng = np.random.default_rng(4)
    u, _, vt = np.linalg.svd(rng.normal(size=(500, 3, 3)))
    s = np.column_stack([np.ones(500), rng.uniform(0.1, 1, 500), np.geomspace(1, 1e-6, 500)])
    m = np.einsum("nij,nj,njk->nik", u, s, vt)
    ref = np.linalg.cond(m)
    np.testing.assert_allclose(condition_3x3(m.reshape(-1, 9)), ref, rtol=1e-8)
    assert np.isinf(condition_3x3(np.zeros((1, 9))))[0] and np.isinf(condition_3x3(np.full((1, 9), np.nan)))[0]
