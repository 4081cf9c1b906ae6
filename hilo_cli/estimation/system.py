"""What an estimator sees of a model: the step x_{k+1} = f(x_k, u_k, p, t_k) over one sampling interval (the
model's discretization, or a discrete model's own update), the measurements y = h(x, u, p, t) (the model's
outputs, or the chosen ones), their Jacobians, and the step mapped over many points at once (sigma points,
particles: one CasADi call, not a Python loop)."""

from __future__ import annotations

import casadi as ca
import numpy as np

from hilo_cli.model.discretization import step_function
from hilo_cli.model.dynamic_model import DynamicModel


class EstimationSystem:
    """f, h and their Jacobians A = df/dx, H = dh/dx as CasADi functions of (x, u, p, t)."""

    def __init__(self, model: DynamicModel, measurements: list[str] | None = None, disc=None):
        if model.nz:
            raise ValueError("the Kalman filters need a model without algebraic variables")
        names = list(model.outputs) if measurements is None else list(measurements)
        missing = [n for n in names if n not in model.outputs]
        if missing:
            raise ValueError(f"'{missing[0]}' is not an output of the model")
        if not names:
            raise ValueError("the model has no outputs to measure")
        self.model, self.measurements = model, names
        self.nx, self.nu, self.ny = model.nx, model.nu, len(names)
        x, u = ca.SX.sym("x", model.nx), ca.SX.sym("u", model.nu)
        p, t = ca.SX.sym("p", model.np_), ca.SX.sym("t")
        step = step_function(model, disc)
        xn = step(x, ca.SX(0, 1), u, p, t, model.dt)[0]
        h_all = ca.Function("h_all", [model.t, model.x, model.z, model.u, model.p], [model.h])
        y = h_all(t, x, ca.SX(0, 1), u, p)
        y = ca.vertcat(*[y[model.outputs.index(n)] for n in names])
        self.f = ca.Function("f", [x, u, p, t], [xn])
        self.A = ca.Function("A", [x, u, p, t], [ca.jacobian(xn, x)])
        self.B = ca.Function("B", [x, u, p, t], [ca.jacobian(xn, u)])
        self.h = ca.Function("h", [x, u, p, t], [y])
        self.H = ca.Function("H", [x, u, p, t], [ca.jacobian(y, x)])
        self.D = ca.Function("D", [x, u, p, t], [ca.jacobian(y, u)])
        self._maps: dict = {}

    def f_many(self, X: np.ndarray, u, p, t) -> np.ndarray:
        """f of each row of X (n x nx), in one call."""
        return self._mapped("f", len(X))(X.T, u, p, t).full().T

    def h_many(self, X: np.ndarray, u, p, t) -> np.ndarray:
        return self._mapped("h", len(X))(X.T, u, p, t).full().T

    def _mapped(self, which: str, n: int) -> ca.Function:
        key = (which, n)
        if key not in self._maps:
            fn = self.f if which == "f" else self.h
            self._maps[key] = fn.map(n)  # u, p and t, given once, apply to every point
        return self._maps[key]
