"""Input-rate costs and bounds of linear MPC (controller.rate_cost, controller.rate_bounds, model.u0).

The reference is the exact QP of the augmented system, built here on its own: state (x_k, u_{k-1}), input the
increment d_k = u_k - u_{k-1}, so the rate cost is a plain input weight, the rate bounds are input bounds and the
input bounds are state bounds on u_{k-1}. It is solved by SLSQP and then made exact by the KKT system of the
active set SLSQP found, whose multipliers and feasibility are checked. The condensed QP, the generated C solver
(host build) and `hilo codegen`'s sources compiled here are held against the sparse LMPC."""

import ctypes
import shutil
import subprocess

import numpy as np
import pytest
import scipy.linalg as sl
from scipy.optimize import lsq_linear, nnls
from typer.testing import CliRunner

from hilo_cli.cli.app import app
from hilo_cli.control.condensing import condense_controller
from hilo_cli.control.lmpc import LinearMPC
from hilo_cli.embedded.codegen import Settings, render, write
from hilo_cli.loop.closed_loop import run_closed_loop

from helpers import ExactQP, fgm_reference, matrix_text, problem_from_text

HERE = __import__("pathlib").Path(__file__).parent / "bad_specs_rate"
STRICT = ["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"]
needs_gcc = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")

# the LQ test system of tests/helpers.py with bounds on both inputs
A = np.array([[1.0, 0.1, 0.0], [0.0, 1.0, 0.1], [0.05, -0.1, 0.95]])
B = np.array([[0.0, 0.01], [0.1, 0.0], [0.02, 0.1]])
Q = np.diag([2.0, 1.0, 0.5])
R = np.array([[0.3, 0.05], [0.05, 0.2]])
S_FULL = np.array([[1.5, 0.3], [0.3, 0.4]])
U_LB, U_UB = np.array([-1.0, -0.6]), np.array([1.0, 0.6])
U0 = np.array([0.5, -0.2])
X0 = np.array([1.0, -0.3, 0.5])
N = 10


def spec(rate: str, solver: str = "", steps: int = 25, extra: str = "") -> str:
    return f"""hilo: 1
name: rates
model:
  time: discrete
  dt: 0.1
  states: {{x1: {{}}, x2: {{}}, x3: {{}}}}
  inputs: {{u1: {{min: -1, max: 1}}, u2: {{min: -0.6, max: 0.6}}}}
  linear:
    A: {matrix_text(A)}
    B: {matrix_text(B)}
  x0: {{x1: 1, x2: -0.3, x3: 0.5}}
  u0: {{u1: 0.5, u2: -0.2}}
controller:
  type: lmpc
  horizon: {N}
  Q: [2, 1, 0.5]
  R: {matrix_text(R)}
{solver}{rate}simulation: {{steps: {steps}}}
{extra}"""


RATE_COST = f"""  rate_cost:
    - {{vars: [u1, u2], weight: {matrix_text(S_FULL)}}}
"""
RATE_BOTH = """  rate_cost:
    - {var: u1, weight: 1.5}
    - {var: u2, weight: 0.4}
  rate_bounds:
    - {var: u1, max: 0.25}
    - {var: u2, max: 0.15}
"""
S_DIAG = np.diag([1.5, 0.4])
D_MAX = np.array([0.25, 0.15])


def augmented_qp(Ad, Bd, Qd, Rd, Sd, Pd, n, x0, v0, lb, ub, dmax, soft=None):
    """The augmented MPC as z = (xi_0, d_0, xi_1, d_1, ..., xi_n[, slacks]), xi = (x, v), v_k = u_{k-1}:
    xi+ = [[A, B], [0, I]] xi + [[B], [I]] d; cost x'Qx + (v + d)'R(v + d) + d'S d, x_n'P x_n; v_1..v_n in the
    input box, |d_k| <= dmax (+ s_k, s_k >= 0 with cost w2 s^2 + w1 s when soft = (w2, w1))."""
    nx, nu = Bd.shape
    na = nx + nu
    Aa = np.block([[Ad, Bd], [np.zeros((nu, nx)), np.eye(nu)]])
    Ba = np.vstack([Bd, np.eye(nu)])
    stage = na + nu
    nz0 = n * stage + na
    ns = n * nu if soft is not None else 0
    nz = nz0 + ns
    H = np.zeros((nz, nz))
    Cv = np.hstack([np.zeros((nu, nx)), np.eye(nu), np.eye(nu)])  # u_k = v_k + d_k from (x, v, d)
    Wst = sl.block_diag(Qd, np.zeros((nu, nu)), Sd) + Cv.T @ Rd @ Cv
    for k in range(n):
        H[k * stage:(k + 1) * stage, k * stage:(k + 1) * stage] = 2 * Wst
    H[n * stage:n * stage + nx, n * stage:n * stage + nx] = 2 * Pd
    g = np.zeros(nz)
    if soft is not None:
        H[nz0:, nz0:] = 2 * soft[0] * np.eye(ns)
        g[nz0:] = soft[1]
    Aeq, beq = [], []
    first = np.zeros((na, nz))
    first[:, :na] = np.eye(na)
    Aeq.append(first)
    beq.append(np.concatenate([x0, v0]))
    for k in range(n):
        row = np.zeros((na, nz))
        row[:, (k + 1) * stage:(k + 1) * stage + na] = np.eye(na)
        row[:, k * stage:k * stage + na] = -Aa
        row[:, k * stage + na:k * stage + stage] = -Ba
        Aeq.append(row)
        beq.append(np.zeros(na))
    Ain, bin_ = [], []
    for k in range(n):
        for i in range(nu):
            for sign in (1.0, -1.0):
                r = np.zeros(nz)  # v_{k+1} within the input box
                r[(k + 1) * stage + nx + i] = sign
                Ain.append(r)
                bin_.append(ub[i] if sign > 0 else -lb[i])
                if np.isfinite(dmax[i]):  # |d_k| <= dmax (+ s)
                    r = np.zeros(nz)
                    r[k * stage + na + i] = sign
                    if soft is not None:
                        r[nz0 + k * nu + i] = -1.0
                    Ain.append(r)
                    bin_.append(dmax[i])
        if soft is not None:
            for i in range(nu):
                r = np.zeros(nz)
                r[nz0 + k * nu + i] = -1.0
                Ain.append(r)
                bin_.append(0.0)
    d_cols = [k * stage + na + i for k in range(n) for i in range(nu)]
    return H, g, np.vstack(Aeq), np.concatenate(beq), np.array(Ain), np.array(bin_), d_cols


def exact_qp(H, g, Aeq, beq, Ain, bin_):
    """The equalities eliminated (null space), the strictly convex rest as a least-distance problem solved by
    NNLS (Lawson and Hanson: finite, exact up to rounding), then the KKT conditions of its active set checked."""
    zp = np.linalg.lstsq(Aeq, beq, rcond=None)[0]
    Z = sl.null_space(Aeq)
    Ht, gt = Z.T @ H @ Z, Z.T @ (H @ zp + g)
    Gt, ht = Ain @ Z, bin_ - Ain @ zp
    Lc = np.linalg.cholesky(Ht)  # Ht = Lc Lc'; y = Lc' t + Lc^-1 gt turns the cost into |y|^2 / 2
    Li = np.linalg.inv(Lc)
    Gy, hy = Gt @ Li.T, ht + Gt @ np.linalg.solve(Ht, gt)  # Gy y <= hy
    E = np.vstack([-Gy.T, -hy[None, :]])  # the LDP min |y| s.t. -Gy y >= -hy by NNLS
    f = np.zeros(E.shape[0])
    f[-1] = 1.0
    u, _ = nnls(E, f, maxiter=50 * E.shape[1])
    r = E @ u - f
    assert abs(r[-1]) > 1e-12, "infeasible"
    y = -r[:-1] / r[-1]
    t = Li.T @ (y - Li @ gt)
    z = zp + Z @ t
    act = np.flatnonzero(bin_ - Ain @ z < 1e-9)
    C = np.vstack([Aeq, Ain[act]])
    # multipliers: free for the equalities, >= 0 for the active rows (several may exist where rows depend)
    lo = np.concatenate([np.full(Aeq.shape[0], -np.inf), np.zeros(len(act))])
    mult = lsq_linear(C.T, -(H @ z + g), bounds=(lo, np.inf), method="bvls", tol=1e-14).x
    assert np.all(Ain @ z <= bin_ + 1e-9) and np.allclose(Aeq @ z, beq, atol=1e-10)
    assert np.allclose(H @ z + g + C.T @ mult, 0, atol=1e-8)
    return z


def reference_loop(Sd, dmax, steps, soft=None):
    """The closed loop of the augmented MPC on the exact model, from x0 and u_{-1} = model.u0."""
    P = sl.solve_discrete_are(A, B, Q, R)
    x, v, U, first = X0.copy(), U0.copy(), [], None
    for _ in range(steps):
        H, g, Aeq, beq, Ain, bin_, d_cols = augmented_qp(A, B, Q, R, Sd, P, N, x, v, U_LB, U_UB, dmax, soft)
        z = exact_qp(H, g, Aeq, beq, Ain, bin_)
        d = z[d_cols].reshape(N, 2)
        if first is None:
            first = v + np.cumsum(d, axis=0)  # the predicted inputs u_0..u_{N-1}
        u = v + d[0]
        U.append(u)
        x, v = A @ x + B @ u, u
    return np.array(U), first


@pytest.fixture(scope="module")
def reference_cost_only():
    return reference_loop(S_FULL, np.full(2, np.inf), 25)


@pytest.fixture(scope="module")
def reference_both():
    return reference_loop(S_DIAG, D_MAX, 25)


def test_rate_cost_equals_the_augmented_qp(reference_cost_only):
    U_ref, first = reference_cost_only
    p = problem_from_text(spec(RATE_COST))
    ctrl = LinearMPC.from_problem(p)
    u, info = ctrl.solve(p.model.x0)
    assert info.success
    np.testing.assert_allclose(ctrl.predicted_inputs(), first, atol=1e-6)
    res = run_closed_loop(p)
    assert res.success
    np.testing.assert_allclose(res.U, U_ref, atol=1e-6)
    at_box = np.isclose(res.U, U_LB) | np.isclose(res.U, U_UB)
    assert 5 <= at_box[:, 1].sum() <= 20  # u2's bound binds in some steps, not in all
    # without the rate cost the inputs jump further (the term is in effect)
    plain = run_closed_loop(problem_from_text(spec("")))
    def jumps(U):
        return np.abs(np.diff(np.vstack([U0, U]), axis=0)).max()

    assert jumps(plain.U) > 1.5 * jumps(res.U)


def test_rate_cost_and_hard_rate_bounds_equal_the_augmented_qp(reference_both):
    U_ref, _ = reference_both
    for solver in ("daqp", "qpoases", "osqp"):
        opts = "  solver: {name: osqp, options: {osqp.eps_abs: 1e-10, osqp.eps_rel: 1e-10, osqp.polish: true}}\n" \
            if solver == "osqp" else f"  solver: {{name: {solver}}}\n"
        res = run_closed_loop(problem_from_text(spec(RATE_BOTH, opts)))
        assert res.success, solver
        np.testing.assert_allclose(res.U, U_ref, atol=1e-6, err_msg=solver)
    dU = np.abs(np.diff(np.vstack([U0, res.U]), axis=0))
    assert np.all(dU <= D_MAX + 1e-7)
    assert np.isclose(dU, D_MAX).any(axis=0).all()  # both rate bounds bind on the way
    assert 5 <= np.isclose(np.abs(res.U[:, 1]), 0.6).sum() <= 20  # and the box of u2 in some steps


def test_soft_rate_bounds_equal_the_augmented_qp_with_slacks():
    soft = """  rate_bounds:
    - {var: u1, max: 0.1, soft: {weight: 5, linear_weight: 0.2}}
    - {var: u2, max: 0.05, soft: {weight: 5, linear_weight: 0.2}}
"""
    res = run_closed_loop(problem_from_text(spec(soft, steps=12)))
    U_ref, _ = reference_loop(np.zeros((2, 2)), np.array([0.1, 0.05]), 12, soft=(5.0, 0.2))
    assert res.success
    np.testing.assert_allclose(res.U, U_ref, atol=1e-6)
    dU = np.abs(np.diff(np.vstack([U0, res.U]), axis=0))
    assert dU.max() > 0.11 and res.extra["max_slack"].max() > 0.01  # the slacks are used


def test_move_suppression_alone_equals_the_augmented_qp():
    """R: 0 with a rate cost on every input (DMC's move suppression, do-mpc's rterm without an input cost): the
    QP stays strictly convex in the inputs, and the sparse, condensed and generated routes give the augmented
    system's exact QP with R = 0 and the terminal weight P given."""
    def text(solver: str) -> str:
        return spec(RATE_COST, solver, steps=15).replace(f"  R: {matrix_text(R)}\n", "  R: 0\n  P: [2, 1, 0.5]\n")

    P = np.diag([2.0, 1.0, 0.5])
    x, v, U_ref = X0.copy(), U0.copy(), []
    for _ in range(15):
        H, g, Aeq, beq, Ain, bin_, d_cols = augmented_qp(A, B, Q, np.zeros((2, 2)), S_FULL, P, N, x, v, U_LB, U_UB,
                                                         np.full(2, np.inf))
        u = v + exact_qp(H, g, Aeq, beq, Ain, bin_)[d_cols[:2]]
        U_ref.append(u)
        x, v = A @ x + B @ u, u
    # auto (the condensed QP here), the sparse QP by DAQP, the generated C solver (host build, double)
    for solver, atol in (("", 1e-6), ("  solver: {name: daqp}\n", 1e-6), ("  solver: {name: generated}\n", 1e-5)):
        p = problem_from_text(text(solver))
        res = run_closed_loop(p)
        assert res.success, solver
        np.testing.assert_allclose(res.U, np.array(U_ref), atol=atol, err_msg=solver)
        assert solver or "condensed" in res.infos[0].mode
    assert np.isclose(np.abs(res.U[:, 1]), 0.6).any()  # a bound is met on the way


def test_previous_input_in_deviations_and_reset():
    """u_ref != 0: the rate starts at model.u0 itself, not at u0 - u_ref; reset() starts there again."""
    text = spec(RATE_BOTH).replace("  Q: [2, 1, 0.5]", "  Q: [2, 1, 0.5]\n  u_ref: {u1: 0.3}\n  x_ref: {}")
    # the LQ system has no equilibrium at u_ref = (0.3, 0) and x = 0: a discrete set point with an affine term
    p = problem_from_text(text)
    ctrl = LinearMPC.from_problem(p)
    u_first, _ = ctrl.solve(p.model.x0)
    assert np.all(np.abs(u_first - U0) <= D_MAX + 1e-9)
    ctrl.solve(p.model.x0)
    ctrl.reset()
    np.testing.assert_allclose(ctrl.solve(p.model.x0)[0], u_first, atol=1e-12)


def test_condensed_qp_gives_the_sparse_closed_loop():
    p = problem_from_text(spec(RATE_BOTH))
    sparse = run_closed_loop(p)
    qp = condense_controller(p)
    assert qp.rate and qp.E.shape == (2 * N, 2 * N) and qp.rate_rows == 2
    exact = ExactQP(qp)
    x, prev, U = p.model.x0.copy(), qp.p0.copy(), []
    for _ in range(sparse.steps):
        lb, ub = qp.bounds(x, prev)
        sol = exact.solver(h=qp.H, g=qp.gradient(x, prev), a=qp.E, lbx=qp.u_lb, ubx=qp.u_ub, lba=lb, uba=ub)
        assert exact.solver.stats()["success"]
        u = np.array(sol["x"]).ravel()[:2]
        U.append(u)
        x, prev = A @ x + B @ u, u
    np.testing.assert_allclose(np.array(U), sparse.U, atol=1e-7)


@needs_gcc
@pytest.mark.parametrize("precision,atol", [("double", 1e-6), ("single", 1e-4)])
def test_generated_solver_gives_the_sparse_closed_loop(precision, atol):
    sparse = run_closed_loop(problem_from_text(spec(RATE_BOTH)))
    gen_p = problem_from_text(spec(RATE_BOTH, "  solver: {name: generated}\n", extra=f"codegen: {{precision: {precision}}}\n"))
    gen = run_closed_loop(gen_p)
    assert gen.success and gen.steps == sparse.steps
    np.testing.assert_allclose(gen.U, sparse.U, atol=atol)
    np.testing.assert_allclose(gen.X, sparse.X, atol=atol)
    # the closed-loop cost counts the rate term the same way for both
    from hilo_cli.control.base import stage_costs

    assert np.isclose(stage_costs(gen_p, gen).sum(), stage_costs(gen_p, sparse).sum(), rtol=1e-5)


@needs_gcc
def test_codegen_output_compiled_gives_the_sparse_closed_loop(tmp_path):
    """`hilo codegen`'s <name>.c compiled strictly (and under ASan/UBSan) on its own: its loop, with the solver
    keeping u_prev itself, is the sparse LMPC's."""
    path = tmp_path / "rates.yaml"
    path.write_text(spec(RATE_BOTH, extra="codegen: {precision: double}\n"))
    out = tmp_path / "gen"
    result = CliRunner().invoke(app, ["codegen", str(path), "--out", str(out)])
    assert result.exit_code == 0, result.output
    c_text = (out / "rates.c").read_text()
    assert "static real u_prev[NU];" in c_text and "malloc" not in c_text
    lib = tmp_path / "librates.so"
    subprocess.run(STRICT + ["-O2", "-fPIC", "-shared", str(out / "rates.c"), "-o", str(lib)], check=True)
    so = ctypes.CDLL(str(lib))
    sparse = run_closed_loop(problem_from_text(spec(RATE_BOTH)))
    so.rates_init()
    x, U = X0.copy(), []
    for _ in range(sparse.steps):
        xc, uc = (ctypes.c_double * 3)(*x), (ctypes.c_double * (2 * N))()
        assert so.rates_solve(xc, uc) == 0
        u = np.array(uc[:2])
        U.append(u)
        x = A @ x + B @ u
    np.testing.assert_allclose(np.array(U), sparse.U, atol=1e-6)
    # the host board and the firmware's sources build as well (the Makefile's host target)
    (tmp_path / "main.c").write_text("""#include "rates.h"
#include <stdio.h>
int main(void) {
    double x[3] = {1.0, -0.3, 0.5}, u[20];
    int k, bad = 0;
    rates_init();
    for (k = 0; k < 25; ++k) {
        bad += rates_solve(x, u) != 0;
        x[0] = x[0] + 0.1 * x[1] + 0.01 * u[1];
        x[1] = x[1] + 0.1 * x[2] + 0.1 * u[0];
        x[2] = 0.05 * x[0] - 0.1 * x[1] + 0.95 * x[2] + 0.02 * u[0] + 0.1 * u[1];
        printf("%.17g %.17g\\n", u[0], u[1]);
    }
    return bad;
}
""")
    exe = tmp_path / "asan"
    subprocess.run(STRICT + ["-g", "-fsanitize=address,undefined", "-fno-sanitize-recover=all", str(tmp_path / "main.c"),
                             str(out / "rates.c"), "-I", str(out), "-o", str(exe)], check=True)
    run = subprocess.run([str(exe)], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    assert len(run.stdout.split()) == 50


@needs_gcc
@pytest.mark.parametrize("precision,atol", [("double", 1e-12), ("single", 2e-5)])
def test_fgm_with_rates_computes_the_reference_iterate(tmp_path, precision, atol):
    """fgm's first (cold) solve from u_prev = model.u0 is the method's iterate on the QP at (x0, u0)."""
    qp = condense_controller(problem_from_text(spec(RATE_BOTH)))
    s = Settings(method="fgm", outer=3, inner=15, precision=precision)
    write(render(qp, "ratefgm", "spec", precision, s), tmp_path)
    lib = tmp_path / "libratefgm.so"
    subprocess.run(STRICT + ["-O2", "-fPIC", "-shared", str(tmp_path / "ratefgm.c"), "-o", str(lib)], check=True)
    so = ctypes.CDLL(str(lib))
    real = ctypes.c_double if precision == "double" else ctypes.c_float
    x0 = X0.copy()
    so.ratefgm_init()
    xc, uc = (real * 3)(*x0), (real * (2 * N))()
    so.ratefgm_solve(xc, uc)

    class AtPrevious:  # the QP at p = model.u0, as fgm_reference reads it
        H, E, u_lb, u_ub = qp.H, qp.E, qp.u_lb, qp.u_ub

        def gradient(self, x):
            return qp.gradient(x, qp.p0)

        def bounds(self, x):
            return qp.bounds(x, qp.p0)

    np.testing.assert_allclose(np.array(uc[:]), fgm_reference(AtPrevious(), x0, 3, 15), atol=atol, rtol=0)


def test_no_rate_terms_leave_the_generated_sources_as_they_were():
    """Without rate terms the solver has no u_prev and multiplies the state alone."""
    qp = condense_controller(problem_from_text(spec("")))
    assert not qp.rate
    for method in ("dual_active_set", "fgm"):
        c = render(qp, "plain", "spec", "double", Settings(method=method))["plain.c"]
        assert "u_prev" not in c and "NP" not in c


BAD = [
    ("rate_cost_on_state.yaml", "14:13", "controller.rate_cost[0].var: 'x2' is a state, not an input"),
    ("rate_cost_unknown_input.yaml", "14:19", "unknown input 'u22'", "did you mean 'u2'?"),
    ("rate_bound_unknown_input.yaml", "14:13", "controller.rate_bounds[0].var: unknown input 'uu1'",
     "did you mean 'u1'?"),
    ("rate_soft_generated.yaml", "15:33", "controller.rate_bounds[0].soft: the generated solver has no slack"),
    ("rate_hpipm.yaml", "13:18", "controller.solver.name: the QP solver hpipm takes stage-wise problems only"),
    ("rate_soft_zero_weight_daqp.yaml", "14:33", "controller.rate_bounds[0].soft: the QP solver daqp needs a "
                                                 "positive quadratic weight"),
    ("r_zero_without_rate.yaml", "13:6", "controller.R: R must be positive definite, or positive semidefinite with "
                                         "a rate_cost whose weight is positive definite over all inputs"),
    ("r_zero_dare.yaml", "13:6", "controller.P: P: dare needs R positive definite", "give the terminal weight P"),
]


@pytest.mark.parametrize("case", BAD, ids=[c[0] for c in BAD])
def test_bad_rate_specs(case):
    name, where, *messages = case
    path = HERE / name
    result = CliRunner().invoke(app, ["validate", str(path)])
    assert result.exit_code == 2, result.output
    first = result.output.strip().splitlines()[0]
    assert first.startswith(f"error: {path}:{where}: "), first
    for m in messages:
        assert m in result.output
    assert "Traceback" not in result.output


def test_codegen_refuses_a_soft_rate_bound(tmp_path):
    text = (HERE / "rate_soft_generated.yaml").read_text().replace("  solver: {name: generated}\n", "")
    path = tmp_path / "soft.yaml"
    path.write_text(text)
    assert CliRunner().invoke(app, ["validate", str(path)]).exit_code == 0  # the sparse QP has slacks
    result = CliRunner().invoke(app, ["codegen", str(path), "--out", str(tmp_path / "gen")])
    assert result.exit_code == 2 and "soft.yaml:14:33" in result.output and "no slack variables" in result.output
    assert not (tmp_path / "gen").exists()


@needs_gcc
@pytest.mark.parametrize("board", ["host", "qemu"])
def test_hil_board_keeps_its_previous_input(tmp_path, board):
    """Over the serial protocol (unchanged) the board's solver keeps u_prev itself: its loop is the host's exact
    sparse LMPC's, and the host build fed the same states in order gives the board's inputs."""
    if board == "qemu" and any(shutil.which(t) is None for t in ("arm-none-eabi-gcc", "qemu-system-arm")):
        pytest.skip("needs gcc-arm-none-eabi and qemu-system-arm")
    if shutil.which("make") is None:
        pytest.skip("needs make")
    import json

    path = tmp_path / "rates.yaml"
    path.write_text(spec(RATE_BOTH, steps=20))
    r = CliRunner().invoke(app, ["hil", str(path), "--emulate", board, "--out", str(tmp_path / "r"), "--no-plots",
                                 "--timeout", "5"])
    assert r.exit_code == 0, r.output
    rep = json.loads((tmp_path / "r" / "hil.json").read_text())
    assert rep["vs_host_build"]["max_abs_u_difference"] <= (1e-6 if board == "host" else 5e-5)
    assert rep["vs_exact_mpc"]["max_abs_u_difference"] <= 1e-4  # float32 on the line and in the solver
