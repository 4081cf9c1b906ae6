"""Builder: the `model:` section of a spec to CasADi symbols and expressions (a DynamicModel).

Checks everything that validation promises about a model: every equation parses, every name is declared,
each state has exactly one equation, definitions have no cycles, matrices have the right shapes.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from hilo_cli.equations import RESERVED, TIME, Node, ParseError, Statement, names_in, parse_expression, \
    parse_program
from hilo_cli.errors import SpecError, dotted, suggest
from hilo_cli.loader import SourceMap
from hilo_cli.matrices import model_matrix, to_array
from hilo_cli.spec.model import Model as ModelSpec
from hilo_cli.symbolic import check_names, to_casadi


@dataclass
class DynamicModel:
    """A model in CasADi form. ``f`` is dx/dt (continuous) or x(k+1) (discrete); ``g`` the algebraic
    residuals; ``h`` the declared outputs; ``defs`` every named intermediate, in terms of t, x, z, u, p."""

    time: str
    dt: float
    states: list[str]
    inputs: list[str]
    algebraic: list[str]
    parameters: list[str]
    outputs: list[str]
    t: ca.SX
    x: ca.SX
    z: ca.SX
    u: ca.SX
    p: ca.SX
    f: ca.SX
    g: ca.SX
    h: ca.SX
    defs: dict
    p_values: np.ndarray
    x0: np.ndarray
    z0: np.ndarray
    bounds: dict  # 'x', 'u', 'z' -> (lb, ub) arrays
    meta: dict = field(default_factory=dict)  # name -> {'unit', 'label'}
    discretization: object = None
    time_variant: bool = False

    @property
    def nx(self) -> int:
        return len(self.states)

    @property
    def nu(self) -> int:
        return len(self.inputs)

    @property
    def nz(self) -> int:
        return len(self.algebraic)

    @property
    def np_(self) -> int:
        return len(self.parameters)

    def env(self) -> dict:
        """Every name a cost or constraint expression may use, mapped to its expression."""
        env: dict = {TIME: self.t}
        env.update({n: self.x[i] for i, n in enumerate(self.states)})
        env.update({n: self.u[i] for i, n in enumerate(self.inputs)})
        env.update({n: self.z[i] for i, n in enumerate(self.algebraic)})
        env.update({n: self.p[i] for i, n in enumerate(self.parameters)})
        env.update(self.defs)
        env.update({n: self.h[i] for i, n in enumerate(self.outputs)})
        return env

    def function(self) -> ca.Function:
        """F(t, x, z, u, p) -> (f, g, h)."""
        return ca.Function("model", [self.t, self.x, self.z, self.u, self.p], [self.f, self.g, self.h],
                           ["t", "x", "z", "u", "p"], ["f", "g", "h"])


def located(err: ParseError, smap: SourceMap, path: tuple, text: str) -> SpecError:
    return SpecError(err.message, smap.locate(path, err.offset, text), dotted(path), hint=err.hint)


def parse_at(text: str, smap: SourceMap, path: tuple) -> Node:
    """Parse one expression string that sits at ``path`` in the spec."""
    try:
        return parse_expression(text)
    except ParseError as e:
        raise located(e, smap, path, text) from None


def check_at(node: Node, known, smap: SourceMap, path: tuple, text: str, what: str = "name") -> None:
    try:
        check_names(node, known, what)
    except ParseError as e:
        raise located(e, smap, path, text) from None


def _check_declarations(spec: ModelSpec, smap: SourceMap) -> dict:
    """Every declared name once, none reserved; returns name -> kind."""
    kinds: dict[str, str] = {}
    for section in ("states", "inputs", "algebraic", "parameters", "outputs"):
        for name in getattr(spec, section):
            path = ("model", section, name)
            if name in RESERVED or name == "dt":
                raise SpecError(f"'{name}' is reserved (a function, a constant or time) and cannot be "
                                f"declared", smap.locate(path, key=True), dotted(path), hint="choose another name")
            if name in kinds:
                raise SpecError(f"'{name}' is already declared under {kinds[name]}", smap.locate(path, key=True),
                                dotted(path), hint="each name is declared once")
            kinds[name] = section
    for section, allowed in (("x0", "states"), ("z0", "algebraic")):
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
    """Definitions in an order where each comes after the definitions it uses; cycles are errors."""
    order: list[str] = []
    state: dict[str, int] = {}

    def visit(name: str, chain: list[str]):
        if state.get(name) == 2:
            return
        if state.get(name) == 1:
            cyc = chain[chain.index(name):] + [name]
            stmt, path, text = defs[name]
            raise SpecError(f"the definitions form a cycle: {' -> '.join(cyc)}",
                            smap.locate(path, stmt.target_offset, text), dotted(path),
                            hint="an intermediate may not depend on itself")
        state[name] = 1
        stmt = defs[name][0]
        for n in names_in(stmt.rhs):
            if n.name in defs:
                visit(n.name, chain + [name])
        state[name] = 2
        order.append(name)

    for name in defs:
        visit(name, [])
    return order


def build_model(spec: ModelSpec, smap: SourceMap, base_dir: Path) -> DynamicModel:
    kinds = _check_declarations(spec, smap)
    has_eq, has_lin = spec.equations is not None, spec.linear is not None
    if has_eq == has_lin:
        raise SpecError("a model has either 'equations' or 'linear' matrices" +
                        (", not both" if has_eq else ""), smap.locate(("model",)), "model",
                        hint="write equations as strings, or give linear: {A: ..., B: ...}")
    if not spec.states:
        raise SpecError("a model needs at least one state", smap.locate(("model", "states")), "model.states")
    states, inputs = list(spec.states), list(spec.inputs)
    algebraic, params = list(spec.algebraic), list(spec.parameters)
    if spec.time == "discrete" and algebraic:
        raise SpecError("algebraic variables are supported in continuous-time models only",
                        smap.locate(("model", "algebraic")), "model.algebraic",
                        hint="solve the algebraic relation as a definition 'z = ...' in a discrete model")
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

    if has_lin:
        f, h, outputs = _linear(spec, smap, base_dir, x, u, outputs)
        g = ca.SX(0, 1)
    else:
        f, g = _nonlinear(spec, smap, kinds, states, algebraic, env, defs)
        h_list = []
        for name, out in spec.outputs.items():
            path = ("model", "outputs", name, "expr")
            node = parse_at(out.expr, smap, path)
            check_at(node, set(env) | set(defs), smap, path, out.expr)
            h_list.append(to_casadi(node, {**env, **defs}))
        h = ca.vertcat(*h_list) if h_list else ca.SX(0, 1)

    def bounds(key, names):
        section = getattr(spec, key)
        lb = np.array([-np.inf if section[n].min is None else section[n].min for n in names])
        ub = np.array([np.inf if section[n].max is None else section[n].max for n in names])
        for i, n in enumerate(names):
            if lb[i] > ub[i]:
                raise SpecError(f"min ({lb[i]:g}) is above max ({ub[i]:g})", smap.locate(("model", key, n)),
                                f"model.{key}.{n}", hint="swap them")
        return lb, ub

    meta = {}
    for section in ("states", "inputs", "algebraic", "outputs"):
        for n, v in getattr(spec, section).items():
            meta[n] = {"unit": v.unit, "label": v.label or n}
    for n in outputs:
        meta.setdefault(n, {"unit": None, "label": n})
    x0 = np.array([spec.x0.get(n, 0.0) for n in states])
    z0 = np.array([spec.z0.get(n, 0.0) for n in algebraic])
    time_variant = bool(ca.depends_on(ca.vertcat(f, g, h), t))
    return DynamicModel(
        time=spec.time, dt=spec.dt, states=states, inputs=inputs, algebraic=algebraic, parameters=params,
        outputs=outputs, t=t, x=x, z=z, u=u, p=p, f=f, g=g, h=h, defs=defs,
        p_values=np.array([spec.parameters[n].value for n in params]), x0=x0, z0=z0,
        bounds={"x": bounds("states", states), "u": bounds("inputs", inputs),
                "z": bounds("algebraic", algebraic)},
        meta=meta, discretization=spec.discretization, time_variant=time_variant)


def _nonlinear(spec, smap, kinds, states, algebraic, env, defs):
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
            if name in RESERVED or name == "dt":
                raise SpecError(f"'{name}' is reserved and cannot be defined", where, dotted(path))
            if name in def_stmts:
                raise SpecError(f"'{name}' is defined twice", where, dotted(path))
            def_stmts[name] = (stmt, path, text)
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
        check_at(stmt.rhs, known, smap, path, text)
    for name in _sort_definitions(def_stmts, smap):
        defs[name] = to_casadi(def_stmts[name][0].rhs, {**env, **defs})
    full = {**env, **defs}
    f = ca.vertcat(*[to_casadi(rhs_of[s][0].rhs, full) for s in states])
    g = ca.vertcat(*[to_casadi(a[0].rhs, full) for a in algs]) if algs else ca.SX(0, 1)
    for zname in algebraic:
        if not ca.depends_on(g, env[zname]):
            raise SpecError(f"algebraic variable '{zname}' appears in no '0 = ...' equation",
                            smap.locate(("model", "algebraic", zname), key=True), f"model.algebraic.{zname}",
                            hint="an index-1 DAE determines each algebraic variable from its equations")
    return f, g


def _linear(spec, smap, base_dir, x, u, outputs):
    lin = spec.linear
    nx, nu = x.shape[0], u.shape[0]
    A = model_matrix(lin.A, (nx, nx), "A", smap, ("model", "linear", "A"), base_dir)
    B = model_matrix(lin.B, (nx, nu), "B", smap, ("model", "linear", "B"), base_dir) if nu else np.zeros((nx, 0))
    if outputs:
        raise SpecError("a linear model gives its outputs by the matrix C, not by output equations",
                        smap.locate(("model", "outputs")), "model.outputs", hint="remove outputs, or add C")
    f = ca.mtimes(ca.DM(A), x) + (ca.mtimes(ca.DM(B), u) if nu else 0)
    if lin.C is None:
        if lin.D is not None:
            raise SpecError("D needs C", smap.locate(("model", "linear", "D")), "model.linear.D")
        return f, ca.SX(0, 1), []
    c_raw = to_array(lin.C, smap, ("model", "linear", "C"), base_dir)
    C = model_matrix(lin.C, (c_raw.shape[0] if c_raw.ndim == 2 else 1, nx), "C", smap, ("model", "linear", "C"),
                     base_dir)
    ny = C.shape[0]
    D = np.zeros((ny, nu)) if lin.D is None else model_matrix(lin.D, (ny, nu), "D", smap,
                                                              ("model", "linear", "D"), base_dir)
    h = ca.mtimes(ca.DM(C), x) + (ca.mtimes(ca.DM(D), u) if nu else 0)
    return f, h, [f"y{i + 1}" for i in range(ny)]
