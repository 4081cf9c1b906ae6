"""ONNX in and out for networks, each against an independent reference: torch networks exported by torch's own
exporter load into hilo equal to torch's forward pass; graphs written with onnx.helper equal onnx's
ReferenceEvaluator; what `hilo train --onnx` writes, run by the ReferenceEvaluator, equals hilo's CasADi
expression; an operator hilo does not rebuild is refused by name; a network from ONNX drives `hilo run`."""

import json
import math
import subprocess
import sys
import warnings

import casadi as ca
import numpy as np
import pytest
from typer.testing import CliRunner

onnx = pytest.importorskip("onnx")
torch = pytest.importorskip("torch")

from onnx import TensorProto, helper, numpy_helper  # noqa: E402
from onnx.reference import ReferenceEvaluator  # noqa: E402
from onnx.reference.op_run import OpRun  # noqa: E402

from hilo_cli.cli.app import app  # noqa: E402
from hilo_cli.learning.ann import ACTIVATIONS, Network  # noqa: E402
from hilo_cli.learning.onnx_export import network_onnx  # noqa: E402
from hilo_cli.learning.onnx_import import onnx_function  # noqa: E402

TORCH_ACTS = {"relu": lambda: torch.nn.ReLU(), "tanh": lambda: torch.nn.Tanh(), "sigmoid": lambda: torch.nn.Sigmoid(),
              "softplus": lambda: torch.nn.Softplus(), "gelu": lambda: torch.nn.GELU(), "silu": lambda: torch.nn.SiLU(),
              "leaky_relu": lambda: torch.nn.LeakyReLU(0.2), "linear": lambda: torch.nn.Identity(),
              "elu": lambda: torch.nn.ELU(0.7), "selu": torch.nn.SELU, "softsign": torch.nn.Softsign}


def cli(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


def close(ours, ref, tol=1e-12) -> float:
    """The largest error relative to max(1, |ref|), asserted below ``tol``."""
    err = float(np.max(np.abs(np.asarray(ours) - ref) / np.maximum(1.0, np.abs(ref))))
    assert err <= tol, err
    return err


def torch_export(module, n_in: int, path, opset: int | None = None, batch: str | None = "N") -> None:
    """torch's own (TorchScript) exporter, float64; ``batch`` names a symbolic leading dimension (None: 1)."""
    module.eval()
    axes = {"x": {0: batch}, "y": {0: batch}} if batch else None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(module, (torch.zeros(1, n_in, dtype=torch.float64),), str(path), dynamo=False,
                          input_names=["x"], output_names=["y"], dynamic_axes=axes, opset_version=opset)


def rebuilt(path, n_in: int, n_out: int) -> ca.Function:
    return onnx_function(path.read_bytes(), "f", n_in, n_out)


def on_rows(f: ca.Function, X: np.ndarray) -> np.ndarray:
    return np.array(f.map(len(X))(X.T)).T


def torch_on_rows(module, X: np.ndarray) -> np.ndarray:
    with torch.no_grad():
        return module(torch.from_numpy(X)).numpy()


def mlp(act: str, seed: int = 0):
    torch.manual_seed(seed)
    lin = lambda a, b: torch.nn.Linear(a, b, dtype=torch.float64)  # noqa: E731
    return torch.nn.Sequential(lin(3, 7), TORCH_ACTS[act](), lin(7, 6), TORCH_ACTS[act](), lin(6, 2))


CASES = [(a, None) for a in TORCH_ACTS] + [("gelu", 17), ("relu", 11), ("tanh", 9)]


@pytest.mark.parametrize("act,opset", CASES, ids=[f"{a}-opset{o or 'default'}" for a, o in CASES])
def test_a_torch_network_loads_equal_to_torchs_forward_pass(tmp_path, act, opset):
    net = mlp(act)
    torch_export(net, 3, tmp_path / "f.onnx", opset)
    X = np.random.default_rng(1).normal(size=(100, 3)) * 2.0
    close(on_rows(rebuilt(tmp_path / "f.onnx", 3, 2), X), torch_on_rows(net, X))


def test_a_float32_network_computes_in_float64_with_its_weights_widened(tmp_path):
    net = mlp("silu").float()
    net.eval()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(net, (torch.zeros(1, 3),), str(tmp_path / "f.onnx"), dynamo=False, input_names=["x"],
                          output_names=["y"], dynamic_axes={"x": {0: "N"}, "y": {0: "N"}})
    assert onnx.load(str(tmp_path / "f.onnx")).graph.initializer[0].data_type == TensorProto.FLOAT
    X = np.random.default_rng(8).normal(size=(100, 3))
    close(on_rows(rebuilt(tmp_path / "f.onnx", 3, 2), X), torch_on_rows(net.double(), X))


class Mixed(torch.nn.Module):
    """Gemm, MatMul, Sub, Mul, Div, Add, Concat, Flatten, Reshape of constants, Elu, LeakyRelu, Sigmoid, Softplus."""

    def __init__(self):
        super().__init__()
        torch.manual_seed(4)
        self.l1 = torch.nn.Linear(3, 4, dtype=torch.float64)
        self.W = torch.nn.Parameter(torch.randn(3, 4, dtype=torch.float64))
        self.c = torch.nn.Parameter(torch.randn(8, dtype=torch.float64))
        self.l2 = torch.nn.Linear(8, 2, dtype=torch.float64)

    def forward(self, x):
        a = torch.nn.functional.elu(self.l1(x), 0.5)
        b = torch.sigmoid(x @ self.W)
        h = torch.cat([a - b, a * b / 3.0], dim=1)
        h = torch.flatten(h.reshape(1, 2, 4), 1)
        h = torch.nn.functional.leaky_relu(h + self.c, 0.1) - torch.nn.functional.softplus(h)
        return self.l2(h)


def test_a_torch_module_of_more_operators_loads_equal_to_torch(tmp_path):
    module = Mixed()
    torch_export(module, 3, tmp_path / "f.onnx", batch=None)
    ops = {n.op_type for n in onnx.load(str(tmp_path / "f.onnx")).graph.node}
    assert {"Gemm", "MatMul", "Concat", "Reshape", "Flatten", "Div", "Sub", "Elu", "LeakyRelu"} <= ops, ops
    X = np.random.default_rng(2).normal(size=(100, 3))
    f = rebuilt(tmp_path / "f.onnx", 3, 2)
    ref = np.vstack([torch_on_rows(module, X[i:i + 1]) for i in range(len(X))])
    close(on_rows(f, X), ref)


def _graph(nodes, inputs, outputs, inits, opset=17, name="g"):
    model = helper.make_model(helper.make_graph(nodes, name, inputs, outputs, inits), ir_version=8,
                              opset_imports=[helper.make_opsetid("", opset)])
    onnx.checker.check_model(model)
    return model


def _init(name, value):
    return numpy_helper.from_array(np.asarray(value, dtype=np.float64), name)


def helper_graph():
    """Two inputs, Concat, Gemm with transA/alpha/beta and a broadcast C, Gemm with transB and alpha, the
    activations with their attributes, Reshape by a Constant node, Transpose, Squeeze, Where, Clip, Max shapes."""
    rng = np.random.default_rng(5)
    D = TensorProto.DOUBLE
    nodes = [
        helper.make_node("Concat", ["a", "b"], ["ab"], axis=0, name="cat"),  # [3, 1]
        helper.make_node("Gemm", ["ab", "B", "C"], ["g1"], transA=1, alpha=0.75, beta=-1.25, name="gemm_ta"),
        helper.make_node("LeakyRelu", ["g1"], ["r1"], alpha=0.375, name="leaky"),  # [1, 4]
        helper.make_node("Elu", ["r1"], ["r2"], alpha=0.5, name="elu"),
        helper.make_node("Selu", ["r2"], ["r3"], alpha=1.5, gamma=1.25, name="selu"),
        helper.make_node("HardSigmoid", ["r3"], ["r4"], alpha=0.25, name="hardsigmoid"),
        helper.make_node("Max", ["r4", "r2"], ["r5"], name="max"),
        helper.make_node("Gemm", ["r5", "W2", "C2"], ["g2"], transB=1, alpha=1.5, name="gemm_tb"),  # [1, 5]
        helper.make_node("Softplus", ["g2"], ["s1"], name="softplus"),
        helper.make_node("Greater", ["g2", "zero"], ["pos"], name="greater"),
        helper.make_node("Where", ["pos", "s1", "g2"], ["w1"], name="where"),
        helper.make_node("Clip", ["w1", "lo", "hi"], ["c1"], name="clip"),
        helper.make_node("Constant", [], ["shape"], value=numpy_helper.from_array(np.array([5, 1], np.int64)),
                         name="const_shape"),
        helper.make_node("Reshape", ["c1", "shape"], ["col"], name="reshape"),  # [5, 1]
        helper.make_node("Transpose", ["col"], ["row"], perm=[1, 0], name="transpose"),  # [1, 5]
        helper.make_node("MatMul", ["row", "M"], ["m1"], name="matmul"),  # [1, 2]
        helper.make_node("Sigmoid", ["m1"], ["m2"], name="sigmoid"),
        helper.make_node("Div", ["m2", "two"], ["m3"], name="div"),
        helper.make_node("Sub", ["m3", "m1"], ["m4"], name="sub"),
        helper.make_node("Tanh", ["m4"], ["m5"], name="tanh"),
        helper.make_node("Flatten", ["m5"], ["m6"], axis=0, name="flatten"),  # [1, 2]
        helper.make_node("Squeeze", ["m6", "axes"], ["y"], name="squeeze"),  # [2]
    ]
    inits = [_init("B", rng.normal(size=(3, 4))), _init("C", rng.normal(size=(4,))),
             _init("W2", rng.normal(size=(5, 4))), _init("C2", rng.normal(size=(1, 5))), _init("zero", 0.0),
             _init("lo", -0.8), _init("hi", 2.5), _init("M", rng.normal(size=(5, 2))), _init("two", 2.0),
             numpy_helper.from_array(np.array([0], np.int64), "axes")]
    return _graph(nodes, [helper.make_tensor_value_info("a", D, [2, 1]), helper.make_tensor_value_info("b", D, [1, 1])],
                  [helper.make_tensor_value_info("y", D, [2])], inits)


def test_a_graph_of_onnx_helper_equals_the_reference_evaluator():
    model = helper_graph()
    f = onnx_function(model.SerializeToString(), "g", 3, 2)
    ref = reference(model)
    X = np.random.default_rng(6).normal(size=(100, 3)) * 2.0
    want = np.array([ref.run(None, {"a": x[:2].reshape(2, 1), "b": x[2:].reshape(1, 1)})[0] for x in X])
    close(on_rows(f, X), want)


def random_network(acts, n_in=3, n_out=2, seed=0, gain=1.0) -> Network:
    rng = np.random.default_rng(seed)
    sizes = [n_in, *[6] * len(acts), n_out]
    return Network([rng.normal(size=(b, a)) * gain for a, b in zip(sizes, sizes[1:])],
                   [rng.normal(size=b) for b in sizes[1:]], list(acts), rng.normal(size=n_in),
                   rng.uniform(0.5, 2, n_in), rng.normal(size=n_out), rng.uniform(0.5, 2, n_out))


class Erf(OpRun):
    """The reference evaluator's Erf in float64: its own rounds every result to float32 (np.vectorize(erf,
    otypes=['f'])), 6e-7 off in a gelu network."""

    op_domain = ""

    def _run(self, x):
        return (np.vectorize(math.erf, otypes=[np.float64])(x).astype(x.dtype),)


def reference(model) -> ReferenceEvaluator:
    return ReferenceEvaluator(model, new_ops=[Erf])


def reference_on_rows(data: bytes, X: np.ndarray) -> np.ndarray:
    return reference(onnx.load_from_string(data)).run(None, {"x": X})[0]


@pytest.mark.parametrize("act", ACTIVATIONS)
def test_an_exported_network_equals_hilos_expression_in_the_reference_evaluator(act):
    """Weights large enough that softplus passes its threshold (20) and every activation its far ends."""
    net = random_network([act, act], gain=4.0)
    data = network_onnx(net, "f", ["a", "b", "c"], ["y", "z"])
    X = np.random.default_rng(3).normal(size=(100, 3)) * 3.0
    hilo = on_rows(net.function("f"), X)
    close(reference_on_rows(data, X), hilo)
    close(on_rows(onnx_function(data, "f", 3, 2), X), hilo)  # and back into hilo


SPEC = """hilo: 1
name: s
model:
  dt: 0.1
  states: {x: {}}
  inputs: {u: {}}
  equations: |
    dx/dt = -f(x, u)[0]
learned:
  f:
    type: ann
    inputs: [x, u]
    outputs: [y, z]
    layers: [5, 5, 5, 5, 5, 5, 5, 5]
    activation: [relu, tanh, sigmoid, softplus, gelu, silu, leaky_relu, linear]
    epochs: 30
    data: {file: d.csv}
simulation:
  steps: 3
"""


def test_hilo_train_onnx_writes_what_the_reference_evaluator_runs_equal_to_casadi(tmp_path):
    rng = np.random.default_rng(0)
    X = rng.normal(size=(200, 2))
    Y = np.column_stack([np.sin(X[:, 0]) * X[:, 1], X[:, 0] ** 2])
    rows = ["x,u,y,z"] + [",".join(repr(float(v)) for v in r) for r in np.column_stack([X, Y])]
    (tmp_path / "d.csv").write_text("\n".join(rows) + "\n")
    (tmp_path / "s.yaml").write_text(SPEC)
    r = cli("train", tmp_path / "s.yaml", "--out", tmp_path / "o", "--onnx", "--no-plots")
    assert r.exit_code == 0, r.output
    folder = tmp_path / "o" / "learning" / "f"
    with np.load(folder / "weights.npz", allow_pickle=False) as z:
        net = Network.from_arrays(dict(z), 2, 2, [5] * 8)
    data = (folder / "model.onnx").read_bytes()
    model = onnx.load_from_string(data)
    onnx.checker.check_model(model)
    assert {p.key: json.loads(p.value) for p in model.metadata_props} == {"inputs": ["x", "u"], "outputs": ["y", "z"]}
    assert {"Sub", "Div", "Gemm", "Erf", "Where", "Greater", "Softplus", "Sigmoid", "Max", "Mul", "Add"} <= \
        {n.op_type for n in model.graph.node}
    Xq = rng.normal(size=(100, 2)) * 2.0
    close(reference_on_rows(data, Xq), on_rows(net.function("f"), Xq))
    summary = json.loads((tmp_path / "o" / "learning" / "summary.json").read_text())
    assert summary["learned"]["f"]["onnx_export"] == "learning/f/model.onnx"


def write(tmp_path, model, name="f.onnx"):
    (tmp_path / name).write_bytes(model.SerializeToString() if hasattr(model, "SerializeToString") else model)


ONNX_SPEC = """hilo: 1
name: s
model:
  time: discrete
  dt: 0.1
  states: {a: {}, b: {}}
  x0: {a: 0.3, b: -0.4}
  inputs: {u: {}}
  equations: |
    a(k+1) = 0.8*a + 0.2*f(a, b, u)[0]
    b(k+1) = 0.8*b + 0.2*f(a, b, u)[1]
learned:
  f: {type: ann, onnx: f.onnx, inputs: [p, q, r], outputs: [y, z]}
simulation:
  steps: 30
  inputs: {u: "sin(3*t)"}
"""
ONNX_LINE = ONNX_SPEC.splitlines().index("  f: {type: ann, onnx: f.onnx, inputs: [p, q, r], outputs: [y, z]}") + 1


def test_a_network_from_onnx_drives_hilo_run_equal_to_torch(tmp_path):
    net = mlp("tanh", seed=7)
    torch_export(net, 3, tmp_path / "f.onnx")
    (tmp_path / "s.yaml").write_text(ONNX_SPEC)
    r = cli("run", tmp_path / "s.yaml", "--out", tmp_path / "o", "--no-plots")
    assert r.exit_code == 0, r.output
    assert not (tmp_path / "o" / "learning" / "f").exists()  # nothing trained, nothing written for it
    lines = (tmp_path / "o" / "trajectory.csv").read_text().splitlines()
    head = lines[0].split(",")
    rows = np.array([[float(v) if v else np.nan for v in ln.split(",")] for ln in lines[1:]])
    col = {h: rows[:, i] for i, h in enumerate(head)}
    x, torch_traj = np.array([0.3, -0.4]), []
    for k in range(31):
        torch_traj.append(x)
        x = 0.8 * x + 0.2 * torch_on_rows(net, np.array([[x[0], x[1], np.sin(3 * 0.1 * k)]]))[0]
    assert np.abs(np.column_stack([col["a"], col["b"]]) - torch_traj).max() <= 1e-12
    assert np.abs(col["a"]).max() > 0.05  # the network moves the states
    r = cli("train", tmp_path / "s.yaml", "--out", tmp_path / "t", "--onnx")  # nothing to train, nothing to export
    assert r.exit_code == 0, r.output
    summary = json.loads((tmp_path / "t" / "learning" / "summary.json").read_text())
    assert summary["learned"] == {"f": {"type": "ann", "onnx": "f.onnx", "trained_because": None}}


def _conv_model():
    D = TensorProto.DOUBLE
    nodes = [helper.make_node("Reshape", ["x", "s"], ["img"], name="to_image"),
             helper.make_node("Conv", ["img", "k"], ["c"], name="conv1"),
             helper.make_node("Flatten", ["c"], ["y"], name="flat")]
    inits = [numpy_helper.from_array(np.array([1, 1, 3, 1], np.int64), "s"), _init("k", np.ones((2, 1, 2, 1)))]
    return _graph(nodes, [helper.make_tensor_value_info("x", D, ["N", 3])],
                  [helper.make_tensor_value_info("y", D, ["N", 4])], inits)


def _lstm_model():
    D = TensorProto.DOUBLE
    nodes = [helper.make_node("Unsqueeze", ["x", "ax"], ["seq"], name="seq"),
             helper.make_node("LSTM", ["seq", "W", "R"], ["", "h"], hidden_size=2, name="lstm7"),
             helper.make_node("Flatten", ["h"], ["y"], name="flat")]
    inits = [numpy_helper.from_array(np.array([0], np.int64), "ax"), _init("W", np.ones((1, 8, 3))),
             _init("R", np.ones((1, 8, 2)))]
    return _graph(nodes, [helper.make_tensor_value_info("x", D, [1, 3])],
                  [helper.make_tensor_value_info("y", D, [1, 2])], inits)


def _external(tmp_path):
    model = mlp_model(tmp_path)
    onnx.save_model(model, str(tmp_path / "f.onnx"), save_as_external_data=True, all_tensors_to_one_file=True,
                    location="weights.bin", size_threshold=0)
    return None


def mlp_model(tmp_path):
    torch_export(mlp("relu"), 3, tmp_path / "f.onnx")
    return onnx.load(str(tmp_path / "f.onnx"))


BAD = [
    ("conv", _conv_model, "node 'conv1' (Conv) is an operator hilo does not rebuild"),
    ("lstm", _lstm_model, "node 'lstm7' (LSTM) is an operator hilo does not rebuild"),
    ("external", _external, "keeps its numbers in an external file"),
    ("garbage", lambda: b"\x08\x07this is not a protobuf\xff\xff", "not a readable ONNX model"),
    ("inputs", lambda: _graph([helper.make_node("Relu", ["x"], ["y"], name="r")],
                              [helper.make_tensor_value_info("x", TensorProto.DOUBLE, ["N", 2])],
                              [helper.make_tensor_value_info("y", TensorProto.DOUBLE, ["N", 2])], []),
     "the graph takes 2 numbers (x: [N, 2]), the component has 3 inputs"),
    ("outputs", lambda: _graph([helper.make_node("Identity", ["x"], ["y"], name="i")],
                               [helper.make_tensor_value_info("x", TensorProto.DOUBLE, ["N", 3])],
                               [helper.make_tensor_value_info("y", TensorProto.DOUBLE, ["N", 3])], []),
     "the graph gives 3 numbers (y: [1, 3]), the component has 2 outputs"),
    ("custom_domain", lambda: helper.make_model(helper.make_graph(
        [helper.make_node("Magic", ["x"], ["y"], domain="com.example", name="m1")], "g",
        [helper.make_tensor_value_info("x", TensorProto.DOUBLE, [3])],
        [helper.make_tensor_value_info("y", TensorProto.DOUBLE, [2])], []),
        opset_imports=[helper.make_opsetid("", 17), helper.make_opsetid("com.example", 1)]),
     "node 'm1' (Magic) of the domain 'com.example' is an operator hilo does not rebuild"),
]


@pytest.mark.parametrize("case,make,message", BAD, ids=[b[0] for b in BAD])
def test_a_graph_hilo_does_not_rebuild_is_one_located_line_exit_2(tmp_path, case, make, message):
    made = make(tmp_path) if case == "external" else make()
    if made is not None:
        write(tmp_path, made)
    (tmp_path / "s.yaml").write_text(ONNX_SPEC)
    r = cli("validate", tmp_path / "s.yaml")
    assert r.exit_code == 2, r.output
    assert len(r.output.strip().splitlines()) == 1 and "Traceback" not in r.output, r.output
    assert f"s.yaml:{ONNX_LINE}:" in r.output and "learned.f.onnx" in r.output and message in r.output, r.output


@pytest.mark.parametrize("edit,message", [
    (("onnx: f.onnx", "onnx: ../f.onnx"), "points outside the spec's folder"),
    (("onnx: f.onnx", "onnx: g.onnx"), "not found"),
    (("outputs: [y, z]}", "outputs: [y, z], epochs: 10}"), "'epochs' is for training a network"),
    (("outputs: [y, z]}", "outputs: [y, z], data: {file: d.csv}}"), "'data' is for training a network"),
    (("onnx: f.onnx, ", ""), "give the training data as exactly one of"),
])
def test_onnx_keys_are_checked_where_they_are_written(tmp_path, edit, message):
    torch_export(mlp("relu"), 3, tmp_path / "f.onnx")
    (tmp_path / "s.yaml").write_text(ONNX_SPEC.replace(*edit))
    r = cli("validate", tmp_path / "s.yaml")
    assert r.exit_code == 2 and message in r.output and "Traceback" not in r.output, r.output


def test_a_file_over_the_size_limit_is_not_read(tmp_path, monkeypatch):
    from hilo_cli.load import data_files

    torch_export(mlp("relu"), 3, tmp_path / "f.onnx")
    monkeypatch.setattr(data_files, "MAX_BINARY_BYTES", (tmp_path / "f.onnx").stat().st_size - 1)
    (tmp_path / "s.yaml").write_text(ONNX_SPEC)
    r = cli("validate", tmp_path / "s.yaml")
    assert r.exit_code == 2 and "bytes; at most" in r.output and f"s.yaml:{ONNX_LINE}:" in r.output, r.output


def test_onnx_is_imported_only_for_an_onnx_file_and_torch_never_for_one(tmp_path):
    torch_export(mlp("relu"), 3, tmp_path / "f.onnx")
    (tmp_path / "s.yaml").write_text(ONNX_SPEC)
    code = ("import sys; from typer.testing import CliRunner; from hilo_cli.cli.app import app; "
            "r = CliRunner().invoke(app, ['validate', sys.argv[1]]); "
            "print(r.exit_code, 'onnx' in sys.modules, 'torch' in sys.modules)")
    spec_without = str(__import__("pathlib").Path(__file__).resolve().parent.parent / "problems" /
                       "race_car_learned_drag.yaml")
    for spec, want in ((spec_without, ["0", "False", "False"]), (str(tmp_path / "s.yaml"), ["0", "True", "False"])):
        out = subprocess.run([sys.executable, "-c", code, spec], capture_output=True, text=True, timeout=120)
        assert out.stdout.split() == want, (spec, out.stdout + out.stderr)


def test_the_limits_in_docs_security_md_are_those_in_force():
    from pathlib import Path

    from hilo_cli.learning import onnx_import, onnx_tensors
    from hilo_cli.load import data_files

    doc = (Path(__file__).resolve().parent.parent / "docs" / "security.md").read_text()
    row = next(line for line in doc.splitlines() if line.startswith("| a network's ONNX file |"))
    for value in (f"{data_files.MAX_BINARY_BYTES // 1_000_000} MB", f"{onnx_import.MAX_NODES:,} nodes",
                  f"{onnx_import.MAX_WEIGHTS:,} numbers", f"{onnx_tensors.MAX_ELEMENTS:,} elements",
                  f"{onnx_tensors.MAX_WORK:,} operations"):
        assert value in row, value
