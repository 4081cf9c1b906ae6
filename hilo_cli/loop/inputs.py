"""Inputs without a controller: `simulation.inputs:` gives each input as an expression of time t and the
model's parameters, or names a table of t and every input, held from each row's t until the next row's (an
estimator can then be studied alone, on a known excitation or a recorded one)."""

from __future__ import annotations

import casadi as ca
import numpy as np

from hilo_cli.errors import SpecError, dotted, suggest
from hilo_cli.lang.located import check_at, parse_at
from hilo_cli.lang.translate import to_casadi

PATH = ("simulation", "inputs")
SNAP = 1e-6  # a row's t within this share of dt of a sampling instant counts as that instant (rounding)


def input_schedule(problem):
    """u(t) as a function, or None when the spec gives no inputs."""
    given = problem.spec.simulation.inputs
    if not given:
        return None
    if problem.spec.controller is not None:
        raise SpecError("simulation.inputs are for a loop without a controller; the controller sets the inputs",
                        problem.smap.locate(PATH, key=True), dotted(PATH),
                        hint="remove simulation.inputs, or the controller")
    if not isinstance(given, dict):
        return _held(problem, given.file)
    return _expressions(problem, given)


def _expressions(problem, given: dict):
    m, smap = problem.model, problem.smap
    t = ca.SX.sym("t")
    env = {"t": t, **{n: float(v) for n, v in zip(m.parameters, m.p_values)}}
    exprs = []
    for name in m.inputs:
        text = given.get(name)
        if text is None:
            exprs.append(ca.SX(float(m.u_rest[m.inputs.index(name)])))
            continue
        path = PATH + (name,)
        node = parse_at(str(text), smap, path)
        check_at(node, set(env), smap, path, str(text), functions=problem.functions)
        exprs.append(to_casadi(node, env, problem.functions))
    for name in given:
        if name not in m.inputs:
            where = PATH + (name,)
            hint = suggest(name, m.inputs) or f"inputs: {', '.join(m.inputs) or 'none'}"
            if name == "file":
                hint = "a table of inputs is the mapping {file: name.csv} alone; " + hint
            raise SpecError(f"'{name}' is not an input of the model", smap.locate(where, key=True), dotted(where),
                            hint=hint)
    fn = ca.Function("u_of_t", [t], [ca.vertcat(*exprs)])
    return lambda when: np.array(fn(when)).ravel()


def _held(problem, name: str):
    """The inputs of the table at simulation.inputs.file, each row held from its t until the next (zero-order
    hold); the table has a column t (increasing, from t <= 0 to the run's last sampling instant or beyond) and
    one column per input, nothing else."""
    m, smap, files = problem.model, problem.smap, problem.files
    where = PATH + ("file",)
    loc = smap.locate(where)

    def bad(message: str, hint: str | None = None):
        return SpecError(f"{name}: {message}", loc, dotted(where), hint=hint)

    cols = files.table(PATH)
    if "t" not in cols:
        raise bad("no column t (the time from which each row's inputs hold)", hint=f"its columns: {', '.join(cols)}")
    missing = [u for u in m.inputs if u not in cols]
    if missing:
        raise bad(f"no column for the input '{missing[0]}'", hint="the table has a column for every input")
    unknown = [c for c in cols if c != "t" and c not in m.inputs]
    if unknown:
        raise bad(f"the column '{unknown[0]}' is not an input of the model",
                  hint=suggest(unknown[0], m.inputs) or f"inputs: {', '.join(m.inputs) or 'none'}")
    t = cols["t"]
    steps = np.flatnonzero(np.diff(t) <= 0)
    if len(steps):
        k = int(steps[0]) + 1
        raise bad(f"{files.row_name(PATH, k)}: t is not increasing ({t[k]:g} after {t[k - 1]:g})")
    tol = SNAP * m.dt
    if t[0] > tol:
        raise bad(f"the table starts at t = {t[0]:g}, after the run's start (t = 0)", hint="add a row at t = 0")
    last = (problem.spec.simulation.steps - 1) * m.dt
    if t[-1] < last - tol:
        raise bad(f"the table ends at t = {t[-1]:g}, before the run's last sampling instant t = {last:g} "
                  f"({problem.spec.simulation.steps} steps of {m.dt:g})",
                  hint="add rows up to that time, or run fewer simulation.steps")
    U = np.column_stack([cols[u] for u in m.inputs])
    return lambda when: U[max(int(np.searchsorted(t, when + tol, side="right")) - 1, 0)].copy()
