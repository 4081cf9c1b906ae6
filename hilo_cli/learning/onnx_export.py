"""A trained network as an ONNX graph (``hilo train --onnx``), written with onnx.helper: the scalers and every
layer as the nodes that compute what the CasADi expression of learning/ann.py computes, in the same order, so
the graph maps the raw inputs to the raw outputs as hilo does: Sub and Div (the input scaler), Gemm per layer,
the activation, Mul and Add (the output scaler). Activations without an ONNX operator of the same definition
are composed: gelu of Div, Erf, Add and Mul; silu of Sigmoid and Mul; softplus keeps torch's threshold (above
20 it is the identity) with Greater and Where; leaky_relu is Max(z, 0.01 z), since LeakyRelu's alpha is a float32
attribute. Every number is a float64 initializer, with a symbolic batch dimension N."""

from __future__ import annotations

import json
import math

import numpy as np

from hilo_cli import __version__
from hilo_cli.learning.ann import LEAKY_SLOPE, SOFTPLUS_THRESHOLD, Network

OPSET = 17
IR_VERSION = 8  # of opset 17: runtimes of 2022 on read it


class _Graph:
    def __init__(self):
        self.nodes, self.initializers, self._n = [], [], 0

    def name(self, base: str) -> str:
        self._n += 1
        return f"{base}_{self._n}"

    def const(self, base: str, value) -> str:
        from onnx import numpy_helper

        name = self.name(base)
        self.initializers.append(numpy_helper.from_array(np.asarray(value, dtype=np.float64), name))
        return name

    def node(self, op: str, inputs: list[str], output: str | None = None, **attrs) -> str:
        from onnx import helper

        name = self.name(op.lower())
        out = output or name
        self.nodes.append(helper.make_node(op, inputs, [out], name=name, **attrs))
        return out


def _activation(g: _Graph, act: str, z: str) -> str:
    """The nodes of hilo's activation ``act`` (learning/ann.py's casadi_activation) of the tensor ``z``."""
    if act == "linear":
        return z
    if act in ("relu", "tanh", "sigmoid"):
        return g.node({"relu": "Relu", "tanh": "Tanh", "sigmoid": "Sigmoid"}[act], [z])
    if act == "leaky_relu":  # max(z, 0.01 z) as hilo computes it: LeakyRelu's alpha would be a float32
        return g.node("Max", [z, g.node("Mul", [g.const("slope", LEAKY_SLOPE), z])])
    if act == "silu":
        return g.node("Mul", [z, g.node("Sigmoid", [z])])
    if act == "gelu":  # 0.5 * z * (1 + erf(z / sqrt(2)))
        half = g.node("Mul", [g.const("half", 0.5), z])
        erf = g.node("Erf", [g.node("Div", [z, g.const("sqrt2", math.sqrt(2.0))])])
        return g.node("Mul", [half, g.node("Add", [g.const("one", 1.0), erf])])
    if act == "softplus":  # torch's: z above the threshold, else ln(1 + exp(z))
        above = g.node("Greater", [z, g.const("threshold", SOFTPLUS_THRESHOLD)])
        return g.node("Where", [above, z, g.node("Softplus", [z])])
    raise ValueError(f"unknown activation '{act}'")


def network_onnx(net: Network, name: str, inputs: list[str], outputs: list[str]) -> bytes:
    """The ONNX model (serialized) of ``net``: input x [N, n_inputs] and output y [N, n_outputs], float64; the
    component's input and output names in its metadata ('inputs', 'outputs', JSON lists)."""
    import onnx
    from onnx import TensorProto, helper

    g = _Graph()
    h = g.node("Sub", ["x", g.const("x_shift", net.x_shift)])
    h = g.node("Div", [h, g.const("x_scale", net.x_scale)])
    for k, (W, b) in enumerate(zip(net.weights, net.biases)):
        h = g.node("Gemm", [h, g.const(f"W{k}", W), g.const(f"b{k}", b)], transB=1)
        if k < len(net.activations):
            h = _activation(g, net.activations[k], h)
    h = g.node("Mul", [h, g.const("y_scale", net.y_scale)])
    g.node("Add", [h, g.const("y_shift", net.y_shift)], output="y")
    graph = helper.make_graph(
        g.nodes, name, [helper.make_tensor_value_info("x", TensorProto.DOUBLE, ["N", net.n_inputs])],
        [helper.make_tensor_value_info("y", TensorProto.DOUBLE, ["N", net.n_outputs])], g.initializers)
    model = helper.make_model(graph, producer_name="hilo", producer_version=__version__, ir_version=IR_VERSION,
                              opset_imports=[helper.make_opsetid("", OPSET)],
                              doc_string=f"{name}({', '.join(inputs)}) -> {', '.join(outputs)}, trained by hilo")
    helper.set_model_props(model, {"inputs": json.dumps(list(inputs)), "outputs": json.dumps(list(outputs))})
    onnx.checker.check_model(model)
    return model.SerializeToString()
