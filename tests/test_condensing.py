"""Condensing against an independent sparse formulation (states as variables) solved by another QP solver,
on the paper's embedded problem (problems/lateral_car_hil.yaml)."""

import casadi as ca
import numpy as np
import pytest
import scipy.linalg as sl

from hilo_cli.control.condensing import condense_controller
from hilo_cli.loop.closed_loop import run_closed_loop
from hilo_cli.loop.problem import load_problem

from helpers import PROBLEMS, lateral_matrices, lateral_reference_loop, matrix_text, problem_from_text, sparse_solution

SPEC = PROBLEMS / "lateral_car_hil.yaml"


def condensed_solution(qp, x0):
    n = qp.H.shape[0]
    lb, ub = qp.bounds(x0)
    solver = ca.conic("condensed", "qpoases", {"h": ca.DM(qp.H).sparsity(), "a": ca.DM(qp.E).sparsity()},
                      {"printLevel": "none"})
    sol = solver(h=qp.H, g=qp.gradient(x0), a=qp.E, lbx=qp.u_lb, ubx=qp.u_ub, lba=lb, uba=ub, x0=np.zeros(n))
    assert solver.stats()["success"]
    return np.array(sol["x"]).ravel()


def feasible_states(n, seed=0):
    rng = np.random.default_rng(seed)
    # |psi| <= 0.08 and |omega| <= 0.5: the heading bound can hold from the first predicted step on
    return [np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.08, 0.08), rng.uniform(-0.5, 0.5)]) for _ in range(n)]


def test_condensed_qp_equals_the_sparse_formulation():
    p = load_problem(SPEC)
    qp = condense_controller(p)
    A, B = lateral_matrices()
    Q, R = np.diag([10, 1, 0.01]), np.eye(1)
    P = sl.solve_discrete_are(A, B, Q, R)
    assert qp.H.shape == (20, 20) and qp.E.shape == (20, 20)  # 20 psi bounds on x1..x20
    eig = np.linalg.eigvalsh(qp.H)
    assert eig.min() > 0 and 30 < eig.max() / eig.min() < 100  # the conditioning the embedded notes report
    active = 0
    for x0 in feasible_states(25):
        Uc = condensed_solution(qp, x0)
        Us, fs = sparse_solution(A, B, Q, R, P, 20, x0, np.array([-0.1]), np.array([0.1]),
                                 np.array([-np.inf, -0.1, -np.inf]), np.array([np.inf, 0.1, np.inf]))
        np.testing.assert_allclose(Uc, Us, atol=1e-7)
        assert qp.cost(Uc, x0) == pytest.approx(fs, rel=1e-9, abs=1e-12)
        X = qp.states(Uc, x0)
        np.testing.assert_allclose(X[0], x0)
        active += int(np.any(np.isclose(np.abs(Uc), 0.1)))
    assert active >= 10  # the input bound binds in many of these states


def test_matrices_and_equations_give_the_same_data():
    A, B = lateral_matrices()
    text = SPEC.read_text()
    start, end = text.index("  parameters:"), text.index("  x0:")
    lin = f"  linear:\n    A: {matrix_text(A)}\n    B: {matrix_text(B)}\n"
    matrix_spec = text[:start] + lin + text[end:]
    matrix_spec = matrix_spec.replace("  time: continuous", "  time: discrete")
    a = condense_controller(load_problem(SPEC))
    b = condense_controller(problem_from_text(matrix_spec))
    for name in ("H", "F", "E", "L", "lb0", "ub0", "u_lb", "u_ub"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=1e-9, atol=1e-12, err_msg=name)


# a discrete model whose set point is no equilibrium: dx+ = A dx + B du + c with c = f(x_ref, u_ref) - x_ref != 0
AFFINE = """hilo: 1
name: drift
model:
  time: discrete
  dt: 0.1
  states: {p: {}, v: {max: 0.35}}
  inputs: {u: {min: -1, max: 1}}
  equations: |
    p(k+1) = p + 0.1*v
    v(k+1) = 0.9*v + 0.1*u + 0.05
  x0: {p: 0, v: 0}
controller:
  type: lmpc
  horizon: 15
  x_ref: {p: 1}
  Q: [10, 1]
  R: 0.1
simulation: {steps: 60}
"""


def test_affine_model_condenses_to_the_same_qp():
    """The condensed QP keeps the affine term c: it has the sparse formulation's solution (the bug: c was
    dropped, so a set point that is no equilibrium gave another QP)."""
    p = problem_from_text(AFFINE)
    qp = condense_controller(p)
    assert qp.affine
    A, B, c = np.array([[1, 0.1], [0, 0.9]]), np.array([[0.0], [0.1]]), np.array([0.0, 0.05])
    Q, R = np.diag([10.0, 1.0]), np.array([[0.1]])
    P = sl.solve_discrete_are(A, B, Q, R)
    for x0 in (np.array([-1.0, 0.0]), np.array([-0.5, 0.2]), np.array([0.3, -0.1])):
        Uc = condensed_solution(qp, x0)
        Us, fs = sparse_solution(A, B, Q, R, P, 15, x0, np.array([-1.0]), np.array([1.0]),
                                 np.array([-np.inf, -np.inf]), np.array([np.inf, 0.35]), c)
        np.testing.assert_allclose(Uc, Us, atol=1e-7)
        assert qp.cost(Uc, x0) == pytest.approx(fs, rel=1e-9)
        X = qp.states(Uc, x0)
        np.testing.assert_allclose(X[1:], (A @ X[:-1].T + B @ Uc.reshape(-1, 1).T).T + c, atol=1e-12)


@pytest.mark.parametrize("method", ["dual_active_set", "fgm"])
def test_affine_model_generated_solver_gives_the_sparse_closed_loop(method, tmp_path, monkeypatch):
    """solver: generated (the C code that hilo codegen and hilo hil emit) on the affine model: the closed loop
    of the sparse linear MPC (before the fix the generated loop stopped at p = 0.92 instead of 1)."""
    monkeypatch.setenv("HILO_CACHE_DIR", str(tmp_path))
    extra = "" if method == "dual_active_set" else "  method: fgm\n  outer: 30\n  inner: 200\n  tol: 1e-3\n"
    sparse = run_closed_loop(problem_from_text(AFFINE))
    gen = run_closed_loop(problem_from_text(AFFINE.replace("  R: 0.1\n", "  R: 0.1\n  solver: {name: generated}\n")
                                            + "codegen:\n  precision: double\n" + extra))
    assert sparse.success and abs(sparse.X[-1, 0] - 1.0) < 0.01  # p settles near its set point (R > 0: an offset)
    np.testing.assert_allclose(gen.X, sparse.X, atol=1e-5 if method == "dual_active_set" else 2e-3)


def test_lateral_car_closed_loop_matches_the_reference_loop():
    """hilo's loop (its own linearization and sampling, DAQP, the plant by CVODES) against one computed without
    hilo (helpers.lateral_reference_loop: hand-sampled matrices, qpOASES on a sparse formulation)."""
    from hilo_cli.loop.metrics import closed_loop_cost

    p = load_problem(SPEC)
    res = run_closed_loop(p)
    X, U, cost = lateral_reference_loop()
    assert res.success
    np.testing.assert_allclose(res.U, U, atol=1e-7)
    np.testing.assert_allclose(res.X, X, atol=1e-7)  # the plant is CVODES at tolerance 1e-10
    assert closed_loop_cost(p, res) == pytest.approx(cost, rel=1e-7)
    assert np.abs(res.U).max() <= 0.1 + 1e-9 and np.abs(res.X[:, 1]).max() <= 0.1 + 1e-7
