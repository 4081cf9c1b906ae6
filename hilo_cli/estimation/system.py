"""What an estimator sees of a model: the step x_{k+1} = f(x_k, u_k, p, t_k) over one sampling interval (the
model's discretization, or a discrete model's own update), the measurements y = h(x, u, p, t) (the model's
outputs, or the chosen ones), their Jacobians, and the step mapped over many points at once (sigma points,
particles: one CasADi call, not a Python loop).

Estimated parameters join the state: x = (model states, chosen parameters), the parameters constant over a
step (a random walk when the estimator's Q gives them noise). A DAE's algebraic variables are solved inside
the step and, for the outputs, at the measurement (Newton from the model's z0)."""

from __future__ import annotations

import casadi as ca
import numpy as np

from hilo_cli.estimation.buffered import Buffered
from hilo_cli.model.discretization import _z_solver, step_function
from hilo_cli.model.dynamic_model import DynamicModel


class EstimationSystem:
    """f, h and their Jacobians A = df/dx, H = dh/dx as CasADi functions of (x, u, p, t); p is the model's
    whole parameter vector (the estimated entries come from x instead)."""

    def __init__(self, model: DynamicModel, measurements: list[str] | None = None, disc=None,
                 parameters: list[str] | None = None):
        names = list(model.outputs) if measurements is None else list(measurements)
        missing = [n for n in names if n not in model.outputs]
        if missing:
            raise ValueError(f"'{missing[0]}' is not an output of the model")
        if not names:
            raise ValueError("the model has no outputs to measure")
        estimated = list(parameters or [])
        unknown = [n for n in estimated if n not in model.parameters]
        if unknown:
            raise ValueError(f"'{unknown[0]}' is not a parameter of the model")
        self.model, self.measurements, self.parameters = model, names, estimated
        self.names = list(model.states) + estimated  # what the estimate holds, in order
        self.n_states = model.nx
        self.nx, self.nu, self.ny = len(self.names), model.nu, len(names)
        x, u = ca.SX.sym("x", self.nx), ca.SX.sym("u", model.nu)
        p, t = ca.SX.sym("p", model.np_), ca.SX.sym("t")
        xs, theta = x[:model.nx], (x[model.nx:] if estimated else ca.SX(0, 1))  # x[1:] of a 1x1 SX is not empty
        entries = [p[i] for i in range(model.np_)]
        for j, name in enumerate(estimated):
            entries[model.parameters.index(name)] = theta[j]
        pe = ca.vertcat(*entries) if entries else ca.SX(0, 1)
        z0 = ca.DM(model.z0) if model.nz else ca.SX(0, 1)
        xn = ca.vertcat(step_function(model, disc)(xs, z0, u, pe, t, model.dt)[0], theta)
        z = _z_solver(model)(z0, ca.vertcat(t, xs, u, pe)) if model.nz else ca.SX(0, 1)
        h_all = ca.Function("h_all", [model.t, model.x, model.z, model.u, model.p], [model.h])
        y = h_all(t, xs, z, u, pe)
        y = ca.vertcat(*[y[model.outputs.index(n)] for n in names])
        self.f = ca.Function("f", [x, u, p, t], [xn])
        self.A = ca.Function("A", [x, u, p, t], [ca.jacobian(xn, x)])
        self.B = ca.Function("B", [x, u, p, t], [ca.jacobian(xn, u)])
        self.h = ca.Function("h", [x, u, p, t], [y])
        self.H = ca.Function("H", [x, u, p, t], [ca.jacobian(y, x)])
        self.D = ca.Function("D", [x, u, p, t], [ca.jacobian(y, u)])
        # f with A and h with H at one point, through buffers (per-sample calls of MHE)
        self.fA = Buffered(ca.Function("fA", [x, u, p, t], [xn, ca.densify(ca.jacobian(xn, x))]))
        self.hH = Buffered(ca.Function("hH", [x, u, p, t], [y, ca.densify(ca.jacobian(y, x))]))
        self._maps: dict = {}

    def initial(self, x0_states, p_values=None) -> np.ndarray:
        """The estimate's initial value from the states' guess and the parameters' values."""
        pv = self.model.p_values if p_values is None else np.asarray(p_values, dtype=float)
        return np.concatenate([np.asarray(x0_states, dtype=float).ravel(),
                               [pv[self.model.parameters.index(n)] for n in self.parameters]])

    def f_many(self, X: np.ndarray, u, p, t) -> np.ndarray:
        """f of each row of X (n x nx), in one call."""
        return self._mapped("f", len(X))(X.T, u, p, t)[0].reshape(self.nx, len(X)).T

    def h_many(self, X: np.ndarray, u, p, t) -> np.ndarray:
        return self._mapped("h", len(X))(X.T, u, p, t)[0].reshape(self.ny, len(X)).T

    def _mapped(self, which: str, n: int) -> Buffered:
        key = (which, n)
        if key not in self._maps:
            fn = self.f if which == "f" else self.h
            self._maps[key] = Buffered(fn.map(n, [False, True, True, True], [False]))  # u, p, t shared
        return self._maps[key]
