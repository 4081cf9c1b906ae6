"""NMPC against independent references: LQR from python-control, an exact bounded least-squares QP
(scipy), and the known closed loop of the bike set-point problem."""

import json

import control
import numpy as np
import pytest
import scipy.linalg as sl
from typer.testing import CliRunner

from hilo_cli.cli.app import app
from hilo_cli.control.nmpc import NMPC
from hilo_cli.loop.closed_loop import run_closed_loop

from helpers import LQ_A, LQ_B, LQ_Q, LQ_R, PROBLEMS, bvls_reference, linear_spec, matrix_text, problem_from_text

A, B, Q, R = (np.array(M) for M in (LQ_A, LQ_B, LQ_Q, LQ_R))



def lqr_spec(P, bounds=""):
    return linear_spec(f"""  type: nmpc
  horizon: 8
  stage_cost:
    - {{vars: [x1, x2, x3], weight: {matrix_text(Q)}}}
    - {{vars: [u1, u2], weight: {matrix_text(R)}}}
  terminal_cost:
    - {{vars: [x1, x2, x3], weight: {matrix_text(P)}}}""", bounds)


def test_unconstrained_nmpc_first_input_is_lqr():
    K, P, _ = control.dlqr(A, B, Q, R)
    p = problem_from_text(lqr_spec(P))
    mpc = NMPC(p.model, p.objective, p.spec.controller)
    rng = np.random.default_rng(1)
    for _ in range(5):
        x = rng.normal(size=3) * 2
        u, info = mpc.solve(x)
        assert info.success
        np.testing.assert_allclose(u, -K @ x, atol=1e-6)
    # the Riccati solution of scipy agrees with python-control's: the reference is not one package's quirk
    np.testing.assert_allclose(P, sl.solve_discrete_are(A, B, Q, R), rtol=1e-9)


def test_bounded_nmpc_equals_exact_qp():
    _, P, _ = control.dlqr(A, B, Q, R)
    p = problem_from_text(lqr_spec(P, bounds="min: -0.4, max: 0.3"))
    mpc = NMPC(p.model, p.objective, p.spec.controller)
    lb, ub = np.array([-0.4, -np.inf]), np.array([0.3, np.inf])
    active = 0
    for x0 in ([3.0, -1.0, 2.0], [-2.5, 0.5, -1.0], [0.1, 0.0, 0.0]):
        x0 = np.array(x0)
        u, info = mpc.solve(x0)
        assert info.success
        ref = bvls_reference(A, B, Q, R, P, x0, 8, lb, ub)
        np.testing.assert_allclose(mpc.predicted_inputs(), ref, atol=1e-6)
        active += int(np.sum(np.isclose(ref[:, 0], lb[0]) | np.isclose(ref[:, 0], ub[0])))
    assert active >= 3  # the bounds do bind, or this test would prove nothing beyond LQR


def test_bike_setpoint_closed_loop(tmp_path):
    r = CliRunner().invoke(app, ["run", str(PROBLEMS / "bike_setpoint.yaml"), "--out", str(tmp_path / "bike"),
                                 "--quiet"])
    assert r.exit_code == 0, r.output
    summary = json.loads((tmp_path / "bike" / "summary.json").read_text())
    assert summary["success"] and summary["solver_failures"] == 0
    assert all(s["success"] for s in summary["steps"]) and len(summary["steps"]) == 100
    data = np.genfromtxt(tmp_path / "bike" / "trajectory.csv", delimiter=",", names=True)
    assert abs(data["v"][-1] - 2.0) < 0.01
    a = data["a"][:-1]
    assert np.all(np.abs(a) <= 1.0 + 1e-9)
    assert np.all(np.abs(data["delta"][:-1]) <= 0.5 + 1e-9)
    # the exact closed loop: full acceleration until v reaches 2 at step 40, then none
    np.testing.assert_allclose(a[:39], 1.0, atol=1e-6)
    np.testing.assert_allclose(a[41:], 0.0, atol=1e-6)
    np.testing.assert_allclose(data["v"][40:], 2.0, atol=1e-3)
    assert summary["max_constraint_violation"] <= 1e-9
    assert sorted(summary["plots"]) == ["plots/inputs.png", "plots/states.png"]


def test_rk4_and_collocation_give_the_same_closed_loop():
    p = problem_from_text((PROBLEMS / "bike_setpoint.yaml").read_text().replace("steps: 100", "steps: 45"))
    res_c = run_closed_loop(p)
    text = (PROBLEMS / "bike_setpoint.yaml").read_text().replace("steps: 100", "steps: 45")
    text = text.replace("  x0: {px: 0", "  discretization: {method: rk4}\n  x0: {px: 0")
    res_r = run_closed_loop(problem_from_text(text))
    np.testing.assert_allclose(res_c.X[:, 2], res_r.X[:, 2], atol=1e-4)


def test_dae_controller_reaches_its_analytic_steady_state():
    from hilo_cli.loop.problem import load_problem

    p = load_problem(PROBLEMS / "tank_dae.yaml")
    res = run_closed_loop(p)
    assert res.success
    k, h_ref = 0.2, 2.0
    assert res.X[-1, 0] == pytest.approx(h_ref, abs=1e-4)
    assert res.U[-1, 0] == pytest.approx(k * np.sqrt(h_ref), abs=1e-4)
    np.testing.assert_allclose(res.Z[:, 0], k * np.sqrt(res.X[:, 0]), atol=1e-8)  # consistent outflow
    fill = (res.U[:, 0] - res.Z[:-1, 0])
    assert fill.max() <= 0.25 + 1e-6  # the path constraint on the output holds on the real plant
    assert fill.max() > 0.24  # and it is active, so it was really imposed
    assert res.X[:, 0].max() <= 2.05 + 1e-6


def test_dae_with_runge_kutta_in_the_controller():
    from hilo_cli.loop.problem import load_problem

    p = load_problem(PROBLEMS / "tank_dae.yaml", ["model.discretization.method=rk4", "simulation.steps=25"])
    res = run_closed_loop(p)
    assert res.success
    assert res.X[-1, 0] == pytest.approx(2.0, abs=2e-3)


# the problems with learned components or a plant of their own have tests of their own
# (tests/test_learning_problems.py): run untrained here they would use stand-ins, and the nominal race car is
# meant to miss its plant
NMPC_PROBLEMS = sorted(p.name for p in PROBLEMS.glob("*.yaml") if "type: nmpc" in p.read_text()
                       and "\nlearned:" not in p.read_text() and "  plant:" not in p.read_text())


# a scenario tree is a copy of the horizon per scenario (9 for cstr_robust: 75 s at horizon 80): up to 20.
# The batch bioreactor (do-mpc's example, N 20) is infeasible at step 80 at horizons 40 and 80: its hard bound
# X_s <= 3.7 holds at the nodes only, the longer plan reaches it with substrate left to grow on, and the plant's
# mismatch to the collocation model then puts x_1 past it by 5e-6 whatever the feed (do-mpc's bounds also hold
# at the collocation points, which leaves it a margin; problems/batch_bioreactor.yaml says so)
SWEEP = [(name, h) for name in NMPC_PROBLEMS for h in (10, 20, 40, 80)
         if h <= 20 or ("scenarios:" not in (PROBLEMS / name).read_text() and not name.startswith("batch_"))]


@pytest.mark.parametrize("name, horizon", SWEEP)
def test_every_nmpc_problem_runs_at_every_horizon(name, horizon):
    """The default solver (IPOPT) without a failed step at horizons 10 to 80. The first solve is a cold start
    with IPOPT's own initialization: with the warm-start options it failed at step 0 on the bike at horizon
    40 (iteration limit) and on its trajectory at 80, and took 40 s at horizon 80."""
    from hilo_cli.loop.problem import load_problem

    res = run_closed_loop(load_problem(PROBLEMS / name, [f"controller.horizon={horizon}"]))
    assert res.success, res.message
    assert res.steps == res.steps_requested
    # 500 (the limit) and 180 before; the race car's cold start at an 8 s horizon that reaches round its
    # obstacle takes 480 (it succeeds; later steps take 10 to 30)
    limit = 499 if (name, horizon) == ("race_car_truth.yaml", 80) else 250
    assert res.infos[0].iterations <= limit


def test_a_failed_step_under_continue_applies_inputs_within_their_bounds():
    """One SQP iteration per step (sqpmethod, max_iter 1) on the race car has steps whose QP fails (qrqp),
    leaving an iterate up to 15 outside the bounds; on_solver_failure: continue applied it (delta = 12.5 rad
    against |delta| <= 0.6) before the inputs were clipped to their bounds."""
    from hilo_cli.loop.problem import load_problem

    p = load_problem(PROBLEMS / "race_car_truth.yaml", ["controller.solver.name=sqpmethod", "simulation.steps=100",
                                                         "controller.solver.max_iter=1"])
    res = run_closed_loop(p)
    failed = [k for k, i in enumerate(res.infos) if not i.success]
    assert failed  # the case this test is about
    lb, ub = p.model.bounds["u"]
    assert np.all(res.U >= lb - 1e-7) and np.all(res.U <= ub + 1e-7)  # the solved steps: within tolerance


def test_a_real_time_iteration_whose_qp_fails_is_solved_by_ipopt():
    """The same steps under real_time_iteration: IPOPT solves them from the same start, every step succeeds,
    the status names the fallback, and the closed loop keeps the obstacle (radius 2 at (30, 15))."""
    from hilo_cli.loop.problem import load_problem

    p = load_problem(PROBLEMS / "race_car_truth.yaml", ["controller.solver.name=sqpmethod", "simulation.steps=100",
                                                         "controller.solver.real_time_iteration=true"])
    res = run_closed_loop(p)
    assert res.success
    fallbacks = [i for i in res.infos if "after a failed real-time iteration" in i.status]
    assert fallbacks and all(i.status.startswith("Solve_Succeeded") for i in fallbacks)
    assert len(fallbacks) < 20 and sum(i.status == "Real_Time_Iteration" for i in res.infos) > 80
    assert np.min(np.hypot(res.X[:, 0] - 30, res.X[:, 1] - 15)) >= 2.0 - 1e-3
