"""The embedded path with more than one input (every shipped embedded problem has one): the LQ test system,
3 states and 2 coupled inputs, both input bounds and a state bound active (x3 in [-1.2, 1.2]). The condensed
formulation, the generated solver's closed loop against the exact linear MPC, and the same over the serial
protocol on the host board and on the emulated M4F."""

import json
import shutil

import numpy as np
import pytest
import scipy.linalg as sl
from typer.testing import CliRunner

from hilo_cli.cli.app import app
from hilo_cli.control.condensing import condense_controller
from hilo_cli.loop.closed_loop import run_closed_loop

from helpers import LQ_A, LQ_B, LQ_Q, LQ_R, ExactQP, fgm_reference, matrix_text, problem_from_text, sparse_solution

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None or shutil.which("make") is None, reason="needs gcc, make")
A, B, Q, R = (np.array(M) for M in (LQ_A, LQ_B, LQ_Q, LQ_R))
SPEC = f"""hilo: 1
name: two_inputs
model:
  time: discrete
  dt: 0.1
  states: {{x1: {{}}, x2: {{}}, x3: {{min: -1.2, max: 1.2}}}}
  inputs: {{u1: {{min: -1, max: 1}}, u2: {{min: -0.3, max: 0.2}}}}
  linear:
    A: {matrix_text(A)}
    B: {matrix_text(B)}
  x0: {{x1: 2, x2: -0.5, x3: 1}}
controller:
  type: lmpc
  horizon: 12
  Q: {matrix_text(Q)}
  R: {matrix_text(R)}
simulation: {{steps: 40}}
"""


def spec_file(tmp_path, extra=""):
    path = tmp_path / "two_inputs.yaml"
    path.write_text(SPEC + extra)
    return path


def test_condensed_qp_with_two_inputs_equals_the_sparse_formulation():
    qp = condense_controller(problem_from_text(SPEC))
    P = sl.solve_discrete_are(A, B, Q, R)
    exact = ExactQP(qp)
    active = 0
    for x0 in (np.array([2.0, -0.5, 1.0]), np.array([-1.0, 0.4, -1.0]), np.array([0.5, 0.5, 0.5])):
        Uc, ok = exact(x0)
        Us, _ = sparse_solution(A, B, Q, R, P, 12, x0, np.array([-1.0, -0.3]), np.array([1.0, 0.2]),
                                np.array([-np.inf, -np.inf, -1.2]), np.array([np.inf, np.inf, 1.2]))
        assert ok
        np.testing.assert_allclose(Uc, Us, atol=1e-7)  # u_0 = (u1, u2), then u_1, ...: the same order
        active += int(np.any(np.isclose(np.abs(Uc.reshape(-1, 2)), [1.0, 0.3])))
    assert active >= 2


@pytest.mark.parametrize("precision,atol", [("double", 1e-6), ("single", 1e-4)])
def test_generated_solver_with_two_inputs_gives_the_exact_closed_loop(precision, atol):
    exact = run_closed_loop(problem_from_text(SPEC))
    gen = run_closed_loop(problem_from_text(SPEC.replace("  R: ", "  solver: {name: generated}\n  R: ")
                                            + f"codegen:\n  precision: {precision}\n"))
    assert exact.success and gen.success and gen.steps == 40
    assert np.isclose(exact.U, [-1.0, -0.3]).any(axis=0).all()  # both inputs at a bound on the way
    assert np.isclose(np.abs(exact.X[1:, 2]).max(), 1.2)  # and the state bound later
    np.testing.assert_allclose(gen.U, exact.U, atol=atol)


@pytest.mark.parametrize("precision,atol", [("double", 1e-12), ("single", 2e-5)])
def test_fgm_with_two_inputs_computes_the_reference_iterate(precision, atol):
    """fgm converges too slowly here for a closed-loop comparison with the exact QP; its iterate after 3 x 20
    iterations is helpers.fgm_reference's (NumPy), inputs interleaved (u1, u2) per stage."""
    from hilo_cli.embedded.binding import load_generated
    from hilo_cli.embedded.codegen import Settings

    qp = condense_controller(problem_from_text(SPEC))
    solver = load_generated(qp, "two", Settings(method="fgm", precision=precision, outer=3, inner=20))
    for x0 in (np.array([2.0, -0.5, 1.0]), np.array([-1.0, 0.4, -1.0])):
        solver.init()
        U, _, iterations = solver.solve(x0)
        assert iterations == 60
        np.testing.assert_allclose(U, fgm_reference(qp, x0, 3, 20), atol=atol, rtol=0)


def test_hil_with_two_inputs_on_the_host_board(tmp_path):
    r = CliRunner().invoke(app, ["hil", str(spec_file(tmp_path)), "--emulate", "host", "--out", str(tmp_path / "r"),
                                 "--no-plots", "--timeout", "5"])
    assert r.exit_code == 0, r.output
    rep = json.loads((tmp_path / "r" / "hil.json").read_text())
    assert rep["board_info"]["nu"] == 2 and rep["board_info"]["nx"] == 3
    assert rep["vs_host_build"]["max_abs_u_difference"] <= 1e-6
    assert rep["vs_exact_mpc"]["max_abs_u_difference"] <= 1e-4  # float32 on the line and in the solver


@pytest.mark.skipif(any(shutil.which(t) is None for t in ("arm-none-eabi-gcc", "qemu-system-arm")),
                    reason="needs gcc-arm-none-eabi and qemu-system-arm (.ci/run installs them)")
def test_hil_with_two_inputs_on_the_emulated_m4f(tmp_path):
    r = CliRunner().invoke(app, ["hil", str(spec_file(tmp_path)), "--emulate", "qemu", "--out", str(tmp_path / "r"),
                                 "--no-plots", "--timeout", "5", "--set", "simulation.steps=20"])
    assert r.exit_code == 0, r.output
    rep = json.loads((tmp_path / "r" / "hil.json").read_text())
    assert rep["board_info"]["nu"] == 2
    assert rep["vs_host_build"]["max_abs_u_difference"] <= 5e-5  # float with the M4F's fused multiply-add
    assert rep["vs_exact_mpc"]["max_abs_u_difference"] <= 1e-4
