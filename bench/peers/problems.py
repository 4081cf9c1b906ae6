"""The two benchmark problems written once in plain CasADi, for the peers (hilo reads its own specs).

Bike set point ("box"): dt 0.05, N 20, |a| <= 1, |delta| <= 0.5, stage and terminal cost 10 (v - 2)^2 plus
1e-6 delta^2, 100 steps from rest. Path following: the ellipse px = 30 - 14 cos(theta), py = 30 - 16 sin(theta),
theta' = u_pf in [0.1, 2], weights 10 on px, py, 1e-3 on a and delta, 1 on (u_pf - 1)^2, references held at
theta = 2 pi, |a| <= 10, |delta| <= 0.6, 200 steps from rest at (16, 30) heading -pi/2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

LR, LF = 1.4, 1.8


def bike_rhs(x, u):
    px, py, v, phi = (x[i] for i in range(4))
    a, delta = u[0], u[1]
    beta = ca.atan(LR / (LR + LF) * ca.tan(delta))
    return ca.vertcat(v * ca.cos(phi + beta), v * ca.sin(phi + beta), a, v / LR * ca.sin(beta))


@dataclass
class Problem:
    name: str
    dt: float
    N: int
    steps: int
    x0: np.ndarray
    u_lb: np.ndarray
    u_ub: np.ndarray
    path: dict | None = None  # speed bounds, reference, weight, end
    spec: str = ""
    overrides: list = field(default_factory=list)

    def stage_cost(self, x, u, theta=None, upf=None):
        if self.path is None:
            return 10 * (x[2] - 2) ** 2 + 1e-6 * u[1] ** 2
        th = ca.fmin(theta, self.path["end"])
        return (10 * (x[0] - (30 - 14 * ca.cos(th))) ** 2 + 10 * (x[1] - (30 - 16 * ca.sin(th))) ** 2
                + 1e-3 * u[0] ** 2 + 1e-3 * u[1] ** 2 + self.path["weight"] * (upf - self.path["ref"]) ** 2)

    def terminal_cost(self, x, theta=None):
        if self.path is None:
            return 10 * (x[2] - 2) ** 2
        th = ca.fmin(theta, self.path["end"])
        return 10 * (x[0] - (30 - 14 * ca.cos(th))) ** 2 + 10 * (x[1] - (30 - 16 * ca.sin(th))) ** 2


BIKE = Problem("bike_setpoint", 0.05, 20, 100, np.zeros(4), np.array([-1.0, -0.5]), np.array([1.0, 0.5]),
               spec="problems/bike_setpoint.yaml")
PATH = Problem("bike_path_following", 0.05, 20, 200, np.array([16.0, 30.0, 0.0, -math.pi / 2]),
               np.array([-10.0, -0.6]), np.array([10.0, 0.6]),
               path={"min": 0.1, "max": 2.0, "ref": 1.0, "weight": 1.0, "end": 2 * math.pi},
               spec="problems/bike_path_following.yaml",
               overrides=["controller.path.end=6.283185307179586", "simulation.steps=200"])


def rk4(rhs, nx: int, nu: int, dt: float) -> ca.Function:
    """One classical Runge-Kutta step of x' = rhs(x, u) over dt, as a CasADi function (x, u) -> x+."""
    x, u = ca.SX.sym("x", nx), ca.SX.sym("u", nu)
    k1 = rhs(x, u)
    k2 = rhs(x + dt / 2 * k1, u)
    k3 = rhs(x + dt / 2 * k2, u)
    k4 = rhs(x + dt * k3, u)
    return ca.Function("rk4", [x, u], [x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])


def rk4_step(dt: float) -> ca.Function:
    return rk4(bike_rhs, 4, 2, dt)


class Plant:
    """The same CVODES plant for every tool (tolerance 1e-10)."""

    def __init__(self, dt: float):
        x, u = ca.SX.sym("x", 4), ca.SX.sym("u", 2)
        self.F = ca.integrator("plant", "cvodes", {"x": x, "u": u, "ode": bike_rhs(x, u)}, 0.0, dt,
                               {"abstol": 1e-10, "reltol": 1e-10})

    def step(self, x, u):
        return np.array(self.F(x0=x, u=u)["xf"]).ravel()
