"""Moving horizon estimation against independent references: the Kalman filter (linear-Gaussian, the arrival
cost from the filter's covariance), the batch least-squares solution (the window covering all data, no arrival
cost), the truth of a noise-free plant (Rawlings and Mayne's reaction, an estimated parameter), and the same
model written as an ODE (estimators on a DAE)."""

import csv

import numpy as np
import pytest
from test_estimation_filters import LINEAR, Q3, R2, noisy_run
from typer.testing import CliRunner

from hilo_cli.cli.app import app
from hilo_cli.estimation.gauss_newton import box_qp
from hilo_cli.estimation.kalman import KalmanFilter
from hilo_cli.estimation.mhe import MovingHorizonEstimator
from hilo_cli.estimation.system import EstimationSystem

from helpers import LQ_A, LQ_B, PROBLEMS, problem_from_text

C = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


def linear_data(steps, seed=5):
    system = EstimationSystem(problem_from_text(LINEAR).model)
    U = np.random.default_rng(4).normal(size=(steps, 2))
    X, Y = noisy_run(system, [1.0, -1.0, 0.5], U, Q3, R2, seed)
    return system, U, X, Y


@pytest.mark.parametrize("horizon", [1, 8])
def test_mhe_with_the_kalman_arrival_cost_is_the_kalman_filter(horizon):
    system, U, _, Y = linear_data(60)
    x0, P0 = np.zeros(3), np.eye(3) * 0.5
    kf = KalmanFilter(system, x0, P0, Q3, R2)
    mhe = MovingHorizonEstimator(system, x0, P0, Q3, R2, horizon=horizon, arrival="ekf")
    for y, u in zip(Y, U):
        kf.update(y, u)
        mhe.update(y, u)
        assert mhe.success
        assert np.max(np.abs(mhe.x - kf.x)) < 1e-6 and np.max(np.abs(mhe.P - kf.P)) < 1e-6
        assert np.max(np.abs(mhe.innovation - kf.innovation)) < 1e-6 and np.max(np.abs(mhe.S - kf.S)) < 1e-6
        kf.predict(u)
        mhe.predict(u)
        assert np.max(np.abs(mhe.x - kf.x)) < 1e-6 and np.max(np.abs(mhe.P - kf.P)) < 1e-6


def batch_least_squares(Y, U, k):
    """The states x_0..x_k minimizing the whitened residuals of y_0..y_k and of the k process steps, by lstsq."""
    A, B, n = np.array(LQ_A), np.array(LQ_B), 3
    Lr, Lq = (np.linalg.cholesky(np.linalg.inv(M)).T for M in (R2, Q3))
    rows, rhs = [], []
    for i in range(k + 1):
        row = np.zeros((2, n * (k + 1)))
        row[:, n * i:n * i + n] = Lr @ C
        rows.append(row)
        rhs.append(Lr @ Y[i])
        if i < k:
            row = np.zeros((n, n * (k + 1)))
            row[:, n * i:n * i + n], row[:, n * i + n:n * i + 2 * n] = -Lq @ A, Lq
            rows.append(row)
            rhs.append(Lq @ B @ U[i])
    M, b = np.vstack(rows), np.concatenate(rhs)
    assert np.linalg.matrix_rank(M) == n * (k + 1)
    return np.linalg.lstsq(M, b, rcond=None)[0].reshape(k + 1, n)


def test_full_horizon_mhe_without_arrival_cost_is_batch_least_squares():
    steps = 30
    system, U, _, Y = linear_data(steps, seed=7)
    mhe = MovingHorizonEstimator(system, np.zeros(3), np.eye(3), Q3, R2, horizon=steps, arrival="none")
    for k, (y, u) in enumerate(zip(Y, U)):
        mhe.update(y, u)
        if k >= 2:  # from three samples on, the data alone determine every state of the window
            ref = batch_least_squares(Y, U, k)
            assert np.max(np.abs(mhe.X[:, steps - k:].T - ref)) < 1e-8, k
        mhe.predict(u)


def test_box_qp_is_the_bounded_least_squares_solution():
    scipy_optimize = pytest.importorskip("scipy.optimize")
    rng = np.random.default_rng(0)
    for _ in range(50):
        J, r = rng.normal(size=(12, 6)), rng.normal(size=12)
        lo, hi = -rng.uniform(0, 0.5, 6), rng.uniform(0, 0.5, 6)
        d = box_qp(J.T @ J, J.T @ r, lo, hi)
        ref = scipy_optimize.lsq_linear(J, -r, bounds=(lo, hi), method="bvls", tol=1e-14).x
        assert np.max(np.abs(d - ref)) < 1e-9


def run(tmp_path, spec, *sets):
    r = CliRunner().invoke(app, ["run", str(spec), "--out", str(tmp_path), "--no-plots",
                                 *sum((["--set", s] for s in sets), [])])
    assert r.exit_code == 0, r.output
    with open(tmp_path / "trajectory.csv") as f:
        rows = list(csv.DictReader(f))[:-1]
    truth = np.array([[float(row[s]) for s in ("cA", "cB", "cC")] for row in rows])
    est = np.array([[float(row[f"est_{s}"]) for s in ("cA", "cB", "cC")] for row in rows])
    return truth, est, rows


def settled(err, tol=1e-3):
    """The first step after which the error stays below tol."""
    above = np.flatnonzero(err >= tol)
    return int(above[-1] + 1) if len(above) else 0


def test_mhe_reaction_stays_nonnegative_and_ends_at_the_truth(tmp_path):
    """problems/mhe_reaction.yaml from the guess (1, 0, 4): the estimates stay >= 0, end within 1e-5 of the
    (noise-free) truth and settle below 1e-3 once the window has filled; the EKF on the same data goes
    negative and is still far off after 120 steps, as the literature reports."""
    truth, est, _ = run(tmp_path / "mhe", PROBLEMS / "mhe_reaction.yaml")
    err = np.abs(est - truth).max(axis=1)
    assert est.min() >= 0.0 and err[-1] < 1e-5
    assert settled(err) <= 25
    _, smoothed, _ = run(tmp_path / "smoothed", PROBLEMS / "mhe_reaction.yaml", "estimator.arrival=smoothed")
    err = np.abs(smoothed - truth).max(axis=1)
    assert smoothed.min() >= 0.0 and err[-1] < 1e-5 and settled(err) <= 30
    truth_e, ekf, _ = run(tmp_path / "ekf", PROBLEMS / "mhe_reaction_ekf.yaml")
    assert np.array_equal(truth, truth_e)
    assert ekf.min() < -0.1 and np.abs(ekf - truth_e).max(axis=1)[-1] > 0.01


TANK = """hilo: 1
name: tank
model:
  dt: 0.5
  states: {h: {}}
  inputs: {q_in: {}}
  parameters: {area: {value: 1.5}, k: {value: 0.2}}
  equations: |
    dh/dt = (q_in - q_out)/area
    QOUT
  outputs: {level: {expr: h}, outflow: {expr: QEXPR}}
  x0: {h: 1.0}
"""
DAE = TANK.replace("algebraic", "").replace("QOUT", "0 = q_out - k*sqrt(h)").replace("QEXPR", "q_out").replace(
    "  states: {h: {}}", "  states: {h: {}}\n  algebraic: {q_out: {}}") + "  z0: {q_out: 0.2}\n"
ODE = TANK.replace("    QOUT\n", "").replace("QEXPR", '"k*sqrt(h)"').replace("(q_in - q_out)", "(q_in - k*sqrt(h))")


@pytest.mark.parametrize("kind", ["ekf", "mhe"])
def test_estimators_on_a_dae_equal_them_on_the_same_model_as_an_ode(kind):
    """The tank's outflow as an algebraic variable (solved by Newton inside each step and at each
    measurement) or substituted into an ODE: the same estimates."""
    dae, ode = (EstimationSystem(problem_from_text(t).model) for t in (DAE, ODE))
    assert dae.model.nz == 1 and ode.model.nz == 0
    U = 0.15 + 0.05 * np.sin(np.arange(80) * 0.3)[:, None]
    X, Y = noisy_run(ode, [1.0], U, np.eye(1) * 1e-6, np.diag([1e-4, 1e-6]), 3)
    args = ([0.6], np.eye(1) * 0.5, np.eye(1) * 1e-5, np.diag([1e-4, 1e-6]))
    if kind == "ekf":
        a, b = KalmanFilter(dae, *args), KalmanFilter(ode, *args)
    else:
        a, b = (MovingHorizonEstimator(s, *args, horizon=10, lb=[0.0]) for s in (dae, ode))
    for y, u in zip(Y, U):
        for est in (a, b):
            est.update(y, u)
        assert abs(a.x[0] - b.x[0]) < 1e-8 and abs(a.P[0, 0] - b.P[0, 0]) < 1e-8
        last = a.x[0]
        for est in (a, b):
            est.predict(u)
        assert abs(a.x[0] - b.x[0]) < 1e-8 and abs(a.P[0, 0] - b.P[0, 0]) < 1e-8
    assert abs(last - X[-1, 0]) < 0.01


@pytest.mark.parametrize("kind", ["ekf", "ukf", "mhe"])
def test_an_estimated_parameter_converges_to_the_plants(kind):
    """The tank's outflow coefficient k (0.2 in the plant) estimated with the level from the guess 0.1, on
    noise-free measurements of the level under a varying inflow: every estimator ends at the plant's value."""
    from hilo_cli.estimation.ukf import UnscentedKalmanFilter

    plant = EstimationSystem(problem_from_text(ODE).model, ["level"])
    U = 0.15 + 0.05 * np.sin(np.arange(150) * 0.3)[:, None]
    X, Y = noisy_run(plant, [1.0], U, np.zeros((1, 1)), np.zeros((1, 1)), 0)
    system = EstimationSystem(problem_from_text(ODE).model, ["level"], parameters=["k"])
    assert system.names == ["h", "k"]
    x0 = system.initial([0.8], [1.5, 0.1])
    args = (x0, np.diag([0.1, 0.01]), np.diag([1e-8, 1e-8]), np.eye(1) * 1e-6)
    est = {"ekf": lambda: KalmanFilter(system, *args), "ukf": lambda: UnscentedKalmanFilter(system, *args),
           "mhe": lambda: MovingHorizonEstimator(system, *args, horizon=10, lb=[0.0, 0.0])}[kind]()
    for y, u in zip(Y, U):
        est.update(y, u)
        last = est.x.copy()
        est.predict(u)
    assert abs(last[1] - 0.2) < 1e-4 and abs(last[0] - X[-1, 0]) < 1e-4
