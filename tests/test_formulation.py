"""Pieces of the NMPC formulation, each checked against a value computed independently of hilo."""

import json

import numpy as np
import scipy.linalg as sl
from typer.testing import CliRunner

from hilo_cli.cli.app import app
from hilo_cli.control.nmpc import NMPC
from hilo_cli.loop.closed_loop import run_closed_loop
from hilo_cli.loop.problem import load_problem
from hilo_cli.model.plant import simulate

from helpers import PROBLEMS, problem_from_text

DI = PROBLEMS / "double_integrator_discrete.yaml"


def test_terminal_and_state_path_constraints_hold():
    p = load_problem(DI, ["controller.terminal_constraints=['pos == 0', 'vel == 0']",
                          "controller.constraints=['vel >= -0.3']", "controller.horizon=100", "simulation.steps=60"])
    mpc = NMPC(p.model, p.objective, p.spec.controller)
    u, info = mpc.solve(np.array([2.0, 0.0]))
    assert info.success
    X = mpc.predicted_states()
    np.testing.assert_allclose(X[-1], [0.0, 0.0], atol=1e-8)
    assert X[1:, 1].min() >= -0.3 - 1e-8 and X[1:, 1].min() < -0.299  # active
    # the predicted states are the model's own update of the predicted inputs
    A, B = np.array([[1, 0.1], [0, 1]]), np.array([0.005, 0.1])
    x = X[0]
    for k, uk in enumerate(mpc.predicted_inputs()):
        x = A @ x + B * uk[0]
        np.testing.assert_allclose(x, X[k + 1], atol=1e-9)
    res = run_closed_loop(p)
    assert res.success and res.X[:, 1].min() >= -0.3 - 1e-7


def test_a_path_constraint_violated_now_does_not_make_the_problem_infeasible():
    p = load_problem(DI, ["controller.constraints=['vel >= -0.3']", "model.x0={pos: 2, vel: -0.32}",
                          "simulation.steps=30"])
    res = run_closed_loop(p)
    assert res.success
    assert res.X[1:, 1].min() >= -0.3 - 1e-7


def test_expression_cost_equals_the_weighted_term():
    text = DI.read_text().replace("simulation:\n  steps: 120", "simulation:\n  steps: 20")
    a = run_closed_loop(problem_from_text(text))
    b_text = text.replace("    - {vars: [pos, vel], weight: [1, 0.1]}\n    - {var: u, weight: 0.01}",
                          "    - {expr: 'pos^2 + 0.1*vel^2 + 0.01*u^2'}")
    assert b_text != text
    b = run_closed_loop(problem_from_text(b_text))
    np.testing.assert_allclose(a.U, b.U, atol=1e-7)


def test_cost_on_an_output_and_on_a_definition():
    base = (PROBLEMS / "tank_dae.yaml").read_text().replace("steps: 40", "steps: 15")
    text = base.replace("    - {var: q_in, ref: \"k*sqrt(h_ref)\", weight: 1}",
                        "    - {var: q_in, ref: \"k*sqrt(h_ref)\", weight: 1}\n    - {var: fill_rate, weight: 500}")
    assert text != base
    slow = run_closed_loop(problem_from_text(text))
    fast = run_closed_loop(problem_from_text(base))
    # penalizing the fill rate (an output) slows the filling down
    assert slow.X[5, 0] < fast.X[5, 0] - 0.05


def test_solver_options_reach_ipopt(tmp_path):
    r = CliRunner().invoke(app, ["run", str(PROBLEMS / "bike_setpoint.yaml"), "--out", str(tmp_path / "o"),
                                 "--no-plots", "--set", "controller.solver.name=ipopt",
                                 "--set", "controller.solver.options={max_iter: 1}",
                                 "--set", "simulation.steps=2"])
    assert r.exit_code == 1
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["steps"][0]["status"] == "Maximum_Iterations_Exceeded"


def test_continuous_linear_model_from_matrices():
    text = """hilo: 1
name: lin
model:
  dt: 0.2
  states: {x1: {}, x2: {}}
  inputs: {u: {}}
  linear:
    A: [[0, 1], [-2, -0.5]]
    B: [0, 1]
    C: [[1, 0]]
  x0: {x1: 1}
"""
    m = problem_from_text(text).model
    assert m.outputs == ["y1"]
    X = simulate(m, np.ones((10, 1)))
    A, B = np.array([[0, 1], [-2, -0.5]]), np.array([[0], [1]])
    M = sl.expm(np.block([[A, B], [np.zeros((1, 3))]]) * 0.2)
    x = np.array([1.0, 0.0])
    for k in range(10):
        x = M[:2, :2] @ x + M[:2, 2]
        np.testing.assert_allclose(X[k + 1], x, atol=1e-8)


def test_warm_start_changes_nothing_but_speed():
    # IPOPT: its warm start is the one that saves iterations (the SQP of solver auto takes one either way)
    text = (PROBLEMS / "bike_setpoint.yaml").read_text().replace("steps: 100", "steps: 50").replace(
        "  horizon: 20", "  horizon: 20\n  solver: {name: ipopt}")
    warm = run_closed_loop(problem_from_text(text))
    cold = run_closed_loop(problem_from_text(text.replace("  horizon: 20", "  horizon: 20\n  warm_start: false")))
    np.testing.assert_allclose(warm.X, cold.X, atol=1e-5)
    assert sum(i.iterations for i in warm.infos) < sum(i.iterations for i in cold.infos)
