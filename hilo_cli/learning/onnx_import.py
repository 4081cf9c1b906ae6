"""A network from an ONNX file, rebuilt as a CasADi SX expression, as learning/ann.py rebuilds a trained one from
its weights: the graph's nodes are evaluated once on symbols, in float64, with the operators of
learning/onnx_ops.py; anything else is refused by its name. Nothing in the file runs: its bytes (read by
load/data_files.py, within a size limit) are parsed as protobuf by the onnx package (``onnx.load`` with
``load_external_data=False``), and a tensor that names an external file is refused, not followed.

The graph's inputs (those that are not initializers) take the component's arguments in their order, each as
many as its shape holds: a leading dimension that is symbolic (a batch) counts as 1, every other must be a
number. Its outputs, flattened and in order, are the component's outputs."""

from __future__ import annotations

import io
import math

import casadi as ca

from hilo_cli.learning.onnx_ops import SUPPORTED, apply
from hilo_cli.learning.onnx_tensors import FLOAT_TYPES, Budget, OnnxError, Tensor, array_of
from hilo_cli.spec.learning import MAX_WEIGHTS

MAX_NODES = 10_000
DOMAINS = ("", "ai.onnx")
EXPORT_HINT = "export the network with the operators docs/learning.md lists (feed-forward layers and activations)"


def load_model(data: bytes):
    """The ModelProto of an ONNX file's bytes; OnnxError when it is none hilo reads."""
    try:
        import onnx
    except ImportError:
        raise OnnxError("reading an ONNX file needs the onnx package", hint="pip install -e '.[learning]'") from None
    try:
        model = onnx.load(io.BytesIO(data), load_external_data=False)
    except Exception as e:  # noqa: BLE001 - protobuf raises its DecodeError and others on bytes that are no model
        raise OnnxError(f"not a readable ONNX model ({type(e).__name__})", hint="give a .onnx file") from None
    if not model.HasField("graph") or not len(model.graph.output):
        raise OnnxError("the ONNX model holds no graph with outputs", hint="give a .onnx file")
    if len(model.graph.sparse_initializer):
        raise OnnxError("the graph has sparse initializers, which hilo does not read", hint=EXPORT_HINT)
    return model


def opset_of(model) -> int:
    versions = [o.version for o in model.opset_import if o.domain in DOMAINS]
    return int(versions[0]) if versions else 1


def _shape(vi) -> tuple[tuple[int, ...], str]:
    """The shape of a graph input (symbolic leading dimension: 1) and how it reads ('x: [N, 3]')."""
    kind = vi.type.WhichOneof("value")
    if kind != "tensor_type":
        raise OnnxError(f"the input '{vi.name[:60]}' is a {kind or 'value of no type'}, not a tensor", hint=EXPORT_HINT)
    tt = vi.type.tensor_type
    if tt.elem_type not in FLOAT_TYPES:
        raise OnnxError(f"the input '{vi.name[:60]}' holds elements of type {tt.elem_type}, not real numbers",
                        hint="export the network for float or double inputs")
    if not tt.HasField("shape"):
        raise OnnxError(f"the input '{vi.name[:60]}' has no shape", hint="export the network with its input shapes")
    dims, shown = [], []
    for i, d in enumerate(tt.shape.dim):
        if d.HasField("dim_value") and d.dim_value >= 1:
            dims.append(int(d.dim_value))
            shown.append(str(d.dim_value))
        elif i == 0 and len(tt.shape.dim) > 1:
            dims.append(1)
            shown.append(d.dim_param or "?")
        else:
            raise OnnxError(f"the input '{vi.name[:60]}' has no fixed size along its axis {i}",
                            hint="only a leading (batch) dimension may be symbolic")
    return tuple(dims), f"{vi.name[:40]}: [{', '.join(shown)}]"


def _label(node) -> str:
    return f"node '{node.name[:80]}' ({node.op_type[:60]})" if node.name else f"a node {node.op_type[:60]}"


def check_nodes(graph) -> None:
    """Every node an operator hilo rebuilds, before anything is built: the first that is not refused by name."""
    if len(graph.node) > MAX_NODES:
        raise OnnxError(f"the graph has {len(graph.node):,} nodes; at most {MAX_NODES:,}")
    for node in graph.node:
        if node.domain not in DOMAINS:
            raise OnnxError(f"{_label(node)} of the domain '{node.domain[:60]}' is an operator hilo does not rebuild",
                            hint=EXPORT_HINT)
        if node.op_type not in SUPPORTED:
            raise OnnxError(f"{_label(node)} is an operator hilo does not rebuild", hint=EXPORT_HINT)


def _run(node, values: dict, budget: Budget, opset: int) -> None:
    ins = []
    for name in node.input:
        if name == "":
            ins.append(None)
        elif name not in values:
            raise OnnxError(f"{_label(node)} reads '{name[:60]}', which no earlier node gives", hint=EXPORT_HINT)
        else:
            ins.append(values[name])
    from onnx import helper

    try:
        at = {a.name: helper.get_attribute_value(a) for a in node.attribute}
        outs = apply(node.op_type, budget, ins, at, opset)
    except OnnxError as e:
        raise OnnxError(f"{_label(node)}: {e.message}", e.hint or EXPORT_HINT) from None
    # CasADi's SWIG wrappers raise a RuntimeError subclass ("Wrong number or type of arguments") for operands a
    # graph gives in shapes or types it cannot combine: a property of the file, reported at its node
    except (ValueError, TypeError, KeyError, IndexError, RuntimeError) as e:
        why = (str(e).strip().splitlines() or [type(e).__name__])[-1][:160]
        raise OnnxError(f"{_label(node)} cannot be rebuilt ({why})", hint=EXPORT_HINT) from None
    extra = [o for o in node.output[len(outs):] if o]
    if extra:
        raise OnnxError(f"{_label(node)}: hilo gives only its first output, and '{extra[0][:60]}' is used",
                        hint=EXPORT_HINT)
    for name, t in zip(node.output, outs):
        if name:
            values[name] = t


def _constants(graph) -> dict[str, Tensor]:
    values, weights = {}, 0
    for init in graph.initializer:
        a = array_of(init, f"the initializer '{init.name[:60]}'")
        values[init.name] = Tensor(tuple(a.shape), a)
        weights += a.size
    for node in graph.node:
        for a in node.attribute:
            if a.HasField("t"):
                weights += math.prod(a.t.dims)
    if weights > MAX_WEIGHTS:
        raise OnnxError(f"the graph holds {weights:,} constants; at most {MAX_WEIGHTS:,} (as for a network hilo "
                        "trains: it becomes a CasADi expression with as many operations)")
    return values


def onnx_function(data: bytes, name: str, n_in: int, n_out: int) -> ca.Function:
    """``name``(x) -> y of the ONNX graph in ``data``, x the ``n_in`` numbers its inputs take and y the ``n_out``
    numbers its outputs give (in order, flattened); OnnxError when hilo does not rebuild it."""
    model = load_model(data)
    graph, opset = model.graph, opset_of(model)
    check_nodes(graph)
    values = _constants(graph)
    inputs = [(vi.name, *_shape(vi)) for vi in graph.input if vi.name not in values]
    taken = sum(math.prod(s) for _, s, _ in inputs)
    if taken != n_in:
        shown = ", ".join(t for _, _, t in inputs) or "no inputs"
        raise OnnxError(f"the graph takes {taken} number{'s' if taken != 1 else ''} ({shown}), the component has "
                        f"{n_in} input{'s' if n_in != 1 else ''}", hint="list in inputs: one name per number the "
                                                                         "graph takes, in its order")
    x = ca.SX.sym("x", n_in)
    at = 0
    for vname, shape, _ in inputs:
        values[vname] = Tensor(shape, x[at:at + math.prod(shape)])
        at += math.prod(shape)
    budget = Budget()
    for node in graph.node:
        _run(node, values, budget, opset)
    missing = [o.name for o in graph.output if o.name not in values]
    if missing:
        raise OnnxError(f"no node gives the graph's output '{missing[0][:60]}'", hint=EXPORT_HINT)
    outs = [values[o.name] for o in graph.output]
    given = sum(t.size for t in outs)
    if given != n_out:
        shown = ", ".join(f"{o.name[:40]}: {list(t.shape)}" for o, t in zip(graph.output, outs))
        raise OnnxError(f"the graph gives {given} number{'s' if given != 1 else ''} ({shown}), the component has "
                        f"{n_out} output{'s' if n_out != 1 else ''}", hint="list in outputs: one name per number "
                                                                           "the graph gives, in its order")
    y = ca.vertcat(*[ca.SX(t.column()) for t in outs])
    return ca.Function(name, [x], [y], ["x"], ["y"])
