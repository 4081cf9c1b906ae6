"""Builder: the costs of a controller spec, and with its constraints the whole objective, as CasADi functions
of (t, x, z, u, p, dt).

``dt`` is the length of the sampling interval: a constant, or a decision variable when the controller
optimizes its sampling intervals; stage costs and path constraints may use it by name.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca

from hilo_cli.errors import SpecError, dotted, suggest
from hilo_cli.lang.functions import BUILTINS, FunctionTable
from hilo_cli.lang.located import check_at, parse_at
from hilo_cli.lang.translate import to_casadi
from hilo_cli.load.data_files import DataFiles
from hilo_cli.load.source_map import SourceMap
from hilo_cli.model.dynamic_model import DynamicModel
from hilo_cli.model.matrices import weight_matrix
from hilo_cli.ocp.constraints import DT, Constraints, build_constraints, stage_args
from hilo_cli.ocp.rates import Rates, build_rates
from hilo_cli.ocp.references import table_reference
from hilo_cli.ocp.scenario_tree import ScenarioTree, build_tree


@dataclass
class ControlObjective:
    stage: ca.Function  # l(t, x, z, u, p, dt)
    terminal: ca.Function  # e(t, x, z, p)
    path: Constraints
    final: Constraints  # terminal constraints, fn(t, x, z, p)
    references: dict  # variable name -> its stage-cost reference expression (first term that names it)
    rates: Rates | None = field(default=None)  # input-rate cost and bounds
    scenarios: ScenarioTree | None = field(default=None)  # multi-stage NMPC's tree of uncertain parameters


def _term(term, model: DynamicModel, env: dict, smap: SourceMap, path: tuple, files: DataFiles,
          functions: FunctionTable, references: dict | None = None, dare=None):
    if term.expr is not None:
        p = path + ("expr",)
        node = parse_at(term.expr, smap, p)
        check_at(node, env, smap, p, term.expr, functions=functions)
        return to_casadi(node, env, functions)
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
            check_at(node, env, smap, rp, r, functions=functions)
            ref_exprs.append(to_casadi(node, env, functions))
        elif isinstance(r, dict):
            ref_exprs.append(table_reference(r, env, smap, rp, files))
        else:
            ref_exprs.append(r)
    if references is not None:
        for name, r in zip(names, ref_exprs):
            references.setdefault(name, ca.SX(r))
    if isinstance(term.weight, str) and term.weight == "dare":
        if dare is None:
            raise SpecError("weight dare is for a terminal cost term over the states", smap.locate(path + ("weight",)),
                            dotted(path + ("weight",)), hint="give a stage cost's weight as a number or matrix")
        W = dare(names, ref_exprs, path)
    else:
        W = weight_matrix(term.weight, len(names), smap, path + ("weight",), files)
    e = ca.vertcat(*exprs) - ca.vertcat(*ref_exprs)
    return ca.bilin(ca.DM(W), e, e)


def _cost(terms, model, env, smap, path, files, functions, terminal: bool, references: dict | None = None,
          dare=None):
    total = ca.SX(0)
    for i, term in enumerate(terms):
        expr = _term(term, model, env, smap, path + (i,), files, functions, references, dare)
        if terminal and model.nu and ca.depends_on(expr, model.u):
            raise SpecError("a terminal cost cannot depend on inputs (there is no input at the end of the horizon)",
                            smap.locate(path + (i,)), dotted(path + (i,)), hint="move the term to stage_cost")
        total = total + expr
    return total


def build_objective(ctrl, model: DynamicModel, smap: SourceMap, files: DataFiles, extra_stage_cost=None,
                    clamp=None, functions: FunctionTable = BUILTINS) -> ControlObjective:
    """``clamp`` = (symbol, expression): what costs and constraints see instead of the symbol (the path
    variable held at the end of the path)."""
    env = model.env()
    if clamp is not None:
        env = {k: ca.substitute(ca.SX(v), clamp[0], clamp[1]) for k, v in env.items()}
    stage_env = {**env, "dt": DT}
    references: dict = {}
    l = _cost(ctrl.stage_cost, model, stage_env, smap, ("controller", "stage_cost"), files, functions, False,
              references)
    if extra_stage_cost is not None:
        l = l + extra_stage_cost
    def dare(names, refs, path):
        from hilo_cli.ocp.terminal_weight import dare_weight

        return dare_weight(names, refs, l, references, model, smap, path)

    e = _cost(ctrl.terminal_cost, model, env, smap, ("controller", "terminal_cost"), files, functions, True,
              dare=dare)
    if not ctrl.stage_cost and not ctrl.terminal_cost:
        raise SpecError("the controller has no cost", smap.locate(("controller",)), "controller",
                        hint="add stage_cost: [{var: ..., ref: ..., weight: ...}]")
    return ControlObjective(
        stage=ca.Function("l", stage_args(model), [l]),
        terminal=ca.Function("e", stage_args(model, with_u=False), [e]),
        path=build_constraints(ctrl.constraints, model, stage_env, smap, ("controller", "constraints"), False,
                               functions),
        final=build_constraints(ctrl.terminal_constraints, model, env, smap, ("controller", "terminal_constraints"),
                                True, functions),
        references=references,
        rates=build_rates(ctrl, model, smap, files),
        scenarios=None if getattr(ctrl, "scenarios", None) is None else
        build_tree(ctrl.scenarios, list(model.parameters), smap, ctrl.horizon),
    )
