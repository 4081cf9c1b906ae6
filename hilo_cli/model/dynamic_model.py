"""A model in CasADi form: the symbols, the right-hand sides, names, bounds and metadata that every later
stage (discretization, linearization, the plant, the controllers) works from."""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from hilo_cli.lang.functions import TIME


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
    u0: np.ndarray | None = None  # the input applied before the first sample (rate costs start there); None: 0
    scale: dict | None = None  # 'x', 'u', 'z' -> typical magnitudes (NMPC's NLP variables are value/scale)
    time_unit: str = "s"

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

    @property
    def u_rest(self) -> np.ndarray:
        """The input at rest: zero, clipped into the input bounds (no controller, a PID's other inputs)."""
        return np.clip(np.zeros(self.nu), *self.bounds["u"])

    @property
    def u_before(self) -> np.ndarray:
        """The input applied before the first sample: model.u0 (default 0)."""
        return np.zeros(self.nu) if self.u0 is None else np.asarray(self.u0, float)

    def scales(self, kind: str) -> np.ndarray:
        """The scale of each state ('x'), input ('u') or algebraic variable ('z'); 1 where none is given."""
        n = {"x": self.nx, "u": self.nu, "z": self.nz}[kind]
        if self.scale is None or kind not in self.scale:
            return np.ones(n)
        return np.asarray(self.scale[kind], float)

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
