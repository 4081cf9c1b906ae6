"""Builder: costs and constraints of a controller spec as CasADi functions of (t, x, z, u, p, dt).

``dt`` is the length of the sampling interval: a constant, or a decision variable when the controller
optimizes its sampling intervals; stage costs and path constraints may use it by name.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from hilo_cli.dynamics import DynamicModel, check_at, parse_at
from hilo_cli.equations import Compare, Num
from hilo_cli.errors import SpecError, dotted, suggest
from hilo_cli.loader import SourceMap
from hilo_cli.matrices import weight_matrix
from hilo_cli.references import table_reference
from hilo_cli.symbolic import to_casadi


@dataclass
class Constraints:
    """g(t, x, z, u, p, dt) within [lb, ub]; ``uses_input`` per row (rows without inputs are imposed on the
    predicted states x1..xN, so the current state can never make the problem infeasible). Soft rows have a
    finite ``soft_max`` (inf: no bound) and weights; hard rows have NaN there."""

    fn: ca.Function
    lb: np.ndarray
    ub: np.ndarray
    uses_input: np.ndarray
    text: list
    soft_w2: np.ndarray
    soft_w1: np.ndarray
    soft_max: np.ndarray

    @property
    def soft(self) -> np.ndarray:
        return ~np.isnan(self.soft_w2)

    @property
    def n(self) -> int:
        return len(self.lb)


@dataclass
class ControlObjective:
    stage: ca.Function  # l(t, x, z, u, p, dt)
    terminal: ca.Function  # e(t, x, z, p)
    path: Constraints
    final: Constraints  # terminal constraints, fn(t, x, z, p)
    references: dict  # variable name -> its stage-cost reference expression (first term that names it)


DT = ca.SX.sym("dt")


def _args(model: DynamicModel, with_u: bool = True) -> list:
    return [model.t, model.x, model.z] + ([model.u, model.p, DT] if with_u else [model.p])


def _term(term, model: DynamicModel, env: dict, smap: SourceMap, path: tuple, base_dir: Path,
          references: dict | None = None):
    if term.expr is not None:
        p = path + ("expr",)
        node = parse_at(term.expr, smap, p)
        check_at(node, env, smap, p, term.expr)
        return to_casadi(node, env)
    names = [term.var] if term.var is not None else list(term.vars)
    key = "var" if term.var is not None else "vars"
    exprs = []
    for i, name in enumerate(names):
        if name not in env or name == "t":
            where = path + ((key,) if key == "var" else (key, i))
            raise SpecError(f"unknown variable '{name}'", smap.locate(where), dotted(where),
                            hint=suggest(name, [n for n in env if n != "t"]) or
                            "cost terms name states, inputs, algebraic variables, outputs or definitions")
        exprs.append(env[name])
    refs = term.ref if isinstance(term.ref, list) else [term.ref] * len(names)
    if len(refs) != len(names):
        raise SpecError(f"{len(names)} variables but {len(refs)} references", smap.locate(path + ("ref",)),
                        dotted(path + ("ref",)))
    ref_exprs = []
    for i, r in enumerate(refs):
        rp = path + (("ref", i) if isinstance(term.ref, list) else ("ref",))
        if isinstance(r, str):
            node = parse_at(r, smap, rp)
            check_at(node, env, smap, rp, r)
            ref_exprs.append(to_casadi(node, env))
        elif isinstance(r, dict):
            ref_exprs.append(table_reference(r, env, smap, rp, base_dir))
        else:
            ref_exprs.append(r)
    if references is not None:
        for name, r in zip(names, ref_exprs):
            references.setdefault(name, ca.SX(r))
    W = weight_matrix(term.weight, len(names), smap, path + ("weight",), base_dir)
    e = ca.vertcat(*exprs) - ca.vertcat(*ref_exprs)
    return ca.bilin(ca.DM(W), e, e)


def _cost(terms, model, env, smap, path, base_dir, terminal: bool, references: dict | None = None):
    total = ca.SX(0)
    for i, term in enumerate(terms):
        expr = _term(term, model, env, smap, path + (i,), base_dir, references)
        if terminal and model.nu and ca.depends_on(expr, model.u):
            raise SpecError("a terminal cost cannot depend on inputs (there is no input at the end of the horizon)",
                            smap.locate(path + (i,)), dotted(path + (i,)), hint="move the term to stage_cost")
        total = total + expr
    return total


def _constraints(items, model, env, smap, path, terminal: bool) -> Constraints:
    rows, lbs, ubs, uses, shown, soft = [], [], [], [], [], []
    for i, item in enumerate(items):
        p = path + (i, "expr")
        text = item.expr
        node = parse_at(text, smap, p)
        if not isinstance(node, Compare):
            raise SpecError("a constraint is a comparison such as 'x <= 1', 'a*v >= -2' or '-1 <= x <= 1'",
                            smap.locate(p), dotted(p))
        check_at(node, env, smap, p, text)
        vals = [to_casadi(o, env) for o in node.operands]
        for op, a, b, na, nb in zip(node.ops, vals, vals[1:], node.operands, node.operands[1:]):
            if op in ("<", ">"):
                op = op + "="  # strict and non-strict are the same for a numerical solver
            if isinstance(nb, Num) or (not isinstance(b, float) and ca.SX(b).is_constant()):
                g, c = ca.SX(a), float(ca.evalf(ca.SX(b)))
            elif isinstance(na, Num) or ca.SX(a).is_constant():
                g, c = ca.SX(b), float(ca.evalf(ca.SX(a)))
                op = {"<=": ">=", ">=": "<=", "==": "=="}[op]
            else:
                g, c = ca.SX(a) - ca.SX(b), 0.0
            if g.is_constant():
                raise SpecError("this constraint involves no variable", smap.locate(p), dotted(p))
            if terminal and model.nu and ca.depends_on(g, model.u):
                raise SpecError("a terminal constraint cannot depend on inputs", smap.locate(p), dotted(p))
            rows.append(g)
            lbs.append(c if op in (">=", "==") else -np.inf)
            ubs.append(c if op in ("<=", "==") else np.inf)
            uses.append(bool(model.nu and ca.depends_on(g, model.u)))
            shown.append(text)
            sp = item.soft
            soft.append((np.nan, np.nan, np.nan) if sp is None else
                        (sp.weight, sp.linear_weight, np.inf if sp.max is None else sp.max))
    args = _args(model, with_u=not terminal)
    g = ca.vertcat(*rows) if rows else ca.SX(0, 1)
    fn = ca.Function("terminal_g" if terminal else "path_g", args, [g])
    w = np.array(soft, dtype=float).reshape(-1, 3)
    return Constraints(fn, np.array(lbs), np.array(ubs), np.array(uses, dtype=bool), shown,
                       w[:, 0], w[:, 1], w[:, 2])


def build_objective(ctrl, model: DynamicModel, smap: SourceMap, base_dir: Path,
                    extra_stage_cost=None, clamp=None) -> ControlObjective:
    """``clamp`` = (symbol, expression): what costs and constraints see instead of the symbol (the path
    variable held at the end of the path)."""
    env = model.env()
    if clamp is not None:
        env = {k: ca.substitute(ca.SX(v), clamp[0], clamp[1]) for k, v in env.items()}
    stage_env = {**env, "dt": DT}
    references: dict = {}
    l = _cost(ctrl.stage_cost, model, stage_env, smap, ("controller", "stage_cost"), base_dir, False, references)
    if extra_stage_cost is not None:
        l = l + extra_stage_cost
    e = _cost(ctrl.terminal_cost, model, env, smap, ("controller", "terminal_cost"), base_dir, True)
    if not ctrl.stage_cost and not ctrl.terminal_cost:
        raise SpecError("the controller has no cost", smap.locate(("controller",)), "controller",
                        hint="add stage_cost: [{var: ..., ref: ..., weight: ...}]")
    return ControlObjective(
        stage=ca.Function("l", _args(model), [l]),
        terminal=ca.Function("e", _args(model, with_u=False), [e]),
        path=_constraints(ctrl.constraints, model, stage_env, smap, ("controller", "constraints"), False),
        final=_constraints(ctrl.terminal_constraints, model, env, smap, ("controller", "terminal_constraints"),
                           True),
        references=references,
    )
