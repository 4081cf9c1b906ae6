"""The unrolled sparse LU of the eliminated SQP's collocation blocks (control/block_lu.py): solves and transposed
solves against numpy's, on random sparse matrices of a collocation block's pattern and with fill-in; the row
order partial pivoting picks; the largest multiplier it reports when a fixed order is unsafe; and an eliminated
SQP step whose pivots are rejected fails, so that IPOPT solves the sample."""

import casadi as ca
import numpy as np
import pytest
from test_eliminated_sqp import eliminated, nlp_of, start

import hilo_cli.control.block_lu as block
import hilo_cli.control.eliminated_sqp as esqp
from hilo_cli.control.block_lu import block_lu, pivot_order


def collocation_pattern(d: int, nx: int) -> np.ndarray:
    """d x d blocks of nx x nx: dense on the diagonal (c_jj I - h df/dx), diagonal off it (c_ij I)."""
    P = np.kron(np.ones((d, d)), np.eye(nx)) + np.kron(np.eye(d), np.ones((nx, nx)))
    return P > 0


def solve_all(P: np.ndarray, A: np.ndarray, B: np.ndarray):
    sp = ca.DM(P.astype(float)).sparsity()
    lu = block_lu(sp, B.shape[1] - 1)
    X, F, big = lu.solve(ca.project(ca.DM(A), sp), B[:, 0], B[:, 1:])
    return lu, np.array(X.full()), F, float(big)


@pytest.mark.parametrize("P", [collocation_pattern(3, 4), collocation_pattern(2, 3), np.ones((5, 5)) > 0,
                               np.eye(6) + np.eye(6, k=1) + np.eye(6, k=-3) > 0])
def test_solves_and_transposed_solves_match_numpy(P):
    rng = np.random.default_rng(3)
    n = len(P)
    for _ in range(5):
        A = np.where(P, rng.standard_normal((n, n)), 0.0) + 4 * np.eye(n)  # a stable order: the identity
        order = pivot_order(A)
        A, Pp = A[order], P[order]
        B = rng.standard_normal((n, 4))
        lu, X, F, big = solve_all(Pp, A, B)
        assert np.max(np.abs(X - np.linalg.solve(A, B))) <= 1e-12 * np.max(np.abs(np.linalg.solve(A, B)))
        y = rng.standard_normal(n)
        Xt = np.array(lu.solve_t(F, y).full()).ravel()
        assert np.max(np.abs(Xt - np.linalg.solve(A.T, y))) <= 1e-12 * max(1.0, np.max(np.abs(Xt)))
        assert 0 < big <= 1.0 + 1e-12  # partial pivoting's order: no multiplier above 1


def test_pivot_order_is_partial_pivoting_and_an_unsafe_order_is_reported():
    A = np.array([[1e-6, 1.0, 0.0], [1.0, 1.0, 2.0], [0.0, 3.0, 1.0]])
    order = pivot_order(A)
    assert order[0] == 1  # the largest entry of the first column leads
    B = np.ones((3, 1))
    _, X, _, big = solve_all(A != 0, A, B)  # the rows as given: the tiny pivot comes first
    assert big == pytest.approx(1e6)
    assert np.allclose(X, np.linalg.solve(A, B), rtol=1e-6)
    _, X, _, big = solve_all(A[order] != 0, A[order], B)
    assert big <= 1.0 and np.allclose(X, np.linalg.solve(A[order], B), rtol=1e-12)


def test_a_rejected_factorization_fails_the_step(monkeypatch):
    m, tr = nlp_of("bike_setpoint")
    w0, p = start(m, tr, [0.5, 0.2, 0.3, 0.1])
    zeros = (np.zeros(len(w0)), np.zeros(len(tr.lbg)))
    assert eliminated(tr).solve(w0, *zeros, p)[4]
    monkeypatch.setattr(esqp, "MAX_MULTIPLIER", 0.0)  # every multiplier beyond the bound
    w, _, _, _, ok, status, iters = eliminated(tr).solve(w0, *zeros, p)
    assert not ok and status == "Collocation_Pivot_Rejected" and iters == 1
    assert np.array_equal(w, w0)  # the start stands: the fallback solves from it
    assert block.MAX_MULTIPLIER == 1e4
