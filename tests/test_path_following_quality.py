"""Path following to the path's end, the NMPC benchmark's problem (bench/peers/problems.py, PATH): the bike
follows px = 30 - 14 cos(theta), py = 30 - 16 sin(theta) from rest for one lap (path.end = 2 pi), N 20,
200 steps. Two references that do not come from hilo: the distance to the ellipse by dense sampling, and
the same optimal control problem over the whole run, written here in plain CasADi and solved by IPOPT at
once. On this problem do-mpc and HILO-MPC stay within 0.010-0.021 m of the path
(bench/results/nmpc_peers.txt); hilo's shifted warm start of the path variable strayed 0.148 m and its
closed-loop cost was 2.7 times the whole-run optimum."""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from hilo_cli.loop.closed_loop import run_closed_loop
from hilo_cli.loop.problem import load_problem

SPEC = Path(__file__).resolve().parents[1] / "problems" / "bike_path_following.yaml"
END, DT, STEPS = 2 * np.pi, 0.05, 200


def ellipse_distance(px: np.ndarray, py: np.ndarray) -> np.ndarray:
    th = np.linspace(0.0, 2 * np.pi, 40001)
    cx, cy = 30 - 14 * np.cos(th), 30 - 16 * np.sin(th)
    return np.sqrt(np.min((px[:, None] - cx) ** 2 + (py[:, None] - cy) ** 2, axis=1))


def stage_cost(x, u, theta, speed):
    """The benchmark's stage cost, written out (numbers or CasADi symbols)."""
    th = ca.fmin(theta, END)
    return (10 * (x[0] - (30 - 14 * ca.cos(th))) ** 2 + 10 * (x[1] - (30 - 16 * ca.sin(th))) ** 2
            + 1e-3 * (u[0] ** 2 + u[1] ** 2) + (speed - 1) ** 2)


def whole_run_optimum() -> float:
    """The OCP over all 200 steps (RK4, the same cost and bounds), from a guess that moves theta along the path
    with a smooth start and stop over 8 s."""
    xs, us = ca.SX.sym("x", 4), ca.SX.sym("u", 2)

    def rhs(x, u):
        beta = ca.atan(1.4 / 3.2 * ca.tan(u[1]))
        return ca.vertcat(x[2] * ca.cos(x[3] + beta), x[2] * ca.sin(x[3] + beta), u[0], x[2] / 1.4 * ca.sin(beta))

    k1 = rhs(xs, us)
    k2 = rhs(xs + DT / 2 * k1, us)
    k3 = rhs(xs + DT / 2 * k2, us)
    k4 = rhs(xs + DT * k3, us)
    F = ca.Function("F", [xs, us], [xs + DT / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])
    opti = ca.Opti()
    X, U = opti.variable(5, STEPS + 1), opti.variable(3, STEPS)
    J = 0
    for k in range(STEPS):
        opti.subject_to(X[:4, k + 1] == F(X[:4, k], U[:2, k]))
        opti.subject_to(X[4, k + 1] == X[4, k] + DT * U[2, k])
        J += stage_cost(X[:, k], U[:, k], X[4, k], U[2, k])
    thN = ca.fmin(X[4, STEPS], END)
    J += 10 * (X[0, STEPS] - (30 - 14 * ca.cos(thN))) ** 2 + 10 * (X[1, STEPS] - (30 - 16 * ca.sin(thN))) ** 2
    opti.subject_to(X[:, 0] == [16, 30, 0, -np.pi / 2, 0])
    opti.subject_to(opti.bounded(-10, U[0, :], 10))
    opti.subject_to(opti.bounded(-0.6, U[1, :], 0.6))
    opti.subject_to(opti.bounded(0.1, U[2, :], 2))
    opti.minimize(J)
    t = np.arange(STEPS + 1) * DT
    s = np.clip(t / 8.0, 0, 1)
    th = np.where(t > 8.0, END + t - 8.0, END * (3 * s ** 2 - 2 * s ** 3))
    thc = np.minimum(th, END)
    opti.set_initial(X[0, :], 30 - 14 * np.cos(thc))
    opti.set_initial(X[1, :], 30 - 16 * np.sin(thc))
    opti.set_initial(X[2, :], np.hypot(14 * np.sin(thc), 16 * np.cos(thc)) * np.gradient(thc, DT))
    opti.set_initial(X[3, :], np.unwrap(np.arctan2(-16 * np.cos(thc), 14 * np.sin(thc))))
    opti.set_initial(X[4, :], th)
    opti.set_initial(U[2, :], np.clip(np.diff(th) / DT, 0.1, 2))
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "sb": "yes", "max_iter": 3000})
    return float(opti.solve().value(J))


@pytest.fixture(scope="module")
def loop():
    problem = load_problem(SPEC, [f"controller.path.end={END!r}", f"simulation.steps={STEPS}",
                                  "model.discretization.method=rk4"])
    return run_closed_loop(problem)


def test_follows_the_path_to_its_end_as_closely_as_the_peers(loop):
    res = loop
    assert res.success
    d = ellipse_distance(res.X[:, 0], res.X[:, 1])
    assert d[20:].max() < 0.02  # after the first second; do-mpc and HILO-MPC: 0.010-0.021 m
    assert np.hypot(res.X[-1, 0] - 16, res.X[-1, 1] - 30) < 1e-2  # it stops at the path's end point


def test_closed_loop_cost_is_near_the_whole_run_optimum(loop):
    res = loop
    th, speed = np.asarray(res.extra["theta"]), np.asarray(res.extra["theta_speed"])
    n = res.steps
    closed = sum(float(stage_cost(res.X[k], res.U[k], float(th[k]), float(speed[k]))) for k in range(n))
    best = whole_run_optimum()  # 23.2 (a local optimum; from the peers' closed loops IPOPT ends at 23.0-23.1)
    # a receding 1 s horizon cannot match the optimum over 10 s; the shifted warm start cost 2.7 times it
    assert best <= closed <= 1.25 * best
