"""Builder: the scenario tree of multi-stage robust NMPC from a controller's `scenarios:`.

A combination is one value of every uncertain parameter (all combinations of the listed values, or the i-th
values together). The tree branches into every combination at each of the first R = robust_horizon stages and
not after: its leaves are the sequences (c_0, ..., c_{R-1}), n^R of them for n combinations. Along a leaf the
interval from stage k to k+1 runs with c_min(k, R-1) (after the robust horizon the last realization holds).
The node of a leaf at stage k is the set of leaves that share its first min(k, R) realizations - they share
the state x_k and the input u_k there (non-anticipativity); a node is named by its first leaf, so node 0 is
always on the nominal leaf (every parameter at its first listed value). A leaf's weight is the product of
its combinations' weights (normalized to sum 1), a node's the sum of its leaves'.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from hilo_cli.errors import SpecError, suggest
from hilo_cli.load.source_map import SourceMap

MAX_LEAVES = 1_000  # each leaf is a copy of the horizon in the NLP; 9 combinations over 3 stages give 729


@dataclass
class Leaf:
    nodes: list[int]  # the node at stages 0..N
    combos: list[int]  # the combination of each interval 0..N-1
    weight: float


@dataclass
class ScenarioTree:
    index: np.ndarray  # the uncertain parameters' indices in the model's parameter vector
    names: list[str]
    values: np.ndarray  # combinations x uncertain parameters
    weights: np.ndarray  # per combination, summing to 1
    robust_horizon: int

    @property
    def n(self) -> int:
        return len(self.values)

    def leaves(self, N: int) -> list[Leaf]:
        n, R = self.n, self.robust_horizon
        out = []
        for leaf, digits in enumerate(itertools.product(range(n), repeat=R)):
            nodes = [(leaf // n ** (R - min(k, R))) * n ** (R - min(k, R)) for k in range(N + 1)]
            combos = [digits[min(k, R - 1)] for k in range(N)]
            out.append(Leaf(nodes, combos, float(np.prod(self.weights[list(digits)]))))
        return out

    def parameters(self, p_values: np.ndarray, combo: int) -> np.ndarray:
        p = np.array(p_values, dtype=float)
        p[self.index] = self.values[combo]
        return p


def build_tree(sc, parameters: list[str], smap: SourceMap, horizon: int) -> ScenarioTree:
    """The tree of a `scenarios:` section over the model's parameters (errors located in the spec)."""
    base = ("controller", "scenarios")
    names = list(sc.parameters)
    for name in names:
        if name not in parameters:
            where = base + ("parameters", name)
            raise SpecError(f"'{name}' is not a parameter of the model: scenarios vary model parameters",
                            smap.locate(where, key=True), f"controller.scenarios.parameters.{name}",
                            hint=suggest(name, parameters) or ("declare it under model.parameters" if not parameters
                                                               else "parameters: " + ", ".join(parameters)))
    lists = [sc.parameters[n] for n in names]
    if sc.combine == "all":
        values = np.array(list(itertools.product(*lists)), dtype=float)
    else:
        lengths = {len(v) for v in lists}
        if len(lengths) > 1:
            raise SpecError(f"combine: list needs value lists of one length, got {sorted(lengths)}",
                            smap.locate(base + ("combine",)), "controller.scenarios.combine",
                            hint="give every parameter as many values, or use combine: all")
        values = np.array(list(zip(*lists)), dtype=float)
    if sc.weights is not None and len(sc.weights) != len(values):
        raise SpecError(f"{len(sc.weights)} weights for {len(values)} combinations", smap.locate(base + ("weights",)),
                        "controller.scenarios.weights", hint="one weight per combination, in the order of combine")
    w = np.ones(len(values)) if sc.weights is None else np.array(sc.weights, dtype=float)
    R = min(sc.robust_horizon, horizon)
    if len(values) ** R > MAX_LEAVES:
        raise SpecError(f"{len(values)} combinations over a robust horizon of {R} give {len(values) ** R} scenarios "
                        f"(at most {MAX_LEAVES})", smap.locate(base + ("robust_horizon",)),
                        "controller.scenarios.robust_horizon", hint="shorten the robust horizon or use fewer values")
    return ScenarioTree(np.array([parameters.index(n) for n in names], dtype=int), names, values, w / w.sum(), R)
