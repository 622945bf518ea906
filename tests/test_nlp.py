"""The one NLP helper: named rows that explain themselves, progress, outcome.

The reference is a small convex QP whose optimum and active set are known in closed form.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from capaman_opt.nlp import NLP, RowInfo, Rows, ipopt_options


def _problem() -> tuple[NLP, ca.SX]:
    # min (x0 - 1)^2 + (x1 - 2)^2 + (x2 + 1)^2 subject to per-crank rows at 2 points and a sum row
    x = ca.SX.sym("x", 3)
    p = ca.SX.sym("p")
    rows = Rows()
    per_crank = ca.vertcat(x.T, 2 * x.T)  # (2 points, 3 cranks): rows x_k and 2 x_k
    rows.add("bound", per_crank, points=np.array([10, 20]))
    rows.add("sum", x[0] + x[1] + x[2] - p)
    f = (x[0] - 1) ** 2 + (x[1] - 2) ** 2 + (x[2] + 1) ** 2
    return NLP("qp", x, f, p, rows, ipopt_options(100, 1e-10)), x


def test_rows_explain_family_crank_point() -> None:
    nlp, _ = _problem()
    rows = nlp.rows
    assert rows.n == 7 and rows.families() == ["bound", "sum"]
    assert rows.slice("bound") == slice(0, 6) and rows.size("sum") == 1 and "sum" in rows
    # crank-major: crank 1 at points 10, 20, then crank 2, crank 3
    assert [rows.explain(i) for i in range(6)] == [
        RowInfo("bound", k, p) for k in (1, 2, 3) for p in (10, 20)
    ]
    assert rows.explain(6) == RowInfo("sum", None, 0)


def test_solve_outcome_binding_rows_and_progress() -> None:
    nlp, _ = _problem()
    seen: list[dict] = []
    inf = np.inf
    # 2 x_2 <= 3 binds (x_2 = 1.5 instead of 2); the sum row is free
    ubg = np.array([inf, inf, inf, 3.0, inf, inf, inf])
    out = nlp.solve(np.zeros(3), np.array([0.0]), -inf * np.ones(3), inf * np.ones(3), -inf * np.ones(7), ubg,
                    progress=seen.append, phase="test")  # fmt: skip
    assert out.success and out.status == "Solve_Succeeded"
    np.testing.assert_allclose(out.x, [1.0, 1.5, -1.0], atol=1e-7)
    assert out.iterations == len(seen) - 1 and seen[0]["phase"] == "test" and seen[0]["iter"] == 0
    top = out.binding()
    assert nlp.explain(int(top[0])) == RowInfo("bound", 2, 20)
    assert top.size == 1
    assert out.violated(-inf * np.ones(7), ubg).size == 0


def test_infeasible_is_reported_not_raised() -> None:
    nlp, _ = _problem()
    inf = np.inf
    # x_1 >= 1 and x_1 <= 0 at the same time
    lbg = np.array([1.0, -inf, -inf, -inf, -inf, -inf, -inf])
    ubg = np.array([inf, 0.0, inf, inf, inf, inf, inf])
    out = nlp.solve(np.zeros(3), np.array([0.0]), -inf * np.ones(3), inf * np.ones(3), lbg, ubg)
    assert not out.success
    bad = {nlp.explain(int(i)).crank for i in out.violated(lbg, ubg)}
    assert bad == {1}


def test_ipopt_table_is_one_check_and_refuses_booleans() -> None:
    import pytest

    from capaman_opt.errors import InputError
    from capaman_opt.nlp import ipopt_table

    opts = {"mu_init": 0.1, "max_cpu_time": 5, "linear_solver": "mumps"}
    assert ipopt_table(opts) == opts and ipopt_table(opts) is not opts
    for bad in ({"mu_init": True}, {"mu_init": [1]}, {1: 2}, [("mu_init", 0.1)], "mumps"):
        with pytest.raises(InputError) as e:
            ipopt_table(bad)
        assert e.value.key == "ipopt"
