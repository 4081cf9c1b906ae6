"""Simulation against independent references: the matrix exponential (scipy) for a linear ODE, the analytic
solution of a DAE. Tolerances follow each method's order."""

import numpy as np
import pytest
import scipy.linalg as sl

from hilo_cli.model.plant import simulate
from hilo_cli.spec.model import Discretization

from helpers import problem_from_text

LINEAR = """hilo: 1
name: lin
model:
  dt: {dt}
  states: {{x1: {{}}, x2: {{}}}}
  inputs: {{u: {{}}}}
  equations: |
    dx1/dt = x2
    dx2/dt = -2*x1 - 0.5*x2 + u
  x0: {{x1: 1, x2: -0.5}}
"""
A = np.array([[0.0, 1.0], [-2.0, -0.5]])
B = np.array([[0.0], [1.0]])
T_END = 4.0


def exact(dt: float, u: np.ndarray) -> np.ndarray:
    M = sl.expm(np.block([[A, B], [np.zeros((1, 3))]]) * dt)
    Ad, Bd = M[:2, :2], M[:2, 2:]
    x = np.array([1.0, -0.5])
    out = [x]
    for uk in u:
        x = Ad @ x + Bd[:, 0] * uk
        out.append(x)
    return np.array(out)


def error(dt: float, integrator: str, disc=None) -> float:
    n = int(round(T_END / dt))
    u = np.sin(0.7 * np.arange(n) * dt)  # piecewise-constant, time-varying input
    m = problem_from_text(LINEAR.format(dt=dt)).model
    X = simulate(m, u.reshape(-1, 1), integrator=integrator, disc=disc)
    return float(np.abs(X - exact(dt, u)).max())


@pytest.mark.parametrize("method,order", [("euler", 1), ("midpoint", 2), ("heun", 2), ("rk3", 3), ("rk4", 4)])
def test_runge_kutta_converges_at_its_order(method, order):
    d = Discretization(method=method)
    e1, e2 = error(0.1, "discretization", d), error(0.05, "discretization", d)
    assert e1 < 3.0 * 0.1 ** order
    observed = np.log2(e1 / e2)
    assert observed == pytest.approx(order, abs=0.3)


@pytest.mark.parametrize("scheme,degree,order", [("radau", 2, 3), ("radau", 3, 5), ("legendre", 2, 4),
                                                 ("legendre", 3, 6)])
def test_collocation_converges_at_its_order(scheme, degree, order):
    d = Discretization(method="collocation", scheme=scheme, degree=degree)
    e1, e2 = error(0.2, "discretization", d), error(0.1, "discretization", d)
    assert e1 < 0.2 ** order
    assert np.log2(e1 / e2) == pytest.approx(order, abs=0.5)


def test_cvodes_matches_matrix_exponential():
    assert error(0.1, "cvodes") < 1e-8


def test_substeps_reduce_the_error():
    one = error(0.2, "discretization", Discretization(method="rk4"))
    four = error(0.2, "discretization", Discretization(method="rk4", substeps=4))
    assert four < one / 100


DAE = """hilo: 1
name: dae
model:
  dt: 0.1
  states: {x: {}}
  algebraic: {z: {}}
  equations: |
    dx/dt = -z(t)
    0 = z - x^2
  x0: {x: 2}
  z0: {z: 3.5}
"""


@pytest.mark.parametrize("integrator,disc,tol", [
    ("idas", None, 1e-8),
    ("discretization", Discretization(method="collocation", scheme="radau", degree=3), 1e-7),
    ("discretization", Discretization(method="collocation", scheme="legendre", degree=3), 1e-8),
    ("discretization", Discretization(method="rk4"), 1e-4),
])
def test_dae_matches_analytic_solution(integrator, disc, tol):
    """x' = -x^2 written as a DAE; x(t) = x0 / (1 + x0 t), and z = x^2 all along."""
    p = problem_from_text(DAE)
    from hilo_cli.model.plant import Plant

    plant = Plant(p.model, integrator=integrator, disc=disc)
    x = p.model.x0.copy()
    z = plant.consistent_z(x, np.zeros(0), 0.0)
    assert z[0] == pytest.approx(4.0, abs=1e-10)  # made consistent from the guess 3.5
    for k in range(30):
        x = plant.step(x, np.zeros(0), k * 0.1)
        t = (k + 1) * 0.1
        assert x[0] == pytest.approx(2 / (1 + 2 * t), abs=tol)
        assert plant.z[0] == pytest.approx(x[0] ** 2, abs=10 * tol)


def test_time_variant_model_against_closed_form():
    """dx/dt = cos(t): x(t) = x0 + sin(t), by cvodes and by the model's collocation."""
    text = """hilo: 1
name: tv
model:
  dt: 0.25
  states: {x: {}}
  equations: 'dx/dt = cos(t)'
  x0: {x: 1}
"""
    m = problem_from_text(text).model
    assert m.time_variant
    t = np.arange(21) * 0.25
    for integ in ("cvodes", "discretization"):
        X = simulate(m, np.zeros((20, 0)), integrator=integ)
        assert np.abs(X[:, 0] - (1 + np.sin(t))).max() < 1e-7


def test_discrete_model_is_its_own_update():
    text = """hilo: 1
name: d
model:
  time: discrete
  dt: 1
  states: {x: {}}
  inputs: {u: {}}
  parameters: {a: 0.5}
  equations: 'x(k+1) = a*x + u'
  x0: {x: 8}
"""
    m = problem_from_text(text).model
    X = simulate(m, np.ones((3, 1)))
    assert X[:, 0].tolist() == [8.0, 5.0, 3.5, 2.75]
