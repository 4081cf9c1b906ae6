"""The eliminated SQP's condensed route (control/condensed_qp.py): the states condensed out of each reduced QP,
DAQP on the dense QP in what is left. Its iteration is the qrqp route's (which tests/test_eliminated_sqp.py holds
against CasADi's sqpmethod and IPOPT) on the bike with its input bounds active, with a state's bound active (a
row of the condensed QP) and with a path constraint active; NLPs whose condensed Hessian cannot be positive
definite get no such route; where DAQP fails (the bike without the steering's weight, the cart-pole swing-up's
nonconvex QPs), or its answer fails the KKT check, qrqp's route takes the iteration, and alone after
DENSE_FAILURES in a row."""

import casadi as ca
import numpy as np
import pytest
from test_eliminated_sqp import eliminated, ipopt, nlp_of, start

import hilo_cli.control.eliminated_sqp as esqp
from hilo_cli.control.condensed_qp import condensable


def both_routes(e, w, lx, lg, p):
    """The condensed and the qrqp iteration from the same point: their outputs."""
    for a, v in zip(e.args, (w, lx, lg, p)):
        a[:] = v
    e.dense[2]()
    assert e.dense[1].ret() == 0 and e.res[13][0] <= esqp.DENSE_KKT
    dense = [r.copy() for r in e.res]
    e.trigger()
    assert e._bound[0][1].ret() == 0
    return dense, [r.copy() for r in e.res]


@pytest.mark.parametrize("name, over, x0, active", [
    ("bike_setpoint", (), [0.5, 0.2, 0.3, 0.1], "u"),
    # starts where no input bound meets the state bound or the row at the same stage (degenerate multipliers)
    ("bike_setpoint", ("model.states.v.max=1.2",), [0.0, 0.0, 0.93, 0.0], "x"),
    ("bike_setpoint", ("controller.constraints=[{expr: 'v + 0.3*a <= 1.45'}]",), [0.0, 0.0, 0.93, 0.0], "g"),
])
def test_a_condensed_iteration_is_the_qrqp_iteration(name, over, x0, active):
    m, tr = nlp_of(name, *over)
    e = eliminated(tr)
    assert e.dense is not None, e.condensed_why
    w0, p = start(m, tr, x0)
    wr, lxr, lgr = ipopt(tr, w0, p, tol=1e-10)
    # from a point between the start and the solution, IPOPT's active multipliers: the QP's active set is real
    w = 0.5 * (w0 + wr)
    lx, lg = e.active_multipliers(wr, lxr, lgr, p)
    dense, general = both_routes(e, w, lx, lg, p)
    for k in (0, 1, 2):  # w + dw, lam_x, lam_g
        scale = max(1.0, np.max(np.abs(general[k])))
        assert np.max(np.abs(dense[k] - general[k])) <= 1e-8 * scale
    kinds = [kind.split(".")[0] for _, kind, _ in tr.w.labels]
    if active in ("u", "x"):  # a bound of that kind is active in the QP
        assert any(abs(general[1][i]) > 1e-6 and kinds[i] == active for i in range(len(kinds)))
    else:  # an inequality row is
        ineq = ~np.asarray(tr.equality, dtype=bool)
        assert np.max(np.abs(general[2][ineq])) > 1e-6


def test_which_nlps_get_the_route():
    for name in ("cstr_nominal", "tank_dae"):  # slacks with a linear penalty; algebraic values with no cost
        e = eliminated(nlp_of(name)[1])
        assert e.dense is None and "no curvature" in e.condensed_why
    _, tr = nlp_of("bike_setpoint")
    free = np.arange(len(tr.lbw))
    A = ca.SX.sym("A", 2, 3)
    assert condensable(tr, free, np.arange(2), lambda: A)[3] == "the continuity rows do not pair with the states"


def test_where_daqp_fails_qrqps_route_takes_over(monkeypatch):
    """Without the steering's tiny weight the condensed Hessian is singular: DAQP fails, qrqp's route solves
    each iteration and, after DENSE_FAILURES of them, runs alone; an answer that fails the KKT check counts
    as a failure too."""
    m, tr = nlp_of("bike_setpoint", "controller.stage_cost=[{var: v, ref: 2, weight: 10}]")
    e = eliminated(tr)
    assert e.dense is not None
    w0, p = start(m, tr, [0.5, 0.2, 0.3, 0.1])
    zeros = (np.zeros(len(w0)), np.zeros(len(tr.lbg)))
    w, _, _, f, ok, status, iters = e.solve(w0, *zeros, p)
    assert ok and e.dense is None and iters >= esqp.DENSE_FAILURES
    wr, _, _ = ipopt(tr, w0, p)
    objective = ca.Function("f", [tr.nlp["x"], tr.nlp["p"]], [tr.nlp["f"]])
    assert f == pytest.approx(float(objective(wr, p)), rel=1e-8)  # the steering is free: only the cost is unique
    m, tr = nlp_of("bike_setpoint")
    monkeypatch.setattr(esqp, "DENSE_KKT", -1.0)  # no answer passes
    e = eliminated(tr)
    w0, p = start(m, tr, [0.5, 0.2, 0.3, 0.1])
    w, _, _, _, ok, _, _ = e.solve(w0, *zeros, p)
    wr, _, _ = ipopt(tr, w0, p)
    assert ok and e._dense_failures >= 1 and np.max(np.abs(w - wr)) <= 1e-7
