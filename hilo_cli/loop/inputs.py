"""Inputs without a controller: `simulation.inputs:` gives each input as an expression of time t and the
model's parameters (an estimator can then be studied alone, on a known excitation)."""

from __future__ import annotations

import casadi as ca
import numpy as np

from hilo_cli.errors import SpecError, dotted, suggest
from hilo_cli.lang.located import check_at, parse_at
from hilo_cli.lang.translate import to_casadi


def input_schedule(problem):
    """u(t) as a function, or None when the spec gives no inputs."""
    given = problem.spec.simulation.inputs
    if not given:
        return None
    m, smap = problem.model, problem.smap
    if problem.spec.controller is not None:
        raise SpecError("simulation.inputs are for a loop without a controller; the controller sets the inputs",
                        smap.locate(("simulation", "inputs"), key=True), "simulation.inputs",
                        hint="remove simulation.inputs, or the controller")
    t = ca.SX.sym("t")
    env = {"t": t, **{n: float(v) for n, v in zip(m.parameters, m.p_values)}}
    exprs = []
    for name in m.inputs:
        text = given.get(name)
        if text is None:
            exprs.append(ca.SX(float(m.u_rest[m.inputs.index(name)])))
            continue
        path = ("simulation", "inputs", name)
        node = parse_at(str(text), smap, path)
        check_at(node, set(env), smap, path, str(text), functions=problem.functions)
        exprs.append(to_casadi(node, env, problem.functions))
    for name in given:
        if name not in m.inputs:
            where = ("simulation", "inputs", name)
            raise SpecError(f"'{name}' is not an input of the model", smap.locate(where, key=True), dotted(where),
                            hint=suggest(name, m.inputs) or f"inputs: {', '.join(m.inputs) or 'none'}")
    fn = ca.Function("u_of_t", [t], [ca.vertcat(*exprs)])
    return lambda when: np.array(fn(when)).ravel()
