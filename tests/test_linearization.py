"""Linearization against analytic Jacobians; equilibria against closed forms; ZOH against scipy's expm."""

import json

import numpy as np
import pytest
import scipy.linalg as sl
from typer.testing import CliRunner

from hilo_cli.cli.app import app
from hilo_cli.loop.problem import load_problem
from hilo_cli.model.linearization import equilibrium, linearize, zero_order_hold

from helpers import PROBLEMS


def bike_jacobians(v, phi, delta, lr=1.4, lf=1.8):
    r = lr / (lr + lf)
    beta = np.arctan(r * np.tan(delta))
    dbeta = r / np.cos(delta) ** 2 / (1 + (r * np.tan(delta)) ** 2)
    s, c = np.sin(phi + beta), np.cos(phi + beta)
    A = np.array([[0, 0, c, -v * s],
                  [0, 0, s, v * c],
                  [0, 0, 0, 0],
                  [0, 0, np.sin(beta) / lr, 0]])
    B = np.array([[0, -v * s * dbeta],
                  [0, v * c * dbeta],
                  [1, 0],
                  [0, v / lr * np.cos(beta) * dbeta]])
    return A, B


@pytest.mark.parametrize("v,phi,delta", [(2.0, 0.3, 0.1), (0.5, -1.2, -0.4), (3.0, 2.5, 0.0)])
def test_bike_linearization_equals_analytic_jacobian(v, phi, delta):
    m = load_problem(PROBLEMS / "bike_setpoint.yaml").model
    lin = linearize(m, [1.0, -2.0, v, phi], [0.3, delta])
    A, B = bike_jacobians(v, phi, delta)
    np.testing.assert_allclose(lin["A"], A, atol=1e-12)
    np.testing.assert_allclose(lin["B"], B, atol=1e-12)
    np.testing.assert_array_equal(lin["C"], np.eye(4))  # no outputs declared: all states measured
    np.testing.assert_array_equal(lin["D"], np.zeros((4, 2)))


def test_dae_linearization_eliminates_the_algebraic_variable():
    m = load_problem(PROBLEMS / "tank_dae.yaml").model
    h, k, area = 1.7, 0.2, 1.0
    lin = linearize(m, [h], [0.25], z=[k * np.sqrt(h)])
    a = -k / (2 * np.sqrt(h) * area)
    np.testing.assert_allclose(lin["A"], [[a]], rtol=1e-12)
    np.testing.assert_allclose(lin["B"], [[1 / area]], rtol=1e-12)
    np.testing.assert_allclose(lin["C"], [[a]], rtol=1e-12)  # the output fill_rate = (q_in - q_out)/area
    np.testing.assert_allclose(lin["D"], [[1 / area]], rtol=1e-12)


def test_equilibrium_of_the_tank():
    m = load_problem(PROBLEMS / "tank_dae.yaml").model
    x = equilibrium(m, [0.3], x_guess=[1.0], z_guess=[0.2])
    assert x[0] == pytest.approx((0.3 / 0.2) ** 2, rel=1e-10)


def test_equilibrium_failure_is_reported():
    m = load_problem(PROBLEMS / "bike_setpoint.yaml").model  # px, py never settle: singular Jacobian
    with pytest.raises(ValueError, match="no equilibrium can be computed"):
        equilibrium(m, [0.0, 0.0], x_guess=[0, 0, 1, 0])


def test_zero_order_hold_matches_closed_forms():
    """Double integrator, first-order lag and harmonic oscillator: their sampled matrices in closed form."""
    dt = 0.7
    Ad, Bd = zero_order_hold(np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]]), dt)
    np.testing.assert_allclose(Ad, [[1.0, dt], [0.0, 1.0]], rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(Bd, [[dt ** 2 / 2], [dt]], rtol=1e-14)
    a, b = -2.5, 3.0
    Ad, Bd = zero_order_hold(np.array([[a]]), np.array([[b]]), dt)
    np.testing.assert_allclose(Ad, [[np.exp(a * dt)]], rtol=1e-14)
    np.testing.assert_allclose(Bd, [[(np.exp(a * dt) - 1) / a * b]], rtol=1e-13)
    w = 4.0  # x'' = -w^2 x + u
    Ad, Bd = zero_order_hold(np.array([[0.0, 1.0], [-w * w, 0.0]]), np.array([[0.0], [1.0]]), dt)
    c, s = np.cos(w * dt), np.sin(w * dt)
    np.testing.assert_allclose(Ad, [[c, s / w], [-w * s, c]], rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(Bd, [[(1 - c) / w ** 2], [s / w]], rtol=1e-12, atol=1e-13)


def test_discrete_linear_model_linearizes_to_its_matrices():
    m = load_problem(PROBLEMS / "double_integrator_discrete.yaml").model
    lin = linearize(m, [0.3, 0.1], [0.2])
    np.testing.assert_array_equal(lin["A"], [[1, 0.1], [0, 1]])
    np.testing.assert_array_equal(lin["B"], [[0.005], [0.1]])


def test_cli_linearize_discrete():
    r = CliRunner().invoke(app, ["linearize", str(PROBLEMS / "bike_setpoint.yaml"), "--at", "v=2", "--at",
                                 "phi=0.3", "--at", "delta=0.1", "--discrete"])
    assert r.exit_code == 0, r.output
    out = json.loads(r.output)
    A, B = bike_jacobians(2.0, 0.3, 0.1)
    M = sl.expm(np.block([[A, B], [np.zeros((2, 6))]]) * 0.05)
    np.testing.assert_allclose(out["A"], M[:4, :4], atol=1e-12)
    np.testing.assert_allclose(out["B"], M[:4, 4:], atol=1e-12)
    assert out["time"] == "discrete"


def test_cli_linearize_bad_point():
    r = CliRunner().invoke(app, ["linearize", str(PROBLEMS / "bike_setpoint.yaml"), "--at", "speed=2"])
    assert r.exit_code == 2
    assert "'speed' is not a state, input or algebraic variable" in r.output


def test_cli_linearize_at_an_equilibrium():
    """The tank at the inflow q_in = 0.3: the level where k sqrt(h) = q_in (h = 2.25, q_out = 0.3), and there
    dh/dt = (q_in - k sqrt(h))/area linearizes to A = -k/(2 sqrt(h) area), B = 1/area (by hand), and so does the
    fill rate."""
    r = CliRunner().invoke(app, ["linearize", str(PROBLEMS / "tank_dae.yaml"), "--at", "q_in=0.3", "--at", "h=1",
                                 "--equilibrium"])
    assert r.exit_code == 0, r.output
    out = json.loads(r.output)
    k, area = 0.2, 1.0
    h = (0.3 / k) ** 2
    assert out["x"] == pytest.approx([h], rel=1e-10) and out["u"] == [0.3]
    np.testing.assert_allclose(out["A"], [[-k / (2 * np.sqrt(h) * area)]], rtol=1e-10)
    np.testing.assert_allclose(out["B"], [[1 / area]], rtol=1e-10)
    assert out["outputs"] == ["fill_rate"]  # (q_in - q_out)/area, q_out eliminated through 0 = q_out - k sqrt(h)
    np.testing.assert_allclose(out["C"], [[-k / (2 * np.sqrt(h) * area)]], rtol=1e-10)
    np.testing.assert_allclose(out["D"], [[1 / area]], rtol=1e-10)
    r = CliRunner().invoke(app, ["linearize", str(PROBLEMS / "bike_setpoint.yaml"), "--equilibrium"])
    assert r.exit_code == 2 and "no equilibrium can be computed" in r.output  # px, py never settle
