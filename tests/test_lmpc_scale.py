"""Issue 15: linear MPC whose default route (solver.name auto: the generated C solver, the condensed QP or the
sparse QP by size) gives the exact QP's inputs, on the chain of masses (bench/chain_spec.py) against an
independent reference (the model sampled by scipy's expm, the horizon's QP solved by scipy's BVLS), and the same
closed loops on the shipped problems as the sparse DAQP of before; the embedded solver's size estimate and the
refusal of a problem that does not fit the board."""

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest
import scipy.linalg as sl
from typer.testing import CliRunner

from hilo_cli.cli.app import app
from hilo_cli.control.base import build_controller, kind_of
from hilo_cli.control.lmpc import LinearMPC
from hilo_cli.control.lmpc_auto import AutoLinearMPC, choose
from hilo_cli.loop.closed_loop import run_closed_loop

from helpers import PROBLEMS, ROOT, bvls_reference, problem_from_text

sys.path.insert(0, str(ROOT / "bench"))
from chain_spec import DT, U_MAX, actuated, chain_spec  # noqa: E402


@pytest.fixture
def compiling(monkeypatch):
    """auto may compile here (the suite's conftest forbids it elsewhere)."""
    monkeypatch.setenv("HILO_COMPILE", "1")


def chain_model(masses: int):
    """(A, B) of the chain sampled at DT with a zero-order hold, written from the physics, not from hilo."""
    M, act = masses, actuated(masses)
    K = 2 * np.eye(M) - np.eye(M, k=1) - np.eye(M, k=-1)
    Ac = np.block([[np.zeros((M, M)), np.eye(M)], [-K, np.zeros((M, M))]])
    Bc = np.zeros((2 * M, len(act)))
    for j, i in enumerate(act):
        Bc[M + i - 1, j] = 1.0
    n, m = Bc.shape
    E = sl.expm(np.block([[Ac, Bc], [np.zeros((m, n + m))]]) * DT)
    return E[:n, :n], E[:n, n:]


def reference_inputs(masses: int, horizon: int, X: np.ndarray) -> np.ndarray:
    """u_0 of the exact QP at each state of X (Q = I, R = I, P = DARE, |u| <= U_MAX); the position bounds are
    checked to be inactive along each prediction, so the input-bounded least squares is the QP's solution."""
    A, B = chain_model(masses)
    nx, nu = B.shape
    P = sl.solve_discrete_are(A, B, np.eye(nx), np.eye(nu))
    out = []
    for x in X:
        U = bvls_reference(A, B, np.eye(nx), np.eye(nu), P, x, horizon, -U_MAX * np.ones(nu), U_MAX * np.ones(nu))
        xk = x.copy()
        for u in U:
            xk = A @ xk + B @ u
            assert np.abs(xk[:masses]).max() < 4.0  # the position bounds do not bind: the reference is exact
        out.append(U[0])
    return np.array(out)


def closed_loop_matches_reference(masses: int, horizon: int, steps: int, expect: str, solver: str = "",
                                  atol: float = 1e-6):
    text = chain_spec(masses, horizon, solver=solver or None, steps=steps)
    res = run_closed_loop(problem_from_text(text))
    assert res.success
    if expect:
        assert all(i.mode.startswith(expect) for i in res.infos), res.infos[0].mode
    assert np.sum(np.isclose(np.abs(res.U), U_MAX)) >= 4  # the input bounds bind
    np.testing.assert_allclose(res.U, reference_inputs(masses, horizon, res.X[:-1]), atol=atol)
    return res


def test_default_route_on_the_32_state_chain_is_the_generated_solver_and_exact(compiling):
    res = closed_loop_matches_reference(16, 20, 6, "generated C")
    assert res.infos[0].status == "solved"


def test_default_route_without_compiling_is_the_condensed_qp_and_exact():
    closed_loop_matches_reference(16, 20, 4, "condensed QP, daqp; HILO_COMPILE=0")


def test_hpipm_with_its_options_solves_the_chain():
    """The documented hpipm option and its settings (hpipm.<name>) set up and solve (an interior point: to
    its residual tolerance)."""
    text = chain_spec(4, 20, steps=6).replace("  P: dare", "  P: dare\n  solver: {name: hpipm, options: "
                                              "{hpipm.mode: balance, hpipm.iter_max: 100, hpipm.warm_start: 0}}")
    res = run_closed_loop(problem_from_text(text))
    assert res.success
    np.testing.assert_allclose(res.U, reference_inputs(4, 20, res.X[:-1]), atol=1e-4)


def _route(masses, horizon, extra=""):
    p = problem_from_text(chain_spec(masses, horizon, steps=2).replace("  P: dare", "  P: dare" + extra))
    return choose(p.spec.controller, p.model)


def test_the_route_by_size(compiling, monkeypatch):
    # 8 states, N 20: Gram triangle of (20 (2 + 4))^2 / 2 entries: generated
    assert _route(4, 20).kind == "generated"
    # 64 states, N 20: 461,280 entries, compiles in seconds once: generated; N 80: 7.4 M entries (a minute's
    # compile, once): generated; N 100: 11.5 M entries, N n_u 1,600: sparse
    assert _route(32, 20).kind == _route(32, 80).kind == "generated"
    big = _route(32, 100)
    assert (big.kind, big.solver) == ("sparse", "hpipm") and "11,522,400 entries" in big.note
    # 64 states, N 40 without a compiler: N n_u 640 > 400: sparse; N 20 (320): condensed
    monkeypatch.setenv("CC", "/nonexistent/cc")
    assert (_route(32, 40).kind, _route(32, 20).kind) == ("sparse", "condensed")
    assert _route(32, 20).note == "no C compiler"
    monkeypatch.delenv("CC")
    # rate terms: HPIPM takes none, so the sparse QP goes to DAQP (small) or OSQP
    rate = "\n  rate_cost: [{var: F1, weight: 1}]"
    assert _route(4, 20, rate).kind == "generated"
    assert (_route(32, 100, rate).kind, _route(32, 100, rate).solver) == ("sparse", "osqp")
    soft = "\n  rate_bounds: [{var: F1, max: 0.1, soft: true}]"
    assert (_route(4, 20, soft).kind, _route(4, 20, soft).solver) == ("sparse", "daqp")
    weightless = "\n  rate_bounds: [{var: F1, max: 0.1, soft: {weight: 0, linear_weight: 10}}]"
    assert _route(4, 20, weightless).solver == "osqp"
    # naming a solver runs that one
    named = problem_from_text(chain_spec(4, 20, solver="daqp", steps=2))
    assert kind_of(named.spec.controller) is LinearMPC
    assert kind_of(problem_from_text(chain_spec(4, 20, steps=2)).spec.controller) is AutoLinearMPC


def test_rate_terms_on_every_route(compiling, monkeypatch):
    """A rate cost and hard rate bounds: the generated and the condensed route give the sparse DAQP's loop."""
    text = chain_spec(2, 15, steps=15).replace("  P: dare", "  P: dare\n  rate_cost: [{var: F1, weight: 2}]\n"
                                                "  rate_bounds: [{var: F1, max: 0.2}]")
    sparse = run_closed_loop(problem_from_text(text.replace("  P: dare", "  P: dare\n  solver: {name: daqp}")))
    assert sparse.success and np.abs(np.diff(sparse.U[:, 0])).max() >= 0.2 - 1e-9  # the rate bound binds
    for env, mode in (("1", "generated C"), ("0", "condensed QP")):
        monkeypatch.setenv("HILO_COMPILE", env)
        res = run_closed_loop(problem_from_text(text))
        assert res.infos[0].mode.startswith(mode) and res.success
        np.testing.assert_allclose(res.U, sparse.U, atol=1e-6)


@pytest.mark.parametrize("name", ["lmpc_double_integrator", "lateral_car_hil", "lateral_car_hil_matrices"])
def test_shipped_problems_keep_their_closed_loop(name, compiling, monkeypatch):
    """Every shipped lmpc problem: the default route's loop equals that of the sparse DAQP, the default before."""
    text = (PROBLEMS / f"{name}.yaml").read_text().replace("  solver: {name: daqp}\n", "")  # the default
    assert "type: lmpc" in text and "solver:" not in text
    before = run_closed_loop(problem_from_text(text.replace("type: lmpc", "type: lmpc\n  solver: {name: daqp}"),
                                               PROBLEMS))
    assert before.success
    for env, mode in (("1", "generated C"), ("0", "condensed QP")):
        monkeypatch.setenv("HILO_COMPILE", env)
        p = problem_from_text(text, PROBLEMS)
        res = run_closed_loop(p)
        assert res.success and res.infos[0].mode.startswith(mode)
        np.testing.assert_allclose(res.U, before.U, atol=1e-6)
        np.testing.assert_allclose(res.X, before.X, atol=1e-6)


def test_summary_says_which_route_ran_and_the_cold_solve(tmp_path):
    r = CliRunner().invoke(app, ["run", str(PROBLEMS / "lateral_car_hil.yaml"), "--out", str(tmp_path / "r"),
                                 "--no-plots", "-q", "--set", "simulation.steps=5"])
    assert r.exit_code == 0, r.output
    summ = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summ["solver_mode"] == "condensed QP, daqp; HILO_COMPILE=0"
    t = summ["solve_time_s"]
    assert t["first"] == summ["steps"][0]["solve_time_s"]
    assert t["warm_median"] == pytest.approx(np.median([s["solve_time_s"] for s in summ["steps"][1:]]))
    assert summ["steps"][0]["status"] == "solved"


def test_codegen_reports_its_footprint_and_refuses_what_does_not_fit(tmp_path):
    spec = tmp_path / "chain.yaml"
    spec.write_text(chain_spec(8, 20))
    r = CliRunner().invoke(app, ["codegen", str(spec), "--out", str(tmp_path / "big")])
    line = next(i for i, t in enumerate(spec.read_text().splitlines(), 1) if t.startswith("  horizon:"))
    assert r.exit_code == 2 and r.output.startswith(f"error: {spec}:{line}:12: controller.horizon: the generated "
                                                    "solver does not fit the target board: RAM 108.8 kB > 64 kB "
                                                    "(hint: "), r.output
    assert "estimated flash 132.4 kB, RAM 108.8 kB" in r.output and "codegen.method: fgm" in r.output
    assert not (tmp_path / "big").exists()
    # a board named larger: written, with its estimate on the terminal and in footprint.json
    spec.write_text(chain_spec(8, 20).replace("simulation:", "codegen:\n  target: {flash_kb: 512, ram_kb: 128}\n"
                                              "simulation:"))
    r = CliRunner().invoke(app, ["codegen", str(spec), "--out", str(tmp_path / "ok")])
    assert r.exit_code == 0 and "estimated flash 132.4 kB (of 512), RAM 108.8 kB (of 128)" in r.output, r.output
    fp = json.loads((tmp_path / "ok" / "footprint.json").read_text())
    assert (fp["nx"], fp["nu"], fp["N"], fp["rows"], fp["fits"]) == (16, 4, 20, 160, True)
    # the Gram triangle of nr = N n_u + rows = 240: 28,920 numbers, the gains K (240 x 16), periodic bounds
    assert fp["constants"] == 28_920 + 240 * 16 + 2 * (4 + 8) + 5
    if shutil.which("arm-none-eabi-gcc"):  # the estimate against the compiler's own account of the solver
        obj = tmp_path / "s.o"
        subprocess.run(["arm-none-eabi-gcc", "-std=c99", "-O2", "-ffp-contract=fast", "-mcpu=cortex-m4", "-mthumb",
                        "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard", "-c", str(tmp_path / "ok" / "chain_8_masses_lmpc_n20.c"),
                        "-o", str(obj)], check=True)
        text, data, bss = (int(v) for v in subprocess.run(["arm-none-eabi-size", str(obj)], capture_output=True,
                                                           text=True).stdout.splitlines()[1].split()[:3])
        assert abs(text + data - fp["flash_bytes"]) <= 0.02 * fp["flash_bytes"]
        assert data + bss <= fp["ram_bytes"] <= 1.2 * (data + bss) + 2048  # the estimate adds the stack


def test_auto_builds_and_checks_without_a_compiler(monkeypatch):
    monkeypatch.setenv("HILO_COMPILE", "1")
    monkeypatch.setenv("CC", "/nonexistent/cc")
    p = problem_from_text(chain_spec(2, 10, steps=3))
    c = build_controller(p)
    u, info = c.solve(p.model.x0)
    assert info.success and info.mode == "condensed QP, daqp; no C compiler"
