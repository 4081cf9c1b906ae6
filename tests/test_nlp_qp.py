"""solver auto on an NMPC whose NLP is a QP (control/nlp_qp.py): the NLP condensed onto its inputs and solved
as one QP a sample, by the generated C solver or DAQP. Held against the uncondensed NLP solved by CasADi's
qrqp (a different method on the NLP as transcribed) and against IPOPT's closed loop; the refusals of what is
no QP, the IPOPT fallback of a failed QP, and its speed against IPOPT on the 32-state chain."""

import sys

import casadi as ca
import numpy as np
import pytest

from hilo_cli.control.nlp_qp import DaqpBackend, linear_model, qp_route
from hilo_cli.control.nmpc import NMPC
from hilo_cli.loop.closed_loop import run_closed_loop

from helpers import PROBLEMS, ROOT, linear_spec, problem_from_text

sys.path.insert(0, str(ROOT / "bench"))
from chain_spec import P_MAX, U_MAX, chain_spec  # noqa: E402


@pytest.fixture
def compiling(monkeypatch):
    """auto may compile here (the suite's conftest forbids it elsewhere)."""
    monkeypatch.setenv("HILO_COMPILE", "1")


def chain(masses: int, horizon: int, steps: int = 8, extra: str = ""):
    text = chain_spec(masses, horizon, "nmpc", steps=steps).replace("simulation:", extra + "simulation:")
    return problem_from_text(text)


def reference_inputs(mpc: NMPC, x: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
    """The uncondensed NLP at x (after the input u_prev), solved by qrqp (a sparse active-set QP solver) to 1e-12."""
    tr = mpc.tr
    qp = ca.qpsol("ref", "qrqp", tr.nlp, {"print_iter": False, "print_header": False, "print_info": False,
                                           "error_on_fail": False, "constr_viol_tol": 1e-12, "dual_inf_tol": 1e-12})
    sol = qp(x0=np.zeros(len(tr.w.labels)), p=tr.parameters(x, mpc.model.p_values, 0.0, u_prev),
             lbx=tr.lbw, ubx=tr.ubw, lbg=tr.lbg, ubg=tr.ubg)
    assert qp.stats()["success"]
    w = np.array(sol["x"]).ravel()
    return w[tr.u_idx] * tr.w_scale[tr.u_idx]


@pytest.mark.parametrize("backend", ["generated", "daqp"])
def test_the_chain_under_collocation_equals_the_uncondensed_qp(backend, monkeypatch):
    monkeypatch.setenv("HILO_COMPILE", "1" if backend == "generated" else "0")
    p = chain(4, 10)  # 8 states, Radau collocation of degree 3 (the NMPC default): 360 NLP variables
    mpc = NMPC.from_problem(p)
    assert mpc.mode.startswith("QP (generated C" if backend == "generated" else "QP (condensed QP, daqp")
    x, saturated = p.model.x0.copy(), 0
    for _ in range(6):
        u, info = mpc.solve(x)
        assert info.success and not info.fallback
        ref = reference_inputs(mpc, x, np.zeros(2))
        np.testing.assert_allclose(mpc.predicted_inputs(), ref, atol=1e-7)
        saturated += int(np.sum(np.isclose(np.abs(ref), U_MAX)))
        # the predicted states are the NLP's own (the collocation values recovered too): its gaps close
        X = mpc.predicted_states()
        assert np.all(np.abs(X[:, :4]) <= P_MAX + 1e-9)
        x = X[1]  # the nominal prediction is the plant here
    assert saturated >= 5  # the input bounds bind


def test_rate_terms_and_soft_rows_are_condensed_too():
    """A rate cost and a soft rate bound (its slack a free variable with a quadratic weight), on a discrete
    linear model: the QP route against the uncondensed QP over several closed-loop samples."""
    ctrl = """  type: nmpc
  horizon: 8
  stage_cost:
    - {vars: [x1, x2, x3], weight: 1}
    - {vars: [u1, u2], weight: 0.1}
  rate_cost:
    - {var: u1, weight: 2.0}
  rate_bounds:
    - {var: u2, max: 0.2, soft: {weight: 50, linear_weight: 1}}
"""
    p = problem_from_text(linear_spec(ctrl, bounds="min: -1, max: 1"))
    mpc = NMPC.from_problem(p)
    assert mpc.mode.startswith("QP (condensed QP, daqp")
    x, slack = np.array([3.0, -1.0, 2.0]), 0.0
    for _ in range(4):
        up = mpc.u_prev.copy()  # the solve moves it on to its own input
        u, info = mpc.solve(x)
        assert info.success
        np.testing.assert_allclose(mpc.predicted_inputs(), reference_inputs(mpc, x, up), atol=1e-7)
        slack = max(slack, info.extra["max_slack"])
        x = mpc.predicted_states()[1]
    assert slack > 1e-3  # the soft bound gives way


def test_what_is_not_a_qp_keeps_the_nlp_modes():
    from hilo_cli.loop.problem import load_problem

    bike = load_problem(PROBLEMS / "bike_setpoint.yaml", ["simulation.steps=2"])
    assert not linear_model(bike.controller_model)
    mpc = NMPC.from_problem(bike)
    assert mpc.qp is None and mpc.mode.startswith("SQP uncompiled, collocation values eliminated")
    # a linear model tracking a reference that moves with t: the NLP depends on the time
    moving = problem_from_text(linear_spec("""  type: nmpc
  horizon: 5
  stage_cost:
    - {var: x1, weight: 1, ref: "sin(t)"}
    - {vars: [u1, u2], weight: 0.1}
"""))
    m = moving.controller_model
    assert linear_model(m)
    tr = NMPC.from_problem(moving).tr
    route, why = qp_route(m, tr, m.p_values)
    assert route is None and "time" in why


def test_a_failed_qp_is_solved_by_ipopt_and_counted(monkeypatch):
    calls = []
    real = DaqpBackend.solve

    def failing_first(self, theta):
        calls.append(1)
        U, ok, status, iters = real(self, theta)
        return (U + 1.0, False, "infeasible", iters) if len(calls) == 1 else (U, ok, status, iters)

    monkeypatch.setattr(DaqpBackend, "solve", failing_first)
    p = chain(2, 10, steps=5)
    res = run_closed_loop(p)
    assert res.infos[0].fallback and "IPOPT, after a failed step" in res.infos[0].status
    assert not any(i.fallback for i in res.infos[1:]) and all(i.success for i in res.infos)
    monkeypatch.setattr(DaqpBackend, "solve", real)
    ipopt = run_closed_loop(problem_from_text(chain_spec(2, 10, "nmpc", solver="ipopt", steps=5)))
    np.testing.assert_allclose(res.U, ipopt.U, atol=1e-6)


def test_the_qp_route_is_far_faster_than_ipopt_on_the_32_state_chain(compiling):
    auto = run_closed_loop(chain(16, 20, steps=6))
    ipopt = run_closed_loop(problem_from_text(chain_spec(16, 20, "nmpc", solver="ipopt", steps=6)))
    assert auto.infos[0].mode.startswith("QP (generated C")
    np.testing.assert_allclose(auto.U, ipopt.U, atol=1e-6)
    t_auto = np.median([i.solve_time for i in auto.infos[1:]])
    t_ipopt = np.median([i.solve_time for i in ipopt.infos[1:]])
    # measured 0.4 against 70 ms (175x) on a loaded 2-core machine; 10x leaves a noisy CI runner room
    assert t_ipopt >= 10 * t_auto, (t_auto, t_ipopt)
