"""Builder: the path and terminal constraints of a controller spec as one CasADi function per block, each
row a comparison split into g within [lb, ub], soft rows with their slack weights."""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from hilo_cli.errors import SpecError, dotted
from hilo_cli.lang.functions import BUILTINS, FunctionTable
from hilo_cli.lang.located import check_at, parse_at
from hilo_cli.lang.nodes import Compare, Num
from hilo_cli.lang.translate import to_casadi
from hilo_cli.load.source_map import SourceMap
from hilo_cli.model.dynamic_model import DynamicModel

DT = ca.SX.sym("dt")  # the length of the sampling interval, a name stage costs and path constraints may use


def stage_args(model: DynamicModel, with_u: bool = True) -> list:
    """The arguments of stage functions, (t, x, z, u, p, dt), or (t, x, z, p) at the end of the horizon."""
    return [model.t, model.x, model.z] + ([model.u, model.p, DT] if with_u else [model.p])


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


def build_constraints(items, model: DynamicModel, env: dict, smap: SourceMap, path: tuple, terminal: bool,
                      functions: FunctionTable = BUILTINS) -> Constraints:
    """The rows of a constraints list; a chained comparison gives a row per comparison."""
    rows, lbs, ubs, uses, shown, soft = [], [], [], [], [], []
    for i, item in enumerate(items):
        p = path + (i, "expr")
        text = item.expr
        node = parse_at(text, smap, p)
        if not isinstance(node, Compare):
            raise SpecError("a constraint is a comparison such as 'x <= 1', 'a*v >= -2' or '-1 <= x <= 1'",
                            smap.locate(p), dotted(p))
        check_at(node, env, smap, p, text, functions=functions)
        vals = [to_casadi(o, env, functions) for o in node.operands]
        for op, a, b, na, nb in zip(node.ops, vals, vals[1:], node.operands, node.operands[1:]):
            if op in ("<", ">"):
                op = op + "="  # strict and non-strict are the same for a numerical solver
            if isinstance(nb, Num) or ca.SX(b).is_constant():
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
    args = stage_args(model, with_u=not terminal)
    g = ca.vertcat(*rows) if rows else ca.SX(0, 1)
    fn = ca.Function("terminal_g" if terminal else "path_g", args, [g])
    w = np.array(soft, dtype=float).reshape(-1, 3)
    return Constraints(fn, np.array(lbs), np.array(ubs), np.array(uses, dtype=bool), shown,
                       w[:, 0], w[:, 1], w[:, 2])
