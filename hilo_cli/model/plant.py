"""The plant: a model simulated over sampling intervals by CasADi's cvodes/idas or the model's own
discretization, and the checks of the spec's `simulation:` section against the model."""

from __future__ import annotations

import casadi as ca
import numpy as np

from hilo_cli.errors import SpecError, suggest
from hilo_cli.load.source_map import SourceMap
from hilo_cli.model.discretization import step_function
from hilo_cli.model.dynamic_model import DynamicModel


def plant_integrator(model: DynamicModel, integrator: str) -> str:
    """The integrator that simulates ``model`` ('auto' resolved); ValueError for one that cannot."""
    if integrator == "auto":
        return "discretization" if model.time == "discrete" else ("idas" if model.nz else "cvodes")
    if model.time == "discrete" and integrator != "discretization":
        raise ValueError("a discrete-time model is simulated by its own update")
    if integrator == "cvodes" and model.nz:
        raise ValueError("cvodes integrates ODEs; use idas for a model with algebraic variables")
    return integrator


def check_simulation(model: DynamicModel, simulation, smap: SourceMap) -> np.ndarray:
    """Checks the spec's simulation section against the model (the integrator, the parameter names) and
    returns the plant's parameter values: the model's, with simulation.parameters in their place."""
    try:
        plant_integrator(model, simulation.integrator)
    except ValueError as e:
        hint = f"use integrator: {'discretization' if model.time == 'discrete' else 'idas'} (or auto)"
        raise SpecError(str(e), smap.locate(("simulation", "integrator")), "simulation.integrator", hint=hint) from None
    p = model.p_values.copy()
    for name, val in simulation.parameters.items():
        if name not in model.parameters:
            path = ("simulation", "parameters", name)
            raise SpecError(f"'{name}' is not one of the model's parameters", smap.locate(path, key=True),
                            "simulation.parameters." + name,
                            hint=suggest(name, model.parameters) or "name a parameter under model.parameters")
        p[model.parameters.index(name)] = val
    return p


class Plant:
    """Steps a model over one sampling interval with constant inputs: x(t0 + dt) from x(t0)."""

    def __init__(self, model: DynamicModel, integrator: str = "auto", abstol: float = 1e-10,
                 reltol: float = 1e-10, p_values: np.ndarray | None = None, disc=None,
                 outputs_of: DynamicModel | None = None):
        """``outputs_of``: the model whose output equations give the measurements (the controller's, when the
        plant is a truth of its own without them)."""
        self.model = model
        self.p = model.p_values if p_values is None else np.asarray(p_values, dtype=float)
        self.integrator = integrator = plant_integrator(model, integrator)
        self.z = model.z0.copy()
        om = outputs_of if outputs_of is not None else model
        self.h = ca.Function("h", [om.t, om.x, om.z, om.u, om.p], [om.h])
        self._h_p = om.p_values if outputs_of is not None else None
        if integrator == "discretization":
            self._F = step_function(model, disc)
        else:
            self._F = self._sundials(integrator, abstol, reltol)

    def _sundials(self, name: str, abstol: float, reltol: float) -> ca.Function:
        m = self.model
        t0, dt, tau = ca.SX.sym("t0"), ca.SX.sym("dt"), ca.SX.sym("tau")
        # the integrator runs on tau in [0, 1]; t = t0 + tau*dt, so one integrator serves every interval length
        ode = dt * ca.substitute(m.f, m.t, t0 + tau * dt)
        dae = {"x": m.x, "p": ca.vertcat(m.p, t0, dt), "u": m.u, "t": tau, "ode": ode}
        if m.nz:
            dae["z"] = m.z
            dae["alg"] = ca.substitute(m.g, m.t, t0 + tau * dt)
        # an integration that blows up is reported once, as a failed run, not as a warning per evaluation
        opts = {"abstol": abstol, "reltol": reltol, "max_num_steps": 100000, "show_eval_warnings": False,
                "disable_internal_warnings": True}
        intg = ca.integrator("plant", name, dae, 0.0, 1.0, opts)
        x, zg, u, p = ca.MX.sym("x", m.nx), ca.MX.sym("zg", m.nz), ca.MX.sym("u", m.nu), ca.MX.sym("p", m.np_)
        t, h = ca.MX.sym("t0"), ca.MX.sym("dt")
        r = intg(x0=x, z0=zg, u=u, p=ca.vertcat(p, t, h))
        return ca.Function("F", [x, zg, u, p, t, h], [r["xf"], r["zf"]], ["x", "z", "u", "p", "t0", "dt"],
                           ["xf", "zf"])

    def consistent_z(self, x: np.ndarray, u: np.ndarray, t: float) -> np.ndarray:
        """Algebraic variables consistent with x and u at time t (Newton from the last value)."""
        m = self.model
        if not m.nz:
            return np.zeros(0)
        g = ca.Function("g", [m.z, ca.vertcat(m.t, m.x, m.u, m.p)], [m.g])
        rf = ca.rootfinder("z0", "newton", g, {"abstol": 1e-12})
        self.z = np.array(rf(self.z, np.concatenate([[t], x, u, self.p]))).ravel()
        return self.z

    def step(self, x: np.ndarray, u: np.ndarray, t: float, dt: float | None = None) -> np.ndarray:
        """The state after one interval (model.dt, or ``dt`` where a controller chose it)."""
        xf, zf = self._F(x, self.z, u, self.p, t, self.model.dt if dt is None else dt)
        self.z = np.array(zf).ravel()
        return np.array(xf).ravel()

    def output(self, x: np.ndarray, u: np.ndarray, t: float) -> np.ndarray:
        p = self.p if self._h_p is None else self._h_p
        return np.array(self.h(t, x, self.z, u, p)).ravel()


def simulate(model: DynamicModel, u_seq: np.ndarray, x0: np.ndarray | None = None, t0: float = 0.0,
             **plant_opts) -> np.ndarray:
    """States at t0, t0 + dt, ... for the inputs u_seq (steps x nu); returns (steps + 1) x nx."""
    plant = Plant(model, **plant_opts)
    x = model.x0.copy() if x0 is None else np.asarray(x0, dtype=float)
    u_seq = np.asarray(u_seq, dtype=float).reshape(len(u_seq), model.nu)
    if model.nz:
        plant.consistent_z(x, u_seq[0], t0)
    out = [x]
    for k, u in enumerate(u_seq):
        x = plant.step(x, u, t0 + k * model.dt)
        out.append(x)
    return np.array(out)
