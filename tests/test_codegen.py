"""The generated C solver, method fgm (augmented Lagrangian + fast gradient): strict C99, no heap, clean under
ASan and UBSan, deterministic, exact constants, and the fast gradient method's a-priori bound holds."""

import ctypes
import re
import shutil
import subprocess

import numpy as np
import pytest

from hilo_cli.control.condensing import condense, condense_controller
from hilo_cli.embedded.codegen import Settings, render, write
from hilo_cli.loop.problem import load_problem

from helpers import PROBLEMS, ExactQP, fgm_reference

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")
STRICT = ["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"]


def lateral_qp():
    return condense_controller(load_problem(PROBLEMS / "lateral_car_hil.yaml"))


def fgm(outer=2, inner=10, **kw):
    return Settings(method="fgm", outer=outer, inner=inner, **kw)


def build(qp, tmp_path, precision="double", settings=None, name="lateral"):
    files = write(render(qp, name, "problems/lateral_car_hil.yaml", precision, settings or fgm()), tmp_path)
    lib = tmp_path / f"lib{name}_{precision}.so"
    subprocess.run(STRICT + ["-O2", "-fPIC", "-shared", str(tmp_path / f"{name}.c"), "-o", str(lib)], check=True)
    so = ctypes.CDLL(str(lib))
    real = ctypes.c_double if precision == "double" else ctypes.c_float

    def solve(x0):
        x, u = (real * len(x0))(*x0), (real * qp.H.shape[0])()
        so[f"{name}_solve"](x, u)
        return np.array(u[:])

    return files, so, solve


@pytest.mark.parametrize("precision", ["double", "single"])
def test_strict_c99_and_no_heap(tmp_path, precision):
    files, _, _ = build(lateral_qp(), tmp_path, precision)
    for f in files:
        text = f.read_text()
        assert not re.search(r"\b(malloc|calloc|realloc|free)\s*\(", text) and "stdlib.h" not in text
    assert "static const real H[NV * NV]" in files[1].read_text()  # constant data is const (flash)


def test_clean_under_asan_and_ubsan(tmp_path):
    """50 warm-started solves under ASan and UBSan: the fixed iteration bound, and the first (cold) solve is
    fgm_reference's iterate."""
    qp = lateral_qp()
    write(render(qp, "lateral", "spec", "double", fgm(3, 20)), tmp_path)
    (tmp_path / "main.c").write_text("""#include "lateral.h"
#include <stdio.h>
int main(void) {
    double x[3] = {0.3, 0.0, 0.0}, u[20];
    int i, k, it = 0;
    lateral_init();
    for (k = 0; k < 50; ++k) {
        (void)lateral_solve(x, u);
        it += lateral_iterations();
        if (k == 0) {
            for (i = 0; i < 20; ++i) {
                printf("%.17g ", u[i]);
            }
        }
        x[0] += 0.01 * x[1]; x[1] += 0.015 * x[2]; x[2] += 0.5 * u[0] - 0.1 * x[2];
    }
    printf("%d\\n", it);
    return 0;
}
""")
    exe = tmp_path / "asan"
    subprocess.run(STRICT + ["-g", "-fsanitize=address,undefined", "-fno-sanitize-recover=all", str(tmp_path / "main.c"),
                             str(tmp_path / "lateral.c"), "-o", str(exe)], check=True)
    out = subprocess.run([str(exe)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    values = out.stdout.split()
    assert values[-1] == str(50 * 3 * 20)  # the fixed iteration bound
    np.testing.assert_allclose([float(v) for v in values[:20]], fgm_reference(qp, np.array([0.3, 0.0, 0.0]), 3, 20),
                               atol=1e-12, rtol=0)


def test_output_is_deterministic_and_constants_round_trip():
    qp = lateral_qp()
    a = render(qp, "lateral", "spec", "double", fgm())
    assert a == render(qp, "lateral", "spec", "double", fgm())
    body = re.search(r"static const real H\[NV \* NV\] = \{ (.*?) \};", a["lateral.c"]).group(1)
    np.testing.assert_array_equal(np.array([float(v) for v in body.split(", ")]), qp.H.ravel())


@pytest.mark.parametrize("inner", [5, 20, 80])
def test_fast_gradient_meets_its_a_priori_bound(tmp_path, inner):
    """With only the input box (no general rows) the method is the fast gradient method, whose bound is
    f(U_k) - f* <= (1 - sqrt(m/L))^k (f(U_0) - f* + m/2 |U_0 - U*|^2), m and L the extreme eigenvalues of H."""
    full = lateral_qp()
    import scipy.linalg as sl

    from hilo_cli.control.lmpc import linear_mpc_data

    mpc = linear_mpc_data(load_problem(PROBLEMS / "lateral_car_hil.yaml"))
    qp = condense(mpc.A, mpc.B, mpc.Q, mpc.R, mpc.P, 20, -0.1, 0.1, np.full(3, -np.inf), np.full(3, np.inf))
    assert qp.E.shape[0] == 0 and full.E.shape[0] == 20
    eig = sl.eigvalsh(qp.H)
    m, L = eig[0], eig[-1]
    so_name = f"box{inner}"
    files, so, solve = build(qp, tmp_path, "double", fgm(1, inner), name=so_name)
    f = lambda U, x0: 0.5 * U @ qp.H @ U + U @ qp.gradient(x0)  # noqa: E731
    rng = np.random.default_rng(5)
    exact = ExactQP(qp)
    for _ in range(20):
        x0 = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.1, 0.1), rng.uniform(-1, 1)])
        so[f"{so_name}_init"]()
        U = solve(x0)
        Us, ok = exact(x0)
        assert ok
        U0 = np.zeros_like(Us)
        bound = (1 - np.sqrt(m / L)) ** inner * (f(U0, x0) - f(Us, x0) + m / 2 * np.sum((U0 - Us) ** 2))
        assert f(U, x0) - f(Us, x0) <= bound + 1e-12
        assert np.all(U >= -0.1 - 1e-15) and np.all(U <= 0.1 + 1e-15)  # the iterates stay in the box


def test_more_iterations_approach_the_exact_solution(tmp_path):
    """The augmented Lagrangian with a fixed penalty converges, slowly: every tier of iterations is closer to
    the exact QP than the one before, and 1000 x 300 is within 5 % of the input range (0.2)."""
    qp = lateral_qp()
    exact = ExactQP(qp)
    errors = []
    for outer, inner in ((2, 10), (10, 50), (50, 200), (1000, 300)):
        _, so, solve = build(qp, tmp_path / f"{outer}", "double", fgm(outer, inner))
        worst = 0.0
        for x0 in ([0.3, 0.0, 0.0], [-0.2, 0.05, 0.3], [0.1, -0.06, -0.4]):
            so.lateral_init()
            worst = max(worst, np.abs(solve(np.array(x0)) - exact(np.array(x0))[0]).max())
        errors.append(worst)
    assert errors[0] > errors[1] > errors[2] > errors[3]
    assert errors[3] <= 0.05 * 0.2


@pytest.mark.parametrize("precision,atol", [("double", 1e-12), ("single", 2e-5)])
def test_both_precisions_compute_the_method_of_an_independent_implementation(tmp_path, precision, atol):
    """The generated C in double and in float against fgm_reference (NumPy, double): the same iterate after
    the same iterations, to the rounding of each precision."""
    qp = lateral_qp()
    _, so, solve = build(qp, tmp_path, precision, fgm(3, 20))
    for x0 in ([0.3, 0.0, 0.0], [-0.2, 0.05, 0.3], [0.1, -0.06, -0.4]):
        so.lateral_init()
        np.testing.assert_allclose(solve(np.array(x0)), fgm_reference(qp, np.array(x0), 3, 20), atol=atol, rtol=0)


def test_cli_codegen(tmp_path):
    from typer.testing import CliRunner

    from hilo_cli.cli.app import app

    r = CliRunner().invoke(app, ["codegen", str(PROBLEMS / "lateral_car_hil.yaml"), "--out", str(tmp_path),
                                 "--method", "fgm", "--precision", "single", "--outer", "3", "--inner", "15"])
    assert r.exit_code == 0, r.output
    c = (tmp_path / "lateral_car_hil.c").read_text()
    assert "#define OUTER 3" in c and "#define INNER 15" in c and "typedef float" in (tmp_path / "lateral_car_hil.h").read_text()
    subprocess.run(STRICT + ["-c", str(tmp_path / "lateral_car_hil.c"), "-o", str(tmp_path / "x.o")], check=True)
    r = CliRunner().invoke(app, ["codegen", str(PROBLEMS / "bike_setpoint.yaml"), "--out", str(tmp_path / "b")])
    assert r.exit_code == 2 and "code generation needs an lmpc controller" in r.output


def test_fgm_status_reports_a_violated_row(tmp_path):
    """fgm runs its fixed iterations and says whether they left a row violated by more than its tolerance."""
    qp = lateral_qp()
    _, so, solve = build(qp, tmp_path, "double", fgm(2, 10))
    short_status, long_status = [], []
    for x0 in ([0.3, 0.0, 0.0], [-0.2, 0.05, 0.3]):
        x0 = np.array(x0)
        so.lateral_init()
        x, u = (ctypes.c_double * 3)(*x0), (ctypes.c_double * 20)()
        short_status.append(so.lateral_solve(x, u))
        lb, ub = qp.bounds(x0)
        EU = qp.E @ np.array(u[:])
        assert (short_status[-1] == 1) == bool(np.max(np.maximum(EU - ub, lb - EU)) > 1e-6)
    _, so2, _ = build(qp, tmp_path / "long", "double", fgm(60, 300, tol=1e-2))
    for x0 in ([0.3, 0.0, 0.0], [-0.2, 0.05, 0.3]):
        so2.lateral_init()
        x, u = (ctypes.c_double * 3)(*x0), (ctypes.c_double * 20)()
        long_status.append(so2.lateral_solve(x, u))
        assert so2.lateral_iterations() == 60 * 300
    assert 1 in short_status and long_status == [0, 0]


def test_generated_files_do_not_depend_on_where_the_spec_is(tmp_path, monkeypatch):
    """The same spec copied to two folders and named by a relative, an absolute and a './' path: hilo codegen
    writes byte-identical files (they named the path as typed before)."""
    from typer.testing import CliRunner

    from hilo_cli.cli.app import app

    text = (PROBLEMS / "lateral_car_hil.yaml").read_text()
    for folder in ("a", "b/deeper"):
        (tmp_path / folder).mkdir(parents=True)
        (tmp_path / folder / "car.yaml").write_text(text)
    monkeypatch.chdir(tmp_path)
    outs = []
    for i, spec in enumerate(["a/car.yaml", str(tmp_path / "b" / "deeper" / "car.yaml"), "./a/../b/deeper/car.yaml"]):
        r = CliRunner().invoke(app, ["codegen", spec, "--out", f"out{i}"])
        assert r.exit_code == 0, r.output
        outs.append({p.relative_to(tmp_path / f"out{i}"): p.read_bytes()
                     for p in sorted((tmp_path / f"out{i}").rglob("*")) if p.is_file()})
    assert len(outs[0]) == 17 and outs[0] == outs[1] == outs[2]  # with footprint.json
    assert all(b"car.yaml" not in body and str(tmp_path).encode() not in body for body in outs[0].values())


def test_nothing_a_spec_path_or_name_holds_reaches_make_or_a_comment(tmp_path, monkeypatch):
    """A folder named 'x*/' and a spec file whose name holds a newline and $(shell touch X): the generated files
    name neither, and make builds them without running anything of it (it ran under make before)."""
    from typer.testing import CliRunner

    from hilo_cli.cli.app import app

    evil_dir = tmp_path / "x*"  # '*/' closes a C comment
    evil_dir.mkdir()
    spec = evil_dir / "car\n$(shell touch X)\n.yaml"
    spec.write_text((PROBLEMS / "lateral_car_hil.yaml").read_text())
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "out"
    r = CliRunner().invoke(app, ["codegen", str(spec), "--out", str(out)])
    assert r.exit_code == 0, r.output
    for f in out.rglob("*"):
        if f.is_file():
            text = f.read_text()
            assert "$(shell" not in text and "x*/" not in text and str(tmp_path) not in text, f
            for comment in re.findall(r"/\*.*?\*/", text, flags=re.S):  # every C comment closes where it should
                assert "/*" not in comment[2:], f
    subprocess.run(["make", "-C", str(out)], check=True, capture_output=True)
    assert (out / "liblateral_car_hil.so").exists()
    assert not any(p.name == "X" for p in tmp_path.rglob("X")) and not (out / "X").exists()
