"""The generated dual active-set solver (method b) against an exact QP solution computed independently
(qpOASES through CasADi) over random feasible states: the accuracy targets of the embedded issue, the status
codes, the iteration bound, warm starts, and the ctypes binding in a `hilo run` closed loop."""

import shutil
import subprocess

import numpy as np
import pytest

from hilo_cli.control.condensing import condense_controller
from hilo_cli.embedded.binding import load_generated
from hilo_cli.embedded.codegen import Settings, das_data, render
from hilo_cli.loop.problem import load_problem

from helpers import PROBLEMS, ExactQP, lateral_reference_loop, problem_from_text

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")


def violation(qp, U, x0):
    lb, ub = qp.bounds(x0)
    EU = qp.E @ U
    return max(0.0, np.max(EU - ub), np.max(lb - EU), np.max(U - qp.u_ub), np.max(qp.u_lb - U))


def feasible_states(qp, n, seed=3):
    rng = np.random.default_rng(seed)
    exact = ExactQP(qp)
    out = []
    while len(out) < n:
        x0 = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.1, 0.1), rng.uniform(-1.5, 1.5)])
        Us, ok = exact(x0)
        if ok:
            out.append((x0, Us))
    return out


@pytest.mark.parametrize("precision", ["double", "single"])
def test_meets_the_accuracy_targets_on_random_feasible_states(qp, precision):
    solver = load_generated(qp, "das", Settings(precision=precision))
    worst_v = worst_gap = 0.0
    for x0, Us in feasible_states(qp, 150):
        solver.init()  # a cold start each time: the hardest case
        U, status, iters = solver.solve(x0)
        assert status == 0 and 1 <= iters <= 80
        worst_v = max(worst_v, violation(qp, U, x0))
        J, Js = qp.cost(U, x0), qp.cost(Us, x0)
        worst_gap = max(worst_gap, abs(J - Js) / abs(Js))
    assert worst_v <= 1e-4 and worst_gap <= 1e-4
    if precision == "double":  # the primal tolerance, 1e-6 in double, is what bounds the violation
        assert worst_v <= 1e-6 and worst_gap <= 1e-6


def test_dual_data_is_the_same_qp(qp):
    """The slacks s = C U + C H^-1 F x minus K x are (U, E U - L x), whose bounds are LO0 = (u_lb, lb0), HI0
    likewise: exactly the condensed QP's constraints lb0 + L x <= E U <= ub0 + L x; and G = C H^-1 C' is the Gram
    matrix of the least-distance rows M = C S^-1 for H = S'S."""
    d = das_data(qp)
    nv = qp.H.shape[0]
    C = np.vstack([np.eye(nv), qp.E])
    x0 = np.array([0.2, -0.03, 0.4])
    U = np.random.default_rng(0).normal(size=nv) * 0.05
    s = C @ (U + np.linalg.solve(qp.H, qp.gradient(x0)))
    np.testing.assert_allclose(s - d["K"] @ x0, np.concatenate([U, qp.E @ U - qp.L @ x0]), atol=1e-10)
    np.testing.assert_array_equal(d["LO0"], np.concatenate([qp.u_lb, qp.lb0]))
    np.testing.assert_array_equal(d["HI0"], np.concatenate([qp.u_ub, qp.ub0]))
    S = np.linalg.cholesky(qp.H).T  # H = S'S
    M = C @ np.linalg.inv(S)
    np.testing.assert_allclose(d["G"], M @ M.T, atol=1e-12 * np.abs(d["G"]).max())
    v = S @ U + np.linalg.solve(S.T, qp.gradient(x0))  # the least-distance variable: s = M v
    np.testing.assert_allclose(M @ v, s, atol=1e-10)


def test_warm_start_gives_the_same_solution_in_fewer_iterations(qp):
    warm = load_generated(qp, "warm", Settings(precision="double"))
    cold = load_generated(qp, "cold", Settings(precision="double", warm_start=False))
    warm.init()
    cold.init()
    x = np.array([0.3, 0.0, 0.0])
    A = qp.Phi[3:6]  # x_1 = A x_0 + B u_0
    B = qp.Gamma[3:6, :1]
    it_w, it_c = [], []
    for _ in range(60):
        Uw, sw, iw = warm.solve(x)
        Uc, sc, ic = cold.solve(x)
        assert sw == sc == 0
        np.testing.assert_allclose(Uw, Uc, atol=1e-9)
        it_w.append(iw)
        it_c.append(ic)
        x = A @ x + B @ Uw[:1]
    assert np.median(it_w) <= 2 < np.median(it_c)


def test_iteration_bound_and_infeasible_status(qp):
    short = load_generated(qp, "short", Settings(precision="double", max_iter=3))
    short.init()
    U, status, iters = short.solve(np.array([0.3, 0.0, 0.0]))
    assert status == 1 and iters == 3 and np.all(np.abs(U) <= 0.1)
    full = load_generated(qp, "full", Settings(precision="double"))
    full.init()
    # heading 0.09 turning at 2 rad/s: psi leaves the bound before any steering can stop it
    U, status, iters = full.solve(np.array([0.0, 0.09, 2.0]))
    assert ExactQP(qp)(np.array([0.0, 0.09, 2.0]))[1] is False
    assert status == 2 and np.all(np.abs(U) <= 0.1)


def test_equations_and_matrices_give_the_same_c_data():
    a = render(condense_controller(load_problem(PROBLEMS / "lateral_car_hil.yaml")), "car", "spec")
    b = render(condense_controller(load_problem(PROBLEMS / "lateral_car_hil_matrices.yaml")), "car", "spec")
    assert a == b


def test_strict_build_and_sanitizers(qp, tmp_path):
    """A 100-step closed loop (warm starts) and an infeasible state under ASan and UBSan, strict C99: every
    printed input is the exact QP's (qpOASES) for the printed state, every state follows from the last, and
    the statuses are right."""
    from hilo_cli.embedded.codegen import write

    write(render(qp, "lat", "spec", "double"), tmp_path)
    A, B = qp.Phi[3:6].tolist(), qp.Gamma[3:6, :1].tolist()  # x_1 = A x_0 + B u_0: the sampled model itself
    step = "\n".join(f"        y[{i}] = {A[i][0]!r} * x[0] + {A[i][1]!r} * x[1] + {A[i][2]!r} * x[2]"
                     f" + {B[i][0]!r} * u[0];" for i in range(3))
    (tmp_path / "main.c").write_text("""#include "lat.h"
#include <stdio.h>
int main(void) {
    double x[3] = {0.3, 0.0, 0.0}, y[3], u[20];
    int k;
    lat_init();
    for (k = 0; k < 100; ++k) {
        int status = lat_solve(x, u);
        printf("%d %.17g %.17g %.17g %.17g\\n", status, x[0], x[1], x[2], u[0]);
""" + step + """
        x[0] = y[0]; x[1] = y[1]; x[2] = y[2];
    }
    x[0] = 0.0; x[1] = 0.09; x[2] = 2.0;  /* infeasible */
    printf("%d\\n", lat_solve(x, u));
    return 0;
}
""")
    exe = tmp_path / "san"
    subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-g", "-O1",
                    "-fsanitize=address,undefined", "-fno-sanitize-recover=all", str(tmp_path / "main.c"),
                    str(tmp_path / "lat.c"), "-o", str(exe)], check=True)
    out = subprocess.run([str(exe)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    rows = [list(map(float, line.split())) for line in out.stdout.strip().splitlines()]
    assert rows[-1] == [2.0]  # the infeasible state: status 2
    loop = np.array(rows[:-1])
    assert loop.shape == (100, 5) and np.all(loop[:, 0] == 0)
    exact = ExactQP(qp)
    for k, (_, *x, u0) in enumerate(loop):
        Us, ok = exact(np.array(x))
        assert ok and abs(u0 - Us[0]) <= 1e-6, (k, u0, Us[0])
        if k + 1 < len(loop):
            np.testing.assert_allclose(loop[k + 1, 1:4], np.array(A) @ np.array(x) + np.array(B)[:, 0] * u0, atol=1e-15)


def test_generated_solver_in_hilo_run_matches_the_exact_closed_loop():
    from hilo_cli.loop.closed_loop import run_closed_loop
    from hilo_cli.loop.metrics import closed_loop_cost

    p = load_problem(PROBLEMS / "lateral_car_hil.yaml", ["controller.solver.name=generated"])
    gen = run_closed_loop(p)
    X, U, cost = lateral_reference_loop()  # computed without hilo
    assert gen.success and gen.steps == 200
    np.testing.assert_allclose(gen.U, U, atol=2e-5)  # float32 code against the double QP
    assert closed_loop_cost(p, gen) == pytest.approx(cost, rel=1e-5)
    assert np.max(np.abs(gen.X[:, 1])) <= 0.1 + 1e-5


def test_generated_solver_is_refused_for_other_controllers():
    from hilo_cli.errors import SpecError

    text = (PROBLEMS / "bike_setpoint.yaml").read_text()
    with pytest.raises(SpecError, match="generated"):
        problem_from_text(text.replace("type: nmpc", "type: nmpc\n  solver: {name: generated}"))


@pytest.mark.parametrize("precision,atol", [("double", 1e-6), ("single", 1e-4)])
def test_generated_solver_on_another_problem(precision, atol):
    """lmpc_double_integrator (N 30, speed and input bounds both active on the way, R = 0.01: a badly scaled
    Hessian): the generated closed loop equals the exact one."""
    from hilo_cli.loop.closed_loop import run_closed_loop

    spec = PROBLEMS / "lmpc_double_integrator.yaml"
    gen = run_closed_loop(load_problem(spec, ["controller.solver.name=generated", f"codegen.precision={precision}"]))
    ref = run_closed_loop(load_problem(spec))
    assert gen.success and gen.steps == ref.steps == 120
    np.testing.assert_allclose(gen.U, ref.U, atol=atol)
    assert np.max(np.abs(gen.X[:, 1])) <= 0.6 + 10 * atol


@pytest.mark.parametrize("method", ["dual_active_set", "fgm"])
def test_warning_free_at_every_optimization_level(qp, tmp_path, method):
    """-Werror with -O0..-O3, -Os, -Og and -g: GCC's flow warnings (maybe-uninitialized) differ by level."""
    from hilo_cli.embedded.c_project import render_project
    from hilo_cli.embedded.codegen import write

    write(render_project(qp, "lat", "spec", Settings(method=method)), tmp_path)
    for opt in ("-O0", "-O1", "-O2", "-O3", "-Os", "-Og", "-O2 -g", "-O3 -g"):
        for src in ("lat.c", "lat_link.c"):
            subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", *opt.split(), "-c",
                            str(tmp_path / src), "-o", str(tmp_path / "x.o")], check=True)


def test_constants_round_trip_and_are_const(qp):
    import re

    c = render(qp, "lat", "spec", "double")["lat.c"]
    body = re.search(r"static const real GRAM\[\d+\] = \{ (.*?) \};", c).group(1)
    G = das_data(qp)["G"]
    np.testing.assert_array_equal(np.array([float(v) for v in body.split(", ")]),
                                  np.concatenate([G[i, :i + 1] for i in range(G.shape[0])]))
    single = render(qp, "lat", "spec", "single")["lat.c"]
    body = re.search(r"static const real GRAM\[\d+\] = \{ (.*?) \};", single).group(1)
    values = np.array([float(v.rstrip("f")) for v in body.split(", ")], dtype=np.float32)
    np.testing.assert_array_equal(values, np.concatenate([G[i, :i + 1] for i in range(G.shape[0])]).astype(np.float32))
    for text in (c, single):  # every array at file scope that is not state is const
        for decl in re.findall(r"^static (?!const)[^(]*\[", text, flags=re.M):
            assert any(k in decl for k in ("act[", "side[", "gw[", "Lf[", "Df[", "in_w[")), decl
