"""The chain of masses of bench/chain_spec.py (issue 15's scaling problem) is the spring-mass chain it says it is:
its linearization equals the matrices of Newton's law written here in numpy, its sampled system the zero-order
hold of them (scipy's expm), and its terminal weight 'dare' scipy's DARE solution of that sampled system, both
in the lmpc and in the nmpc variant."""

from __future__ import annotations

import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
import scipy.linalg as sl

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))

from chain_spec import chain_spec  # noqa: E402

from hilo_cli.control.lmpc import linear_mpc_data  # noqa: E402
from hilo_cli.loop.problem import load_problem  # noqa: E402
from hilo_cli.model.linearization import linearize  # noqa: E402

DT = 0.5


def newton(masses: int) -> tuple[np.ndarray, np.ndarray]:
    """dx/dt = A x + B u for x = (p_1..p_M, v_1..v_M): unit masses, unit springs to the neighbours and from the
    outer masses to the walls, the j-th input pushing mass 2j - 1."""
    M = masses
    forced = list(range(0, M, 2))  # 0-based masses 0, 2, 4, ...
    A = np.zeros((2 * M, 2 * M))
    B = np.zeros((2 * M, len(forced)))
    for i in range(M):
        A[i, M + i] = 1.0  # dp_i/dt = v_i
        # force on mass i: -(p_i - p_{i-1}) - (p_i - p_{i+1}), a wall (p = 0) beyond each end
        A[M + i, i] = -2.0
        if i > 0:
            A[M + i, i - 1] = 1.0
        if i < M - 1:
            A[M + i, i + 1] = 1.0
    for j, i in enumerate(forced):
        B[M + i, j] = 1.0
    return A, B


def sampled(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    n, m = B.shape
    E = sl.expm(np.block([[A, B], [np.zeros((m, n + m))]]) * dt)
    return E[:n, :n], E[:n, n:]


def problem(tmp_path, masses: int, controller: str):
    path = tmp_path / f"chain_{masses}_{controller}.yaml"
    path.write_text(chain_spec(masses, 20, controller))
    return load_problem(path)


@pytest.mark.parametrize("masses", [2, 4])
def test_linearization_is_newtons_law(tmp_path, masses):
    p = problem(tmp_path, masses, "lmpc")
    m = p.model
    assert m.states == [f"p{i}" for i in range(1, masses + 1)] + [f"v{i}" for i in range(1, masses + 1)]
    A, B = newton(masses)
    lin = linearize(m, np.zeros(m.nx), np.zeros(m.nu))
    assert lin["time"] == "continuous" and m.dt == DT
    np.testing.assert_array_equal(lin["A"], A)
    np.testing.assert_array_equal(lin["B"], B)
    (xlb, xub), (ulb, uub) = m.bounds["x"], m.bounds["u"]
    np.testing.assert_array_equal(xub[:masses], 4.0)
    np.testing.assert_array_equal(xlb[:masses], -4.0)
    assert np.all(np.isinf(xub[masses:])) and np.all(np.isinf(xlb[masses:]))
    np.testing.assert_array_equal(uub, 0.5)
    np.testing.assert_array_equal(ulb, -0.5)


def test_lmpc_samples_the_chain_and_takes_the_dare_weight(tmp_path):
    d = linear_mpc_data(problem(tmp_path, 4, "lmpc"))
    Ad, Bd = sampled(*newton(4), DT)
    np.testing.assert_allclose(d.A, Ad, rtol=0, atol=1e-12)
    np.testing.assert_allclose(d.B, Bd, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(d.Q, np.eye(8))
    np.testing.assert_array_equal(d.R, np.eye(2))
    P = sl.solve_discrete_are(Ad, Bd, np.eye(8), np.eye(2))
    np.testing.assert_allclose(d.P, P, rtol=1e-9, atol=1e-9)
    assert d.N == 20


def test_nmpc_costs_are_identity_weights_and_dare_terminal(tmp_path):
    p = problem(tmp_path, 4, "nmpc")
    m, obj = p.controller_model, p.objective
    x, u = ca.SX.sym("x", m.nx), ca.SX.sym("u", m.nu)
    xu = ca.vertcat(x, u)
    stage = obj.stage(0.0, x, m.z0, u, m.p_values, DT)
    terminal = obj.terminal(0.0, x, m.z0, m.p_values)
    Hl = np.array(ca.evalf(ca.substitute(ca.hessian(stage, xu)[0], xu, ca.DM.zeros(xu.shape[0]))))
    He = np.array(ca.evalf(ca.substitute(ca.hessian(terminal, x)[0], x, ca.DM.zeros(m.nx))))
    np.testing.assert_allclose(Hl / 2, np.eye(10), atol=1e-12)
    Ad, Bd = sampled(*newton(4), DT)
    np.testing.assert_allclose(He / 2, sl.solve_discrete_are(Ad, Bd, np.eye(8), np.eye(2)), rtol=1e-9, atol=1e-9)
