"""A discrete PID loop: u = bias + kp e + I + D on one measured variable, with output limits and
anti-windup. The derivative acts on the measurement (no kick at set-point steps), optionally filtered."""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from hilo_cli.control.base import ControllerKind, Problem, SolveInfo
from hilo_cli.errors import SpecError, suggest
from hilo_cli.lang.functions import BUILTINS, FunctionTable
from hilo_cli.lang.located import check_at, parse_at
from hilo_cli.lang.translate import to_casadi
from hilo_cli.load.source_map import SourceMap
from hilo_cli.model.dynamic_model import DynamicModel


class PIDController(ControllerKind):
    def __init__(self, ctrl, model: DynamicModel, smap: SourceMap, functions: FunctionTable = BUILTINS):
        self.c, self.dt = ctrl, model.dt
        measurable = model.states + model.outputs
        if ctrl.measure not in measurable:
            raise SpecError(f"'{ctrl.measure}' is neither a state nor an output",
                            smap.locate(("controller", "measure")),
                            "controller.measure", hint=suggest(ctrl.measure, measurable))
        if ctrl.input not in model.inputs:
            raise SpecError(f"'{ctrl.input}' is not an input", smap.locate(("controller", "input")), "controller.input",
                            hint=suggest(ctrl.input, model.inputs))
        env = {n: model.x[i] for i, n in enumerate(model.states)}
        env.update({n: model.h[i] for i, n in enumerate(model.outputs)})
        self.y = ca.Function("y", [model.t, model.x, model.z, model.u, model.p], [env[ctrl.measure]])
        if isinstance(ctrl.setpoint, str):
            path = ("controller", "setpoint")
            node = parse_at(ctrl.setpoint, smap, path)
            env = {"t": model.t, **{n: model.p[i] for i, n in enumerate(model.parameters)}}
            check_at(node, env, smap, path, ctrl.setpoint, what="name (a set point may use t and parameters)",
                     functions=functions)
            expr = to_casadi(node, env, functions)
            self.r = ca.Function("r", [model.t, model.p], [expr])
        else:
            value = float(ctrl.setpoint)
            self.r = lambda t, p: value
        j = model.inputs.index(ctrl.input)
        self.j = j
        lo, hi = model.bounds["u"][0][j], model.bounds["u"][1][j]
        self.umin = lo if ctrl.u_min is None else ctrl.u_min
        self.umax = hi if ctrl.u_max is None else ctrl.u_max
        if self.umin > self.umax:
            raise SpecError("u_min is above u_max", smap.locate(("controller", "u_min")), "controller.u_min")
        self.u_rest = model.u_rest
        self.model = model
        if ctrl.anti_windup == "back_calculation":
            ti = ctrl.kp / ctrl.ki if ctrl.ki else None
            td = ctrl.kd / ctrl.kp if ctrl.kp else 0.0
            default = np.sqrt(ti * td) if (ti and td) else (ti or model.dt)
            self.tt = ctrl.tracking_time or default
        self.integral = 0.0
        self.d_state = 0.0
        self.y_prev = None
        self.u_prev = self.u_rest.copy()

    @classmethod
    def from_problem(cls, problem: Problem) -> "PIDController":
        return cls(problem.spec.controller, problem.model, problem.smap, problem.functions)

    @classmethod
    def stage_costs(cls, problem: Problem, res) -> np.ndarray:
        """The squared control error."""
        return np.asarray(res.extra["pid_error"][:res.steps]) ** 2

    def solve(self, x: np.ndarray, t: float = 0.0, z0=None) -> tuple[np.ndarray, SolveInfo]:
        start = time.perf_counter()
        c, m, dt = self.c, self.model, self.dt
        z = m.z0 if z0 is None else z0
        y = float(self.y(t, x, z, self.u_prev, m.p_values))
        e = float(self.r(t, m.p_values)) - y
        if self.y_prev is None:
            self.y_prev = y
        raw_d = -c.kd * (y - self.y_prev) / dt
        a = c.derivative_filter / (c.derivative_filter + dt)
        self.d_state = a * self.d_state + (1 - a) * raw_d
        v = c.bias + c.kp * e + self.integral + self.d_state
        u_j = min(max(v, self.umin), self.umax)
        if c.anti_windup == "clamping":
            winding = (v > self.umax and e > 0) or (v < self.umin and e < 0)
            if not winding:
                self.integral += c.ki * e * dt
        elif c.anti_windup == "back_calculation":
            self.integral += c.ki * e * dt + dt / self.tt * (u_j - v)
        else:
            self.integral += c.ki * e * dt
        self.y_prev = y
        u = self.u_rest.copy()
        u[self.j] = u_j
        self.u_prev = u
        return u, SolveInfo(True, "ok", 0, time.perf_counter() - start, float("nan"),
                            extra={"pid_error": e, "pid_integral": self.integral})
