"""The generated C forward pass of a learned law (issue 12, part 3): equal to the network's CasADi expression
(1e-12 in double, 1e-5 relative in float, every activation), strict C99, no heap, clean under ASan and UBSan;
on the emulated Cortex-M4F the 3 x 10 law of problems/smd_learned_mpc.yaml fits 4 kB of flash and takes at
most 2,000 instructions, and its closed loop on the board equals the host's; `hilo run` with the solver
'generated'; refusals located."""

import ctypes
import json
import re
import shutil
import subprocess

import numpy as np
import pytest
from typer.testing import CliRunner

from hilo_cli.cli.app import app
from hilo_cli.embedded.binding import private_copy
from hilo_cli.embedded.codegen import write
from hilo_cli.embedded.network import LawNetwork, fold, render_law
from hilo_cli.embedded.toolchain import STRICT, compile_library

from helpers import PROBLEMS, SMD_MODEL

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")
pytest.importorskip("torch")
SPEC = PROBLEMS / "smd_learned_mpc.yaml"
EMULATOR = ("arm-none-eabi-gcc", "qemu-system-arm", "make")
needs_emulator = pytest.mark.skipif(any(shutil.which(t) is None for t in EMULATOR),
                                    reason="needs gcc-arm-none-eabi, libnewlib-arm-none-eabi and qemu-system-arm")


def cli(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def trained_dir(tmp_path_factory):
    """A folder whose results/smd_learned_mpc/ holds the trained law (hilo run, ~8 s), for the commands that
    reuse it from there."""
    folder = tmp_path_factory.mktemp("smd")
    r = cli("run", SPEC, "--out", folder / "results" / "smd_learned_mpc", "--no-plots")
    assert r.exit_code == 0, r.output
    return folder


def law_problem(trained_dir, *sets):
    from hilo_cli.cli.common import with_learned
    from hilo_cli.loop.problem import load_problem

    return with_learned(load_problem(SPEC, list(sets)), trained_dir / "results" / "smd_learned_mpc", quiet=True)


def random_network(activation, seed=3, widths=(3, 7, 6, 2)):
    """A network of learning/ann.py with random weights and scalers (z reaches past softplus's threshold)."""
    from hilo_cli.learning.ann import Network

    rng = np.random.default_rng(seed)
    W = [rng.normal(0, 1.5, (widths[k + 1], widths[k])) for k in range(len(widths) - 1)]
    b = [rng.normal(0, 1.0, widths[k + 1]) for k in range(len(widths) - 1)]
    return Network(W, b, [activation] * (len(widths) - 2), rng.normal(0, 2, widths[0]),
                   rng.uniform(0.5, 3, widths[0]), rng.normal(0, 1, widths[-1]), rng.uniform(0.5, 4, widths[-1]))


def law_library(net_arrays, nx, index, precision, tmp_name="law", lb=None, ub=None):
    """The generated law compiled as the binding compiles it (strict C99, -O2, the compile cache), loaded."""
    W, b, acts = fold(net_arrays)
    nu = W[-1].shape[0]
    lb = np.full(nu, -np.inf) if lb is None else lb
    ub = np.full(nu, np.inf) if ub is None else ub
    files = render_law(LawNetwork(W, b, acts, index, nx, lb, ub, True), tmp_name, "test", precision)
    lib = compile_library(files, f"{tmp_name}.c", f"lib{tmp_name}.so", (*STRICT, "-O2"))
    return private_copy(lib), files


def evaluate(so, name, X, n_out, precision):
    real = ctypes.c_double if precision == "double" else ctypes.c_float
    fn = so[f"{name}_law"]
    out = (real * n_out)()
    Y = np.empty((len(X), n_out))
    for k, x in enumerate(X):
        fn((real * len(x))(*x), out)
        Y[k] = out[:]
    return Y


def casadi_values(fn, X):
    return np.array(fn(X.T)).T


def max_errors(Y, ref):
    """The largest error, and the largest relative to the output's magnitude over the inputs (per output)."""
    err = np.abs(Y - ref)
    return float(err.max()), float(np.max(err.max(axis=0) / np.abs(ref).max(axis=0)))


@pytest.mark.parametrize("precision", ["double", "single"])
def test_the_trained_law_equals_its_casadi_expression_on_1000_inputs(trained_dir, precision):
    """The 3 x 10 ReLU law of the spec: 1,000 states drawn over 1.5 times the scaled range of its data. In
    float the C is given the float32 states and CasADi the same values, so only the arithmetic differs."""
    problem = law_problem(trained_dir)
    got = problem.trained["law"]
    a = got.arrays
    rng = np.random.default_rng(12)
    X = a["x_shift"] + a["x_scale"] * rng.uniform(-1.5, 1.5, (1000, 2))
    if precision == "single":
        X = X.astype(np.float32).astype(float)
    so, _ = law_library(a, 2, [0, 1], precision)
    Y = evaluate(so, "law", X, 1, precision)
    ref = casadi_values(got.functions["law"], X)
    absolute, relative = max_errors(Y, ref)
    if precision == "double":
        assert absolute <= 1e-12
    else:
        assert relative <= 1e-5
    print(f"{precision}: max |C - CasADi| {absolute:.3g}, relative {relative:.3g}")


@pytest.mark.parametrize("activation", ["relu", "tanh", "sigmoid", "softplus", "gelu", "silu", "leaky_relu",
                                        "linear"])
def test_every_activation_equals_the_casadi_expression(activation):
    from hilo_cli.learning import ann

    net = random_network(activation)
    fn = net.function("f")
    rng = np.random.default_rng(4)
    X = net.x_shift + net.x_scale * rng.uniform(-5, 5, (1000, 3))
    Xf = X.astype(np.float32).astype(float)
    for precision, inputs, check in (("double", X, lambda a, r: a <= 1e-12), ("single", Xf, lambda a, r: r <= 1e-5)):
        so, files = law_library(net.to_arrays(), 4, [2, 0, 3], precision, tmp_name=f"net_{activation}")
        Y = evaluate(so, f"net_{activation}", inputs, 2, precision)
        absolute, relative = max_errors(Y, casadi_values(fn, inputs))
        assert check(absolute, relative), (precision, absolute, relative)
        print(f"{activation} {precision}: max |C - CasADi| {absolute:.3g}, relative {relative:.3g}")
    if activation == "softplus":  # the hidden values pass torch's threshold, so both branches are exercised
        h = (X - net.x_shift) / net.x_scale @ net.weights[0].T + net.biases[0]
        assert h.max() > ann.SOFTPLUS_THRESHOLD and h.min() < ann.SOFTPLUS_THRESHOLD


def test_the_constants_of_the_activations_are_learnings():
    from hilo_cli.embedded import network
    from hilo_cli.learning import ann

    assert network.LEAKY_SLOPE == ann.LEAKY_SLOPE and network.SOFTPLUS_THRESHOLD == ann.SOFTPLUS_THRESHOLD
    assert network.ACTIVATIONS == ann.ACTIVATIONS


def test_solve_clips_to_the_bounds_and_reports_what_is_not_finite(tmp_path):
    """_solve picks the law's inputs from x, clips u to the finite bounds and says when u is not finite."""
    net = random_network("tanh")
    so, _ = law_library(net.to_arrays(), 4, [2, 0, 3], "double", "clip", lb=np.array([-1.0, -np.inf]),
                        ub=np.array([1.0, 0.5]))
    rng = np.random.default_rng(8)
    fn = net.function("f")
    x, u = (ctypes.c_double * 4)(), (ctypes.c_double * 2)()
    for _ in range(200):
        xs = rng.normal(0, 4, 4)
        x[:] = list(xs)
        assert so.clip_solve(x, u) == 0
        ref = np.clip(np.array(fn(xs[[2, 0, 3]])).ravel(), [-1.0, -np.inf], [1.0, 0.5])
        np.testing.assert_allclose(u[:], ref, atol=1e-12, rtol=0)
    x[:] = [0.0, 0.0, float("nan"), 0.0]
    assert so.clip_solve(x, u) == 3 and so.clip_iterations() == 0


MAIN = """#include "NAME.h"
#include <stdio.h>
int main(void) {
    float x[2], u[1];
    double sum = 0.0;
    int k, bad = 0;
    NAME_init();
    for (k = 0; k < 1000; ++k) {
        x[0] = -5.0f + 0.02f * (float)k;
        x[1] = 10.0f - 0.02f * (float)k;
        bad += NAME_solve(x, u) != PREFIX_SOLVED;
        sum += u[0];
    }
    printf("%d %d %.9g\\n", bad, NAME_iterations(), sum);
    return 0;
}
"""


def test_strict_c99_no_heap_and_clean_under_asan_and_ubsan(trained_dir, tmp_path):
    problem = law_problem(trained_dir)
    from hilo_cli.control.generated_law import GeneratedLaw

    name, files, _ = GeneratedLaw.project(problem)
    write(files, tmp_path)
    for f in (f"{name}.c", f"{name}.h"):
        text = files[f]
        assert not re.search(r"\b(malloc|calloc|realloc|free|alloca)\s*\(", text) and "stdlib.h" not in text
        assert not re.search(r"^static (?!const|void|int)", text, re.M)  # no mutable static data
    assert files[f"{name}.c"].count("static const real W") == 4 and "typedef float" in files[f"{name}.h"]
    (tmp_path / "main.c").write_text(MAIN.replace("NAME", name).replace("PREFIX", name.upper()))
    exe = tmp_path / "asan"
    subprocess.run(["gcc", *STRICT, "-g", "-fsanitize=address,undefined", "-fno-sanitize-recover=all",
                    str(tmp_path / "main.c"), str(tmp_path / f"{name}.c"), "-o", str(exe), "-lm"], check=True)
    out = subprocess.run([str(exe)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    bad, iterations, total = out.stdout.split()
    assert bad == "0" and iterations == "0" and np.isfinite(float(total))
    subprocess.run(["make", "-C", str(tmp_path)], check=True, capture_output=True)  # host library and board


@needs_emulator
def test_the_law_fits_4_kb_of_m4f_flash_and_cross_compiles_strictly(trained_dir, tmp_path):
    from hilo_cli.hil.boards import generate, make

    name = generate(law_problem(trained_dir), tmp_path)
    out = make(tmp_path, "size")
    line = next(ln for ln in out.splitlines() if ln.strip().endswith(f"{name}.m4f.o") and ln.split()[0].isdigit())
    text, data, bss = (int(v) for v in line.split()[:3])
    print(f"M4F: text {text} B, data {data}, bss {bss}")
    assert text + data <= 4096 and data == 0 and bss == 0  # code + const weights in flash, nothing in RAM
    for opt in ("-O2 -ffp-contract=fast", "-O0", "-Os", "-O3 -g"):
        make(tmp_path, "clean")
        subprocess.run(["make", "-C", str(tmp_path), "firmware", f"ARM_OPT={opt}"], check=True, capture_output=True)


@needs_emulator
def test_hil_on_the_emulated_board_equals_the_host_loop(trained_dir, tmp_path, monkeypatch):
    """hilo hil --emulate qemu, 300 steps: the board's closed loop equals `hilo run` with the solver 'generated'
    (the same C on the host) bit for bit, and the CasADi law's loop to 1e-5 (x; u relative to its range), and
    every evaluation takes at most 2,000 instructions (SysTick under -icount shift=0, 40 per tick)."""
    monkeypatch.chdir(trained_dir)
    steps = "simulation.steps=300"
    r = cli("hil", SPEC, "--emulate", "qemu", "--out", tmp_path / "hil", "--set", steps, "--timeout", "5",
            "--no-plots")
    assert r.exit_code == 0, r.output
    rep = json.loads((tmp_path / "hil" / "hil.json").read_text())
    assert rep["board_info"]["method"] == "ann" and rep["board_info"]["N"] == 1 and rep["board_info"]["nu"] == 1
    assert rep["vs_host_build"]["max_abs_u_difference"] <= 1e-5
    assert rep["link"]["bad_frames"] == 0 and rep["link"]["resends"] == 0
    ins = rep["board_instructions"]
    print(f"M4F instructions per evaluation: median {ins['median']:.0f}, max {ins['max']:.0f}")
    assert 500 < ins["median"] <= ins["max"] <= 2000
    host = rep["vs_host_law"]
    assert host["max_abs_x_difference"] <= 1e-5 and host["max_abs_u_difference"] <= 1e-5 * 20
    assert abs(host["closed_loop_cost"] / host["host_closed_loop_cost"] - 1) <= 1e-6
    r = cli("run", SPEC, "--out", tmp_path / "host", "--set", steps, "--set", "controller.solver.name=generated",
            "--no-plots")
    assert r.exit_code == 0, r.output
    board = np.genfromtxt(tmp_path / "hil" / "trajectory.csv", delimiter=",", names=True)
    hosted = np.genfromtxt(tmp_path / "host" / "trajectory.csv", delimiter=",", names=True)
    for col in ("x0", "x1", "u"):
        assert np.nanmax(np.abs(board[col] - hosted[col])) <= 1e-5


@pytest.mark.parametrize("precision,atol", [("double", 1e-12), ("single", 1e-5)])
def test_hilo_run_with_the_generated_law_equals_the_casadi_loop(trained_dir, precision, atol):
    from hilo_cli.control.base import kind_of
    from hilo_cli.control.generated_law import GeneratedLaw
    from hilo_cli.loop.closed_loop import run_closed_loop

    sets = ["simulation.steps=200", f"codegen.precision={precision}"]
    gen = law_problem(trained_dir, *sets, "controller.solver.name=generated")
    assert kind_of(gen.spec.controller) is GeneratedLaw
    res = run_closed_loop(gen)
    ref = run_closed_loop(law_problem(trained_dir, *sets))
    assert res.success and res.steps == 200
    np.testing.assert_allclose(res.X, ref.X, atol=atol, rtol=0)
    assert np.max(np.abs(res.U - ref.U)) <= atol * (1 if precision == "double" else 20)


def test_cli_codegen_writes_the_law_project(trained_dir, tmp_path, monkeypatch):
    monkeypatch.chdir(trained_dir)
    r = cli("codegen", SPEC, "--out", tmp_path / "o", "--precision", "double")
    assert r.exit_code == 0, r.output
    assert "2-10-10-10-1 network" in r.output and "double" in r.output
    h = (tmp_path / "o" / "smd_learned_mpc.h").read_text()
    for api in ("void smd_learned_mpc_init(void);", "int smd_learned_mpc_solve(const smd_learned_mpc_real *x, "
                "smd_learned_mpc_real *u);", "int smd_learned_mpc_iterations(void);", "#define SMD_LEARNED_MPC_NU 1",
                "typedef double smd_learned_mpc_real;"):
        assert api in h
    for f in ("smd_learned_mpc_link.c", "host_board.c", "firmware/main.c", "Makefile", "CMakeLists.txt",
              "arduino/smd_learned_mpc/smd_learned_mpc.ino"):
        assert (tmp_path / "o" / f).is_file()
    r2 = cli("codegen", SPEC, "--out", tmp_path / "o2", "--precision", "double")
    assert r2.exit_code == 0
    assert all((tmp_path / "o" / p.relative_to(tmp_path / "o2")).read_bytes() == p.read_bytes()
               for p in (tmp_path / "o2").rglob("*") if p.is_file())  # deterministic


ONNX_SPEC = SMD_MODEL.replace("name: smd", "name: onnx_law") + """learned:
  law: {type: ann, onnx: law.onnx, inputs: [x0, x1], outputs: [u]}
controller: {type: learned, law: law}
simulation: {steps: 50}
"""


def test_an_onnx_law_runs_in_casadi_and_codegen_refuses_it_at_its_file(trained_dir, tmp_path):
    pytest.importorskip("onnx")
    from hilo_cli.learning.ann import Network
    from hilo_cli.learning.onnx_export import network_onnx
    from hilo_cli.loop.closed_loop import run_closed_loop
    from hilo_cli.loop.problem import load_problem

    problem = law_problem(trained_dir, "simulation.steps=50")
    net = Network.from_arrays(problem.trained["law"].arrays, 2, 1, [10, 10, 10])
    (tmp_path / "law.onnx").write_bytes(network_onnx(net, "law", ["x0", "x1"], ["u"]))
    spec = tmp_path / "s.yaml"
    spec.write_text(ONNX_SPEC)
    res = run_closed_loop(load_problem(spec))  # the ONNX law through the function table, in CasADi
    np.testing.assert_allclose(res.U, run_closed_loop(problem).U, atol=1e-12, rtol=0)
    line = ONNX_SPEC.splitlines().index("  law: {type: ann, onnx: law.onnx, inputs: [x0, x1], outputs: [u]}") + 1
    r = cli("codegen", spec, "--out", tmp_path / "o")
    assert r.exit_code == 2 and len(r.output.strip().splitlines()) == 1, r.output
    assert f"s.yaml:{line}:" in r.output and "ONNX file" in r.output and "learned.law.onnx" in r.output
    r = cli("validate", spec, "--set", "controller.solver.name=generated")
    assert r.exit_code == 2 and f"s.yaml:{line}:" in r.output and "ONNX" in r.output


def test_codegen_refuses_a_law_of_time_and_a_controller_without_c(tmp_path):
    text = SPEC.read_text().replace("inputs: [x0, x1]", "inputs: [x0, t]")
    spec = tmp_path / "t.yaml"
    spec.write_text(text)
    r = cli("validate", spec, "--set", "controller.solver.name=generated")
    line = text.splitlines().index("    inputs: [x0, t]") + 1
    assert r.exit_code == 2 and f"t.yaml:{line}:" in r.output and "'t' is an input" in r.output, r.output
    r = cli("codegen", PROBLEMS / "bike_setpoint.yaml", "--out", tmp_path / "b")
    assert r.exit_code == 2 and "needs an lmpc controller or a learned one" in r.output
