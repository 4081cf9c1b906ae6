"""Builder: the `model:` section of a spec to CasADi symbols and expressions (a DynamicModel).

Checks everything that validation promises about a model: every equation parses, every name is declared,
each state has exactly one equation, definitions have no cycles, matrices have the right shapes.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from hilo_cli.errors import ParseError, SpecError, dotted, suggest
from hilo_cli.lang.functions import BUILTINS, TIME, FunctionTable
from hilo_cli.lang.located import check_at, located, parse_at
from hilo_cli.lang.nodes import Statement, names_in
from hilo_cli.lang.parser import parse_program
from hilo_cli.lang.translate import to_casadi
from hilo_cli.load.data_files import DataFiles
from hilo_cli.load.source_map import SourceMap
from hilo_cli.model.dynamic_model import DynamicModel
from hilo_cli.model.matrices import model_matrix, to_array
from hilo_cli.spec.model import Model as ModelSpec

# the columns of trajectory.csv besides the model's own names (docs/results.md): no variable may take them
RESULT_COLUMNS = {"t", "dt", "max_slack", "horizon_time", "pid_error", "pid_integral", "round_trip_ms",
                  "board_ticks", "board_iterations", "board_status", "board_instructions", "tries", "nees", "nis"}


def _check_declarations(spec: ModelSpec, smap: SourceMap, reserved: set) -> dict:
    """Every declared name once, none reserved; returns name -> kind."""
    kinds: dict[str, str] = {}
    for section in ("states", "inputs", "algebraic", "parameters", "outputs"):
        for name in getattr(spec, section):
            path = ("model", section, name)
            if name in reserved or name == "dt":
                raise SpecError(f"'{name}' is reserved (a function, a constant or time) and cannot be "
                                f"declared", smap.locate(path, key=True), dotted(path), hint="choose another name")
            if name in RESULT_COLUMNS or name.startswith("ref_"):
                raise SpecError(f"'{name}' is a column hilo writes into trajectory.csv itself and cannot be "
                                f"declared", smap.locate(path, key=True), dotted(path),
                                hint="choose another name" + (" (ref_<name> holds the reference of <name>)"
                                                              if name.startswith("ref_") else ""))
            if name in kinds:
                raise SpecError(f"'{name}' is already declared under {kinds[name]}", smap.locate(path, key=True),
                                dotted(path), hint="each name is declared once")
            kinds[name] = section
    for section, allowed in (("x0", "states"), ("z0", "algebraic"), ("u0", "inputs")):
        for name in getattr(spec, section):
            if kinds.get(name) != allowed:
                hint = suggest(name, [n for n, k in kinds.items() if k == allowed])
                raise SpecError(f"'{name}' is not one of the model's {allowed}", smap.locate(("model", section, name),
                                key=True), f"model.{section}.{name}", hint=hint)
    return kinds


def _statements(spec: ModelSpec, smap: SourceMap) -> list[tuple[Statement, tuple, str]]:
    """Parse the equations block (or list); each statement with its spec path and text."""
    if spec.equations is None:
        return []
    items = [(spec.equations, ("model", "equations"))] if isinstance(spec.equations, str) else \
        [(s, ("model", "equations", i)) for i, s in enumerate(spec.equations)]
    out = []
    for text, path in items:
        try:
            stmts = parse_program(text)
        except ParseError as e:
            raise located(e, smap, path, text) from None
        out.extend((s, path, text) for s in stmts)
    return out


def _sort_definitions(defs: dict, smap: SourceMap) -> list[str]:
    """Definitions in an order where each comes after the definitions it uses; cycles are errors. A depth-first
    walk with a stack of its own (a chain of thousands of definitions is no recursion)."""
    order: list[str] = []
    state: dict[str, int] = {}  # 1: on the path being walked, 2: placed

    def uses(name: str):
        return iter([n.name for n in names_in(defs[name][0].rhs) if n.name in defs])

    for root in defs:
        if state.get(root) == 2:
            continue
        state[root] = 1
        stack, path = [(root, uses(root))], [root]
        while stack:
            name, pending = stack[-1]
            for dep in pending:
                if state.get(dep) == 2:
                    continue
                if state.get(dep) == 1:
                    cyc = path[path.index(dep):] + [dep]
                    stmt, where, text = defs[dep]
                    raise SpecError(f"the definitions form a cycle: {' -> '.join(cyc)}",
                                    smap.locate(where, stmt.target_offset, text), dotted(where),
                                    hint="an intermediate may not depend on itself")
                state[dep] = 1
                stack.append((dep, uses(dep)))
                path.append(dep)
                break
            else:
                stack.pop()
                path.pop()
                state[name] = 2
                order.append(name)
    return order


def _check_structure(spec: ModelSpec, smap: SourceMap) -> None:
    has_eq, has_lin = spec.equations is not None, spec.linear is not None
    if has_eq == has_lin:
        raise SpecError("a model has either 'equations' or 'linear' matrices" +
                        (", not both" if has_eq else ""), smap.locate(("model",)), "model",
                        hint="write equations as strings, or give linear: {A: ..., B: ...}")
    if not spec.states:
        raise SpecError("a model needs at least one state", smap.locate(("model", "states")), "model.states")
    if spec.time == "discrete" and spec.algebraic:
        raise SpecError("algebraic variables are supported in continuous-time models only",
                        smap.locate(("model", "algebraic")), "model.algebraic",
                        hint="solve the algebraic relation as a definition 'z = ...' in a discrete model")


def _bounds(spec: ModelSpec, smap: SourceMap, key: str) -> tuple[np.ndarray, np.ndarray]:
    section = getattr(spec, key)
    names = list(section)
    lb = np.array([-np.inf if section[n].min is None else section[n].min for n in names])
    ub = np.array([np.inf if section[n].max is None else section[n].max for n in names])
    for i, n in enumerate(names):
        if lb[i] > ub[i]:
            raise SpecError(f"min ({lb[i]:g}) is above max ({ub[i]:g})", smap.locate(("model", key, n)),
                            f"model.{key}.{n}", hint="swap them")
    return lb, ub


def _outputs(spec: ModelSpec, smap: SourceMap, env: dict, defs: dict, functions: FunctionTable):
    h_list = []
    for name, out in spec.outputs.items():
        path = ("model", "outputs", name, "expr")
        node = parse_at(out.expr, smap, path)
        check_at(node, set(env) | set(defs), smap, path, out.expr, functions=functions)
        h_list.append(to_casadi(node, {**env, **defs}, functions))
    return ca.vertcat(*h_list) if h_list else ca.SX(0, 1)


def build_model(spec: ModelSpec, smap: SourceMap, files: DataFiles,
                functions: FunctionTable = BUILTINS) -> DynamicModel:
    """The model section in CasADi form; equation strings may call the names of ``functions``."""
    kinds = _check_declarations(spec, smap, functions.reserved())
    _check_structure(spec, smap)
    states, inputs = list(spec.states), list(spec.inputs)
    algebraic, params = list(spec.algebraic), list(spec.parameters)
    t = ca.SX.sym("t")
    x = ca.SX.sym("x", len(states))
    u = ca.SX.sym("u", len(inputs))
    z = ca.SX.sym("z", len(algebraic))
    p = ca.SX.sym("p", len(params))
    env: dict = {TIME: t}
    env.update({n: x[i] for i, n in enumerate(states)})
    env.update({n: u[i] for i, n in enumerate(inputs)})
    env.update({n: z[i] for i, n in enumerate(algebraic)})
    env.update({n: p[i] for i, n in enumerate(params)})
    defs: dict = {}
    outputs = list(spec.outputs)
    if spec.linear is not None:
        f, h, outputs = _linear(spec, smap, files, x, u, outputs)
        g = ca.SX(0, 1)
    else:
        f, g = _nonlinear(spec, smap, kinds, states, algebraic, env, defs, functions)
        h = _outputs(spec, smap, env, defs, functions)
        # one copy of each repeated subexpression: a learned component called twice with the same arguments
        # (drag(v, delta)[0] and drag(v, delta)[1]) is evaluated, and differentiated, once
        f, g, h = (ca.cse(e) for e in (f, g, h))
    meta = {}
    for section in ("states", "inputs", "algebraic", "outputs"):
        for n, v in getattr(spec, section).items():
            meta[n] = {"unit": v.unit, "label": v.label or n}
    for n in outputs:
        meta.setdefault(n, {"unit": None, "label": n})
    return DynamicModel(
        time=spec.time, dt=spec.dt, states=states, inputs=inputs, algebraic=algebraic, parameters=params,
        outputs=outputs, t=t, x=x, z=z, u=u, p=p, f=f, g=g, h=h, defs=defs,
        p_values=np.array([spec.parameters[n].value for n in params]),
        x0=np.array([spec.x0.get(n, 0.0) for n in states]), z0=np.array([spec.z0.get(n, 0.0) for n in algebraic]),
        bounds={"x": _bounds(spec, smap, "states"), "u": _bounds(spec, smap, "inputs"),
                "z": _bounds(spec, smap, "algebraic")},
        meta=meta, discretization=spec.discretization, time_variant=bool(ca.depends_on(ca.vertcat(f, g, h), t)),
        u0=np.array([spec.u0.get(n, 0.0) for n in inputs]), time_unit=spec.time_unit,
        scale={k: np.array([(getattr(spec, section)[n].scale or 1.0) if n in getattr(spec, section) else 1.0
                            for n in names]) for k, section, names in
               (("x", "states", states), ("u", "inputs", inputs), ("z", "algebraic", algebraic))})


def _sort_statements(spec, smap, kinds, states, reserved: set):
    """The statements by kind: the equation of each state, the algebraic ones, the definitions by name."""
    stmts = _statements(spec, smap)
    want = "ode" if spec.time == "continuous" else "update"
    rhs_of: dict[str, tuple] = {}
    algs: list[tuple] = []
    def_stmts: dict[str, tuple] = {}
    for stmt, path, text in stmts:
        where = smap.locate(path, stmt.target_offset, text)
        if stmt.kind in ("ode", "update"):
            if stmt.kind != want:
                form = "dx/dt = ..." if want == "ode" else "x(k+1) = ..."
                raise SpecError(f"a {spec.time}-time model takes equations '{form}'", where, dotted(path),
                                hint="set model.time to match, or rewrite the equation")
            if kinds.get(stmt.target) != "states":
                hint = suggest(stmt.target, states)
                raise SpecError(f"'{stmt.target}' is not a declared state", where, dotted(path),
                                hint=hint or "declare it under model.states")
            if stmt.target in rhs_of:
                raise SpecError(f"state '{stmt.target}' has a second equation", where, dotted(path),
                                hint="each state has exactly one")
            rhs_of[stmt.target] = (stmt, path, text)
        elif stmt.kind == "alg":
            if spec.time == "discrete":
                raise SpecError("'0 = ...' equations need a continuous-time model with algebraic variables",
                                where, dotted(path))
            algs.append((stmt, path, text))
        else:
            name = stmt.target
            if name in kinds:
                raise SpecError(f"'{name}' is declared under {kinds[name]}; a definition needs a new name",
                                where, dotted(path),
                                hint="an equation for a state is written 'd" + name + "/dt = ...'"
                                if kinds[name] == "states" else None)
            if name in reserved or name == "dt":
                raise SpecError(f"'{name}' is reserved and cannot be defined", where, dotted(path))
            if name in def_stmts:
                raise SpecError(f"'{name}' is defined twice", where, dotted(path))
            def_stmts[name] = (stmt, path, text)
    return rhs_of, algs, def_stmts


def _nonlinear(spec, smap, kinds, states, algebraic, env, defs, functions: FunctionTable):
    rhs_of, algs, def_stmts = _sort_statements(spec, smap, kinds, states, functions.reserved())
    missing = [s for s in states if s not in rhs_of]
    if missing:
        form = "d{0}/dt = ..." if spec.time == "continuous" else "{0}(k+1) = ..."
        raise SpecError(f"state{'s' if len(missing) > 1 else ''} {', '.join(missing)} "
                        f"ha{'ve' if len(missing) > 1 else 's'} no equation", smap.locate(("model", "equations")),
                        "model.equations", hint="add " + form.format(missing[0]))
    if len(algs) != len(algebraic):
        raise SpecError(f"{len(algebraic)} algebraic variable{'s' if len(algebraic) != 1 else ''} but "
                        f"{len(algs)} '0 = ...' equation{'s' if len(algs) != 1 else ''}",
                        smap.locate(("model", "equations")), "model.equations",
                        hint="a semi-explicit DAE has one algebraic equation per algebraic variable")
    known = set(env) | set(def_stmts)
    for stmt, path, text in list(def_stmts.values()) + list(rhs_of.values()) + algs:
        check_at(stmt.rhs, known, smap, path, text, functions=functions)
    for name in _sort_definitions(def_stmts, smap):
        defs[name] = to_casadi(def_stmts[name][0].rhs, {**env, **defs}, functions)
    full = {**env, **defs}
    f = ca.vertcat(*[to_casadi(rhs_of[s][0].rhs, full, functions) for s in states])
    g = ca.vertcat(*[to_casadi(a[0].rhs, full, functions) for a in algs]) if algs else ca.SX(0, 1)
    for zname in algebraic:
        if not ca.depends_on(g, env[zname]):
            raise SpecError(f"algebraic variable '{zname}' appears in no '0 = ...' equation",
                            smap.locate(("model", "algebraic", zname), key=True), f"model.algebraic.{zname}",
                            hint="an index-1 DAE determines each algebraic variable from its equations")
    return f, g


def _linear(spec, smap, files, x, u, outputs):
    lin = spec.linear
    nx, nu = x.shape[0], u.shape[0]
    A = model_matrix(lin.A, (nx, nx), "A", smap, ("model", "linear", "A"), files)
    B = model_matrix(lin.B, (nx, nu), "B", smap, ("model", "linear", "B"), files) if nu else np.zeros((nx, 0))
    if outputs:
        raise SpecError("a linear model gives its outputs by the matrix C, not by output equations",
                        smap.locate(("model", "outputs")), "model.outputs", hint="remove outputs, or add C")
    f = ca.mtimes(ca.DM(A), x) + (ca.mtimes(ca.DM(B), u) if nu else 0)
    if lin.C is None:
        if lin.D is not None:
            raise SpecError("D needs C", smap.locate(("model", "linear", "D")), "model.linear.D")
        return f, ca.SX(0, 1), []
    c_raw = to_array(lin.C, smap, ("model", "linear", "C"), files)
    C = model_matrix(lin.C, (c_raw.shape[0] if c_raw.ndim == 2 else 1, nx), "C", smap, ("model", "linear", "C"),
                     files)
    ny = C.shape[0]
    D = np.zeros((ny, nu)) if lin.D is None else model_matrix(lin.D, (ny, nu), "D", smap,
                                                              ("model", "linear", "D"), files)
    h = ca.mtimes(ca.DM(C), x) + (ca.mtimes(ca.DM(D), u) if nu else 0)
    names = [f"y{i + 1}" for i in range(ny)]
    taken = [n for n in names if n in spec.states or n in spec.inputs or n in spec.parameters]
    if taken:
        raise SpecError(f"the outputs of C are named y1..y{ny}, and '{taken[0]}' is a name of the model already",
                        smap.locate(("model", "linear", "C")), "model.linear.C", hint=f"rename '{taken[0]}'")
    return f, h, names
