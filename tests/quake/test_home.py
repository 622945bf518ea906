"""Home poses at, beyond or too near the alpha = 90 deg singularity are refused unless asked for.

References are independent of the code under test: MODEL.md section 6 (the singularity is at
alpha = 90 deg, where dz_k/dalpha_k = b_k cos alpha_k vanishes) and the 2-norm condition number
of the translation Jacobian d(x, y, z)/d(alpha) by central finite differences of ``Model.direct``
and NumPy's SVD.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from testdata import RECORDS

from capaman_opt import Model
from capaman_opt.cli import main
from capaman_opt.errors import InputError
from capaman_opt.io import quake_problem
from capaman_opt.quake.defaults import IK_COND_MAX

REC = RECORDS / "RSN6_IMPVALL.I_I-ELC180.AT2"


@pytest.fixture(scope="module")
def model() -> Model:
    return Model()


def fd_condition(model: Model, alpha_deg: float) -> float:
    """cond(d(x, y, z)/d(alpha)) at the level pose, by central differences (step 1e-7 rad) and the SVD."""
    a0 = np.full(3, math.radians(alpha_deg))
    h = 1e-7
    jac = np.empty((3, 3))
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        jac[:, k] = (model.direct(a0 + e)["pose"][0, :3] - model.direct(a0 - e)["pose"][0, :3]) / (2 * h)
    s = np.linalg.svd(jac, compute_uv=False)
    return float(s[0] / s[-1])


def problem(tmp_path: Path, home: str, *extra: str) -> Path:
    p = tmp_path / "p.toml"
    lines = ['name = "home"', "[quake]", f'records = ["{REC}"]', 'axes = "x"', "length_scale = 0.1",
             'record_window_s = [0.0, 4.0]', "search = false", *extra, f"home_alpha_deg = {home}"]  # fmt: skip
    p.write_text("\n".join(lines) + "\n")
    return p


def test_a_home_beyond_the_singularity_is_refused_at_its_line(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    p = problem(tmp_path, "[60.0, 95.0, 60.0]")
    line = p.read_text().splitlines().index("home_alpha_deg = [60.0, 95.0, 60.0]") + 1
    with pytest.raises(InputError) as e:
        quake_problem.read(quake_problem.Options(records=[], problem=str(p)))
    assert (e.value.file, e.value.line, e.value.table, e.value.key) == (str(p), line, "quake", "home_alpha_deg")
    msg = e.value.message
    assert "singularity" in msg and "crank 2 at 95 deg is beyond the alpha = 90 deg singularity" in msg
    assert "allow_singular_home = true" in msg
    rc = main(["quake", "check", "--problem", str(p), "--out", str(tmp_path / "o")])
    assert rc == 2
    err = capsys.readouterr().err
    assert f"{p}:{line}" in err and "singularity" in err


def test_a_home_at_95_deg_from_the_option_names_the_option() -> None:
    with pytest.raises(InputError) as e:
        quake_problem.read(quake_problem.Options(records=[str(REC)], axes="x", home_alpha_deg="95"))
    assert e.value.key == "--home-alpha-deg" and "singularity" in e.value.message


def test_a_home_beyond_the_singularity_is_accepted_when_asked_for(tmp_path: Path) -> None:
    p = problem(tmp_path, "95.0", "allow_singular_home = true")
    job = quake_problem.read(quake_problem.Options(records=[], problem=str(p)))
    assert job.allow_singular_home
    _, home, _ = job.prepare()
    np.testing.assert_allclose(np.degrees(home.alpha), 95.0)
    assert home.how == "user"


@pytest.mark.parametrize(("alpha_deg", "bound"), [(89.95, None), (89.9, 500.0)])
def test_a_home_so_near_90_deg_that_the_ik_condition_bound_is_hit_is_refused(
    tmp_path: Path, model: Model, alpha_deg: float, bound: float | None
) -> None:
    cond_bound = IK_COND_MAX if bound is None else bound
    assert fd_condition(model, alpha_deg) > 1.05 * cond_bound  # independent: the home breaks the bound
    extra = () if bound is None else (f"ik_cond_max = {bound}",)
    p = problem(tmp_path, str(alpha_deg), *extra)
    with pytest.raises(InputError) as e:
        quake_problem.read(quake_problem.Options(records=[], problem=str(p)))
    assert e.value.key == "home_alpha_deg" and e.value.line is not None
    assert "singularity" in e.value.message and f"ik_cond_max = {cond_bound:g}" in e.value.message
    # the same home is accepted with a bound it respects
    ok = problem(tmp_path, str(alpha_deg), f"ik_cond_max = {2 * fd_condition(model, alpha_deg):.6g}")
    job = quake_problem.read(quake_problem.Options(records=[], problem=str(ok)))
    np.testing.assert_allclose(np.degrees(job.home), alpha_deg)


def test_a_normal_home_is_unchanged(tmp_path: Path, model: Model) -> None:
    assert fd_condition(model, 62.0) < 10.0
    job = quake_problem.read(quake_problem.Options(records=[], problem=str(problem(tmp_path, "62.0"))))
    assert not job.allow_singular_home
    _, home, _ = job.prepare()
    np.testing.assert_allclose(np.degrees(home.alpha), 62.0)
    # MODEL.md section 4 at the level pose: z = h + b sin(alpha), x = y = 0
    np.testing.assert_allclose(home.pose[:3], [0.0, 0.0, 0.116 + 0.080 * math.sin(math.radians(62.0))], atol=1e-12)
