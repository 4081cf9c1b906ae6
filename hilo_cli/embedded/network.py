"""Writer: the C99 forward pass of a learned control law (a feed-forward network trained by hilo), rendered from
templates/hilo_ann.h.j2 and hilo_ann.c.j2 with StrictUndefined, with the same API as the MPC solvers
(<name>_init, <name>_solve(x, u), <name>_iterations), so that the same board project, firmware and serial
protocol run it.

The network is the one of learning/ann.py: the hidden layers see (x - x_shift) / x_scale, h = act(W h + b),
the last layer is linear and its output is multiplied by y_scale and shifted by y_shift. Both scalers are
folded into the weights here, in double, before the constants are written (W0 / x_scale, b0 - W0 (x_shift /
x_scale); y_scale W_L, y_scale b_L + y_shift): the same function, up to rounding. Then u is clipped to the
inputs' finite bounds when the law projects. This package knows nothing of learning/: the network arrives as
the arrays of its artefact (weights.npz: W0.., b0.., the scalers, the activations)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hilo_cli import __version__
from hilo_cli.embedded.codegen import _fmt, environment

LAW_METHOD = "ann"  # METHOD_CODE's entry, as the board reports it in INFO
# the activations as learning/ann.py computes them (torch's): its constants, held equal by the tests
LEAKY_SLOPE = 0.01
SOFTPLUS_THRESHOLD = 20.0
ACTIVATIONS = ("relu", "tanh", "sigmoid", "softplus", "gelu", "silu", "leaky_relu", "linear")


@dataclass
class LawNetwork:
    """What the C law is made of: the layers (weights out x in, biases) with the scalers folded in, the hidden
    layers' activations, which entries of the state x the law reads (in its inputs' order), the input bounds
    (-inf/inf where there is none) and whether u is clipped to them."""

    weights: list[np.ndarray]
    biases: list[np.ndarray]
    activations: list[str]
    index: list[int]
    nx: int
    lb: np.ndarray
    ub: np.ndarray
    project: bool

    @property
    def widths(self) -> list[int]:
        return [self.weights[0].shape[1]] + [W.shape[0] for W in self.weights]

    @property
    def weight_count(self) -> int:
        return int(sum(W.size + b.size for W, b in zip(self.weights, self.biases)))


def fold(arrays: dict) -> tuple[list[np.ndarray], list[np.ndarray], list[str]]:
    """The layers of an artefact's arrays with the input scaler folded into the first and the output scaler
    into the last (computed in double): W0 / x_scale (by column), b0 - W0 (x_shift / x_scale); y_scale W_L (by
    row), y_scale b_L + y_shift. ValueError for arrays that are no network of learning/ann.py."""
    n = sum(1 for k in arrays if k.startswith("W") and k[1:].isdigit())
    if n == 0 or any(f"W{k}" not in arrays or f"b{k}" not in arrays for k in range(n)):
        raise ValueError("the arrays are no feed-forward network (W0.., b0..)")
    W = [np.array(arrays[f"W{k}"], dtype=float) for k in range(n)]
    b = [np.array(arrays[f"b{k}"], dtype=float).ravel() for k in range(n)]
    acts = [str(a) for a in np.atleast_1d(arrays["activations"])] if n > 1 else []
    if len(acts) != n - 1 or any(a not in ACTIVATIONS for a in acts):
        raise ValueError(f"the network's activations {acts} are not one of {', '.join(ACTIVATIONS)} per hidden layer")
    xs, xc = np.asarray(arrays["x_shift"], float).ravel(), np.asarray(arrays["x_scale"], float).ravel()
    ys, yc = np.asarray(arrays["y_shift"], float).ravel(), np.asarray(arrays["y_scale"], float).ravel()
    b[0] = b[0] - W[0] @ (xs / xc)
    W[0] = W[0] / xc[None, :]
    b[-1] = yc * b[-1] + ys
    W[-1] = yc[:, None] * W[-1]
    if not all(np.all(np.isfinite(v)) for v in W + b):
        raise ValueError("the folded weights are not all finite")
    return W, b, acts


def _layers(net: LawNetwork, precision: str) -> tuple[list[dict], list[str]]:
    """Each layer's constants and the buffers it reads and writes: 'in', then h0 and h1 in turn, then 'out'."""
    layers, buffers = [], []
    n = len(net.weights)
    for k, (W, b) in enumerate(zip(net.weights, net.biases)):
        src = "in" if k == 0 else ("h0", "h1")[(k - 1) % 2]
        dst = "out" if k == n - 1 else ("h0", "h1")[k % 2]
        if dst != "out" and dst not in buffers:
            buffers.append(dst)
        layers.append({"k": k, "rows": W.shape[0], "cols": W.shape[1], "W": _fmt(W, precision),
                       "b": _fmt(b, precision), "src": src, "dst": dst,
                       "activation": net.activations[k] if k < n - 1 else "linear"})
    return layers, buffers


def _bounds(net: LawNetwork, precision: str) -> list[dict]:
    """The finite bounds of each input, when the law projects."""
    if not net.project:
        return []
    out = []
    for i, (lo, hi) in enumerate(zip(net.lb, net.ub)):
        out.append({"i": i, "lo": _fmt([lo], precision) if np.isfinite(lo) else None,
                    "hi": _fmt([hi], precision) if np.isfinite(hi) else None})
    return [b for b in out if b["lo"] is not None or b["hi"] is not None]


def law_context(net: LawNetwork, name: str, source: str, precision: str) -> dict:
    """Everything the law's templates and the board project's read."""
    from hilo_cli.embedded.codegen import METHOD_CODE

    layers, buffers = _layers(net, precision)
    widths = net.widths
    nu = widths[-1]
    used = sorted({a for a in net.activations if a != "linear"})
    real = "double" if precision == "double" else "float"
    size = 8 if real == "double" else 4
    text = "-".join(str(w) for w in widths)
    return {
        "name": name, "version": __version__, "source": source, "prefix": name.upper(), "header": f"{name}.h",
        "guard": f"{name.upper()}_H", "real": real, "nx": net.nx, "nu": nu, "N": 1, "nv": nu, "m": 0,
        "nin": widths[0], "index": list(net.index), "width": max([1] + widths[1:-1]), "layers": layers,
        "buffers": buffers, "activations": used, "bounds": _bounds(net, precision), "project": net.project,
        "fn": "f" if real == "float" else "", "libm": True,  # fma, and the activations' functions
        "zero": _fmt([0.0], precision), "one": _fmt([1.0], precision), "half": _fmt([0.5], precision),
        "sqrt2": _fmt([np.sqrt(2.0)], precision), "slope": _fmt([LEAKY_SLOPE], precision),
        "threshold": _fmt([SOFTPLUS_THRESHOLD], precision), "threshold_text": f"{SOFTPLUS_THRESHOLD:g}",
        "slope_text": f"{LEAKY_SLOPE:g}", "method_code": METHOD_CODE[LAW_METHOD],
        "ram_estimate": size * (len(buffers) * max([1] + widths[1:-1]) + widths[0] + nu) + 64,
        "method_text": f"a {text} network ({', '.join(net.activations) or 'no hidden layer'}; the last layer "
                       f"linear), {net.weight_count} weights and biases, scalers folded in"
                       + (", u clipped to the input bounds." if net.project else "."),
        "iteration_text": "none: a forward pass, always 0",
    }


def render_law(net: LawNetwork, name: str, source: str, precision: str) -> dict[str, str]:
    """The law's files by name: <name>.h and <name>.c."""
    from hilo_cli.embedded.codegen import render_solver

    return render_solver(environment(), law_context(net, name, source, precision))
