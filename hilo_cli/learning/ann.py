"""A trained feed-forward network as plain arrays, and its rebuild as a CasADi expression (and in NumPy).

The network maps inputs x to outputs y through hidden layers h = act(W h + b) and a linear output layer; the
scalers are part of it: the layers see (x - x_shift) / x_scale and their output is multiplied by y_scale and
shifted by y_shift, so a caller only ever sees values in the data's own units. Nothing here imports torch:
a network trained once is rebuilt from its arrays (learning/artefacts.py keeps them in an NPZ file).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import casadi as ca
import numpy as np

ACTIVATIONS = ("relu", "tanh", "sigmoid", "softplus", "gelu", "silu", "leaky_relu", "linear")
LEAKY_SLOPE = 0.01  # torch's default negative slope
SOFTPLUS_THRESHOLD = 20.0  # torch's: above it softplus(z) is z


def casadi_activation(name: str, z):
    """The activation as torch computes it (float64), elementwise on a CasADi expression."""
    if name == "relu":
        return ca.fmax(z, 0)
    if name == "tanh":
        return ca.tanh(z)
    if name == "sigmoid":
        return 1 / (1 + ca.exp(-z))
    if name == "softplus":
        return ca.if_else(z > SOFTPLUS_THRESHOLD, z, ca.log1p(ca.exp(z)))
    if name == "gelu":
        return 0.5 * z * (1 + ca.erf(z / np.sqrt(2.0)))
    if name == "silu":
        return z / (1 + ca.exp(-z))
    if name == "leaky_relu":
        return ca.fmax(z, LEAKY_SLOPE * z)
    if name == "linear":
        return z
    raise ValueError(f"unknown activation '{name}'")


def numpy_activation(name: str, z: np.ndarray) -> np.ndarray:
    from scipy.special import erf, expit

    table = {
        "relu": lambda v: np.maximum(v, 0.0), "tanh": np.tanh, "sigmoid": expit,
        "softplus": lambda v: np.where(v > SOFTPLUS_THRESHOLD, v, np.log1p(np.exp(np.minimum(v, SOFTPLUS_THRESHOLD)))),
        "gelu": lambda v: 0.5 * v * (1 + erf(v / np.sqrt(2.0))), "silu": lambda v: v * expit(v),
        "leaky_relu": lambda v: np.where(v >= 0, v, LEAKY_SLOPE * v), "linear": lambda v: v,
    }
    return table[name](z)


@dataclass
class Network:
    """Weights (out x in) and biases of every layer, the hidden layers' activations (the output layer is
    linear), and the scalers of inputs and outputs."""

    weights: list[np.ndarray]
    biases: list[np.ndarray]
    activations: list[str]  # one per hidden layer
    x_shift: np.ndarray
    x_scale: np.ndarray
    y_shift: np.ndarray
    y_scale: np.ndarray

    @property
    def n_inputs(self) -> int:
        return self.weights[0].shape[1]

    @property
    def n_outputs(self) -> int:
        return self.weights[-1].shape[0]

    def casadi(self, x):
        """y(x) as a CasADi expression of the column x (SX or MX, n_inputs x 1)."""
        h = (x - ca.DM(self.x_shift)) / ca.DM(self.x_scale)
        for k, (W, b) in enumerate(zip(self.weights, self.biases)):
            h = ca.mtimes(ca.DM(W), h) + ca.DM(b)
            if k < len(self.activations):
                h = casadi_activation(self.activations[k], h)
        return h * ca.DM(self.y_scale) + ca.DM(self.y_shift)

    def function(self, name: str) -> ca.Function:
        x = ca.SX.sym("x", self.n_inputs)
        return ca.Function(name, [x], [self.casadi(x)], ["x"], ["y"])

    def numpy(self, X: np.ndarray) -> np.ndarray:
        """y for each row of X (n x n_inputs)."""
        h = (np.atleast_2d(X) - self.x_shift) / self.x_scale
        for k, (W, b) in enumerate(zip(self.weights, self.biases)):
            h = h @ W.T + b
            if k < len(self.activations):
                h = numpy_activation(self.activations[k], h)
        return h * self.y_scale + self.y_shift

    def to_arrays(self) -> dict[str, np.ndarray]:
        out = {f"W{k}": W for k, W in enumerate(self.weights)}
        out.update({f"b{k}": b for k, b in enumerate(self.biases)})
        out.update(x_shift=self.x_shift, x_scale=self.x_scale, y_shift=self.y_shift, y_scale=self.y_scale,
                   activations=np.array(self.activations, dtype=str))
        return out

    @classmethod
    def from_arrays(cls, a: Mapping[str, np.ndarray], n_inputs: int, n_outputs: int, widths: list[int]) -> "Network":
        """The network of an NPZ file, checked against the shape the spec asks for (ValueError otherwise):
        a file that does not fit is never half-used."""
        sizes = [n_inputs, *widths, n_outputs]
        expected = {f"W{k}": (sizes[k + 1], sizes[k]) for k in range(len(sizes) - 1)}
        expected.update({f"b{k}": (sizes[k + 1],) for k in range(len(sizes) - 1)})
        expected.update(x_shift=(n_inputs,), x_scale=(n_inputs,), y_shift=(n_outputs,), y_scale=(n_outputs,),
                        activations=(len(widths),))
        if set(a) != set(expected):
            raise ValueError(f"the arrays are {sorted(a)}, expected {sorted(expected)}")
        for key, shape in expected.items():
            if a[key].shape != shape:
                raise ValueError(f"array {key} has the shape {a[key].shape}, expected {shape}")
            if key != "activations" and (a[key].dtype.kind != "f" or not np.all(np.isfinite(a[key]))):
                raise ValueError(f"array {key} does not hold finite numbers")
        acts = [str(v) for v in a["activations"]]
        if any(v not in ACTIVATIONS for v in acts) or np.any(a["x_scale"] <= 0) or np.any(a["y_scale"] <= 0):
            raise ValueError("unknown activations or non-positive scales")
        n = len(sizes) - 1
        return cls([np.asarray(a[f"W{k}"], float) for k in range(n)], [np.asarray(a[f"b{k}"], float) for k in range(n)],
                   acts, *(np.asarray(a[k], float) for k in ("x_shift", "x_scale", "y_shift", "y_scale")))
