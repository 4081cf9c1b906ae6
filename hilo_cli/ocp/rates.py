"""Builder: a controller's input-rate terms, (u_k - u_{k-1})' S (u_k - u_{k-1}) and |u_k - u_{k-1}| <= max,
from its `rate_cost` and `rate_bounds` lists (u_{-1} is the input applied at the previous sample, before the
first one model.u0).

The weight S is over all the controller's inputs (zero for those no term names); the bounds are rows of a
Constraints block in the increments du (soft rows get their slack weights as path constraints do).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from hilo_cli.errors import SpecError, dotted, suggest
from hilo_cli.load.data_files import DataFiles
from hilo_cli.load.source_map import SourceMap
from hilo_cli.model.matrices import weight_matrix
from hilo_cli.ocp.constraints import Constraints


@dataclass
class Rates:
    S: np.ndarray  # nu x nu, symmetric positive semidefinite
    bounds: Constraints  # rows on du = u_k - u_{k-1}, fn(du) -> du[rows]
    rows: np.ndarray  # the input index of each bound row

    @property
    def any(self) -> bool:
        return bool(np.any(self.S)) or self.bounds.n > 0

    def cost(self, du) -> ca.SX | float:
        return ca.bilin(ca.DM(self.S), du, du) if np.any(self.S) else 0.0


def _input_index(name, inputs: list[str], others: dict, smap: SourceMap, where: tuple) -> int:
    if name in inputs:
        return inputs.index(name)
    kind = others.get(name)
    problem = f"'{name}' is a {kind}, not an input" if kind else f"unknown input '{name}'"
    hint = suggest(name, inputs) or ("input-rate terms name the model's inputs: " + ", ".join(inputs)
                                     if inputs else "the model has no inputs")
    raise SpecError(f"{problem}: input-rate costs and bounds act on inputs", smap.locate(where), dotted(where),
                    hint=hint)


def build_rates(ctrl, model, smap: SourceMap, files: DataFiles, section: tuple = ("controller",)) -> Rates:
    """The rate weight and bounds of a controller spec over ``model``'s inputs; ``model`` names the others
    (states, algebraic variables, parameters) for the error message."""
    inputs = list(model.inputs)
    others = {n: "state" for n in model.states} | {n: "algebraic variable" for n in model.algebraic} | \
        {n: "parameter" for n in model.parameters} | {n: "output" for n in model.outputs}
    nu = len(inputs)
    S = np.zeros((nu, nu))
    for i, term in enumerate(getattr(ctrl, "rate_cost", []) or []):
        path = section + ("rate_cost", i)
        names = [term.var] if term.var is not None else list(term.vars)
        key = "var" if term.var is not None else "vars"
        idx = [_input_index(n, inputs, others, smap, path + ((key,) if key == "var" else (key, j)))
               for j, n in enumerate(names)]
        W = weight_matrix(term.weight, len(idx), smap, path + ("weight",), files)
        S[np.ix_(idx, idx)] += W
    rows, dmax, soft = [], [], []
    for i, b in enumerate(getattr(ctrl, "rate_bounds", []) or []):
        path = section + ("rate_bounds", i)
        rows.append(_input_index(b.var, inputs, others, smap, path + ("var",)))
        dmax.append(b.max)
        sp = b.soft
        soft.append((np.nan, np.nan, np.nan) if sp is None else
                    (sp.weight, sp.linear_weight, np.inf if sp.max is None else sp.max))
    du = ca.SX.sym("du", nu)
    fn = ca.Function("rate_g", [du], [ca.vertcat(*[du[r] for r in rows]) if rows else ca.SX(0, 1)])
    w = np.array(soft, dtype=float).reshape(-1, 3)
    dmax = np.array(dmax, dtype=float)
    text = [f"|{inputs[r]}(k) - {inputs[r]}(k-1)| <= {m:g}" for r, m in zip(rows, dmax)]
    bounds = Constraints(fn, -dmax, dmax, np.ones(len(rows), dtype=bool), text, w[:, 0], w[:, 1], w[:, 2])
    return Rates(0.5 * (S + S.T), bounds, np.array(rows, dtype=int))
