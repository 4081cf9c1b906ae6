"""NMPC's input-rate cost and bounds against the exact QP of the augmented system: with the previous input
as a state and the increment as the input, the problem is a bounded least-squares problem (box bounds on the
inputs, or on the increments) that scipy's BVLS solves exactly."""

import numpy as np
import pytest
import scipy.linalg as sl
from scipy.optimize import lsq_linear

from hilo_cli.control.nmpc import NMPC
from tests.helpers import LQ_A, LQ_B, LQ_Q, LQ_R, linear_spec, matrix_text, problem_from_text

A, B, Q, R = (np.array(M) for M in (LQ_A, LQ_B, LQ_Q, LQ_R))
S = np.array([[4.0, 1.0], [1.0, 2.0]])
N = 8


def controller(extra: str) -> str:
    return f"""  type: nmpc
  horizon: {N}
  stage_cost:
    - {{vars: [x1, x2, x3], weight: {matrix_text(Q)}}}
    - {{vars: [u1, u2], weight: {matrix_text(R)}}}
  terminal_cost:
    - {{vars: [x1, x2, x3], weight: {matrix_text(Q)}}}
  rate_cost:
    - {{vars: [u1, u2], weight: {matrix_text(S)}}}
{extra}"""


def augmented_reference(x0, u_prev, lb=None, ub=None, rate=None):
    """The horizon in the augmented system's increments v_k = u_k - u_{k-1}: u_k = u_prev + sum_{j<=k} v_j;
    each cost term is |L (affine in V)|^2. Box bounds on U (input bounds) or on V (rate bounds)."""
    nx, nu = B.shape
    T = np.kron(np.tril(np.ones((N, N))), np.eye(nu))  # U = 1 u_prev + T V
    u0 = np.tile(u_prev, N)
    Gx = [np.zeros((nx, N * nu))]
    for k in range(1, N + 1):
        G = A @ Gx[-1]
        G[:, (k - 1) * nu:k * nu] += B
        Gx.append(G)
    LQ, LR, LS = sl.cholesky(Q), sl.cholesky(R), sl.cholesky(S)
    M, rhs = [], []
    for k in range(N + 1):  # states: x_k = A^k x0 + Gx_k U
        M.append(LQ @ Gx[k])
        rhs.append(-LQ @ np.linalg.matrix_power(A, k) @ x0)
    for k in range(N):  # inputs and their increments, both linear in U
        E = np.zeros((nu, N * nu))
        E[:, k * nu:(k + 1) * nu] = np.eye(nu)
        M.append(LR @ E)
        rhs.append(np.zeros(nu))
        D = E.copy()
        if k:
            D[:, (k - 1) * nu:k * nu] = -np.eye(nu)
        M.append(LS @ D)
        rhs.append(LS @ u_prev if k == 0 else np.zeros(nu))
    M, rhs = np.vstack(M), np.concatenate(rhs)
    if rate is None:  # box on U
        res = lsq_linear(M, rhs, bounds=(np.tile(lb, N), np.tile(ub, N)), method="bvls", tol=1e-14)
        return res.x.reshape(N, nu)
    res = lsq_linear(M @ T, rhs - M @ u0, bounds=(np.tile(-rate, N), np.tile(rate, N)), method="bvls", tol=1e-14)
    return (u0 + T @ res.x).reshape(N, nu)


@pytest.mark.parametrize("u_prev", [[0.0, 0.0], [1.5, -2.0]])
def test_rate_cost_with_input_bounds_equals_the_augmented_qp(u_prev):
    spec = linear_spec(controller(""), bounds="min: -0.4, max: 0.3").replace(
        "  linear:", f"  u0: {{u1: {u_prev[0]}, u2: {u_prev[1]}}}\n  linear:")
    p = problem_from_text(spec)
    mpc = NMPC(p.model, p.objective, p.spec.controller)
    lb, ub = np.array([-0.4, -np.inf]), np.array([0.3, np.inf])
    x = np.array([3.0, -1.0, 2.0])
    up = np.array(u_prev)
    active = 0
    for _ in range(4):  # a closed loop: the previous input is the one applied last
        u, info = mpc.solve(x)
        assert info.success
        ref = augmented_reference(x, up, lb, ub)
        np.testing.assert_allclose(mpc.predicted_inputs(), ref, atol=1e-6)
        active += int(np.sum(np.isclose(ref[:, 0], lb[0]) | np.isclose(ref[:, 0], ub[0])))
        x, up = A @ x + B @ u, u
    assert active >= 3


def test_hard_rate_bounds_equal_the_augmented_qp():
    extra = "  rate_bounds:\n    - {var: u1, max: 0.2}\n    - {var: u2, max: 0.5}\n"
    p = problem_from_text(linear_spec(controller(extra)))
    mpc = NMPC(p.model, p.objective, p.spec.controller)
    rate = np.array([0.2, 0.5])
    x, up, active = np.array([3.0, -1.0, 2.0]), np.zeros(2), 0
    for _ in range(4):
        u, info = mpc.solve(x)
        assert info.success
        ref = augmented_reference(x, up, rate=rate)
        np.testing.assert_allclose(mpc.predicted_inputs(), ref, atol=1e-6)
        dU = np.diff(np.vstack([up, ref]), axis=0)
        active += int(np.sum(np.isclose(np.abs(dU), rate)))
        x, up = A @ x + B @ u, u
    assert active >= 3  # the rate bounds bind


def test_soft_rate_bound_with_an_exact_penalty_equals_the_hard_one():
    hard = problem_from_text(linear_spec(controller("  rate_bounds: [{var: u1, max: 0.2}]\n")))
    soft = problem_from_text(linear_spec(controller("  rate_bounds: [{var: u1, max: 0.2, soft: true}]\n")))
    x = np.array([3.0, -1.0, 2.0])
    a, b = NMPC(hard.model, hard.objective, hard.spec.controller), NMPC(soft.model, soft.objective,
                                                                        soft.spec.controller)
    a.solve(x)
    _, info = b.solve(x)
    np.testing.assert_allclose(b.predicted_inputs(), a.predicted_inputs(), atol=1e-6)
    assert info.extra["max_slack"] < 1e-6
