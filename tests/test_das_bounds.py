"""The dual active-set solver's bounds: one stage's values when the condensed QP repeats them every stage (the
lateral car), the full arrays otherwise; either way the solver solves the same QP as the exact reference."""

import copy
import re
import shutil

import numpy as np
import pytest

from hilo_cli.embedded.binding import load_generated
from hilo_cli.embedded.codegen import Settings, render

from helpers import ExactQP

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")


def constants(c, name):
    return np.array([float(v.rstrip("f")) for v in re.search(rf"static const real {name}\[\w+\] = {{ (.*?) }};", c).group(1)
                     .split(", ")])


def test_repeated_bounds_are_stored_once(qp):
    c = render(qp, "lat", "spec", "double")["lat.c"]
    assert "LO0_" not in c
    np.testing.assert_array_equal(constants(c, "ULO"), qp.u_lb[:1])
    np.testing.assert_array_equal(constants(c, "UHI"), qp.u_ub[:1])
    np.testing.assert_array_equal(constants(c, "XLO"), qp.lb0[:1])
    np.testing.assert_array_equal(constants(c, "XHI"), qp.ub0[:1])


@pytest.mark.parametrize("precision,tol", [("double", 1e-6), ("single", 1e-4)])
def test_bounds_that_vary_along_the_horizon(qp, precision, tol):
    q = copy.deepcopy(qp)
    nv = q.H.shape[0]
    q.u_lb = qp.u_lb * np.linspace(1.0, 2.0, nv)  # wider inputs later in the horizon
    q.ub0 = qp.ub0 * np.linspace(1.0, 1.5, len(qp.ub0))
    c = render(q, "var", "spec", precision)["var.c"]
    assert "ULO" not in c
    np.testing.assert_allclose(constants(c, "LO0_")[:nv], q.u_lb, rtol=1e-7)
    solver = load_generated(q, "var_" + precision, Settings(precision=precision))
    exact = ExactQP(q)
    rng = np.random.default_rng(4)
    solved = 0
    while solved < 40:
        x = rng.uniform(-1, 1, 3) * np.array([0.5, 0.1, 1.5])
        Us, ok = exact(x)
        if not ok:
            continue
        solver.init()
        U, status, _ = solver.solve(x)
        assert status == 0
        lb, ub = q.bounds(x)
        EU = q.E @ U
        assert max(0.0, np.max(EU - ub), np.max(lb - EU)) <= tol
        assert np.all(U >= q.u_lb - 1e-7) and np.all(U <= q.u_ub + 1e-7)
        J, Js = q.cost(U, x), q.cost(Us, x)
        assert abs(J - Js) <= tol * abs(Js)
        solved += 1
