"""The KKT check that judges a compiled SQP step (control/compiled_nmpc.py): stationarity and feasibility
alone let a point with a multiplier of the wrong sign, or on an inactive bound, pass as converged."""

from types import SimpleNamespace

import casadi as ca
import numpy as np

from hilo_cli.control.compiled_nmpc import kkt_residuals


def problem():
    """min (x0 - 2)^2 + (x1 + 1)^2 s.t. x0 <= 1 (a bound) and x0 + x1 >= -3 (a row): the optimum is x = (1, -1)
    with the bound active (lam_x0 = 2 > 0, CasADi's sign for an upper bound) and the row inactive."""
    x = ca.MX.sym("x", 2)
    nlp = {"x": x, "p": ca.MX.sym("p", 0), "f": (x[0] - 2) ** 2 + (x[1] + 1) ** 2, "g": x[0] + x[1]}
    return SimpleNamespace(nlp=nlp, lbw=np.array([-np.inf, -np.inf]), ubw=np.array([1.0, np.inf]),
                           lbg=np.array([-3.0]), ubg=np.array([np.inf]), equality=[False])


def residuals(x, lam_x, lam_g):
    return [float(v) for v in kkt_residuals(problem())(x, [], lam_x, lam_g)]


def test_the_optimum_passes():
    assert max(residuals([1.0, -1.0], [2.0, 0.0], [0.0])) <= 1e-12


def test_a_multiplier_on_an_inactive_bound_fails_on_complementarity_alone():
    # x0 = 0 lies inside its bound; lam_x0 = 4 makes the gradient vanish: stationary, feasible, not optimal
    du, pr, prx, comp = residuals([0.0, -1.0], [4.0, 0.0], [0.0])
    assert max(du, pr, prx) <= 1e-12 and comp == 4.0  # lam (4) times the slack to the bound (1)


def test_multipliers_on_infinite_sides_fail():
    # lam_x1 = -1 says "x1 at its lower bound" (-inf), lam_g = 1 "the row at its upper side" (+inf); together
    # with lam_x0 = 1 the gradient vanishes: stationary and feasible, and no KKT point
    du, pr, prx, comp = residuals([1.0, -1.0], [1.0, -1.0], [1.0])
    assert du <= 1e-12 and pr <= 0 and prx <= 0 and comp >= 1e6
