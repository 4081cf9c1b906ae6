"""controller.solver.name: auto (the NMPC default) against IPOPT on every shipped NMPC problem without learned
components, its fallbacks to IPOPT as summary.json counts them, its compile cache, a machine without a C
compiler, and its speed on the bike set point.

"Equal within the solver tolerance": both loops are held against a third, IPOPT at tol 1e-11 (the NLPs
solved almost exactly). IPOPT at the default tol 1e-8 already moves some loops visibly from it (the CSTR's
cooling input Q_dot, nearly free in its cost, by ~8 kW of 8500), so a fixed threshold would either fail IPOPT
itself or prove nothing elsewhere: auto passes when its distance to the exact loop, state by state and input by
input in units of the variable's range along the loops, is at most 10 times IPOPT's own (plus 1e-6 of the range).
"""

import json
import os
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import hilo_cli.control.eliminated_sqp as eliminated_sqp
import hilo_cli.control.solver_auto as solver_auto
from hilo_cli.cli.app import app
from hilo_cli.errors import SpecError, ToolchainError
from hilo_cli.loop.closed_loop import run_closed_loop
from hilo_cli.loop.problem import load_problem

from helpers import PROBLEMS, table

# the shipped NMPC problems without learned components (those train first; measured in the report instead)
NMPC_PROBLEMS = ["bike_setpoint", "bike_trajectory", "bike_path_following", "cartpole_swingup", "cstr_nominal",
                 "cstr_robust", "double_integrator_discrete", "soft_constraint_double_integrator",
                 "min_time_double_integrator", "race_car_nominal", "race_car_truth", "tank_dae"]
STEPS = {"cstr_robust": 8, "cartpole_swingup": 15}


def loop(name, *overrides, steps=20):
    p = load_problem(PROBLEMS / f"{name}.yaml", [f"simulation.steps={STEPS.get(name, steps)}", *overrides])
    return p, run_closed_loop(p)


def solved_steps(*results):
    """The steps every loop solved (a failed step applies a clipped input, after which loops part)."""
    n = min(r.steps for r in results)
    for r in results:
        bad = [k for k, i in enumerate(r.infos) if not i.success]
        n = min([n] + bad)
    return n


def distance(res, ref, n, scale_x, scale_u):
    return max(np.max(np.abs(res.X[:n + 1] - ref.X[:n + 1]) / scale_x, initial=0.0),
               np.max(np.abs(res.U[:n] - ref.U[:n]) / scale_u, initial=0.0))


@pytest.mark.parametrize("name", NMPC_PROBLEMS)
def test_auto_closed_loop_equals_ipopt_within_the_tolerance(name):
    p, auto = loop(name, "controller.solver.name=auto")
    _, ipopt = loop(name, "controller.solver.name=ipopt")
    _, exact = loop(name, "controller.solver.name=ipopt", "controller.solver.tol=1e-11")
    n = solved_steps(auto, ipopt, exact)
    # a nonconvex NLP may have several local minima: race_car_nominal's step 16 (the obstacle) has the SQP
    # method, warm started, find one of cost 123.328 where IPOPT finds 123.337. The loops are compared up
    # to the first such step, where auto's minimum must be the lower one (never a worse point)
    for k in range(n):
        ca, ci = auto.infos[k].cost, ipopt.infos[k].cost
        if abs(ca - ci) > 1e-6 * max(abs(ci), 1.0):
            assert ca < ci, (name, k, ca, ci)
            n = k
            break
    assert n >= 7, (name, n)
    X, U = np.vstack([auto.X, ipopt.X, exact.X]), np.vstack([auto.U, ipopt.U, exact.U])
    # a variable's range along the loops (at least 1e-3 of its size and 1e-3 in its units: bike_setpoint's
    # steering stays at 1e-14, where any two solvers differ by more than that)
    scale_x, scale_u = (np.maximum.reduce([np.ptp(M, axis=0), 1e-3 * np.max(np.abs(M), axis=0),
                                           np.full(M.shape[1], 1e-3)]) for M in (X, U))
    d_auto, d_ipopt = distance(auto, exact, n, scale_x, scale_u), distance(ipopt, exact, n, scale_x, scale_u)
    assert d_auto <= 10 * d_ipopt + 1e-6, (name, d_auto, d_ipopt)
    assert all(i.mode for i in auto.infos)


def test_auto_picks_the_modes_it_says(monkeypatch):
    monkeypatch.delenv("HILO_COMPILE")
    modes = {name: loop(name, steps=3)[1].infos[-1].mode for name in
             ("bike_setpoint", "min_time_double_integrator", "cstr_robust", "double_integrator_discrete",
              "soft_constraint_double_integrator")}
    # collocation NLPs: the SQP with the collocation values eliminated from its QPs, uncompiled in a short run
    assert modes["bike_setpoint"] == "SQP uncompiled, collocation values eliminated (multiple shooting; " \
                                     "states condensed, QPs by DAQP, by qrqp where it fails; not compiled: a " \
                                     "run of 3 steps, under 100)"
    assert modes["min_time_double_integrator"].startswith("ipopt (free_dt")
    # qpoases asked for: CasADi's sqpmethod with it (the eliminated SQP's QPs are qrqp's and DAQP's)
    qpoases = loop("bike_setpoint", "controller.solver.qpsol=qpoases", steps=3)[1].infos[-1].mode
    assert qpoases == "sqpmethod uncompiled (multiple shooting; not compiled: qpsol qpoases has no C)"
    # the robust CSTR (STEPS: 8 steps): 3026 variables, 1586 after the elimination; its cold first step is IPOPT's
    assert modes["cstr_robust"] == "SQP uncompiled, collocation values eliminated (multiple shooting; cold " \
                                   "steps by IPOPT; not compiled: a run of 8 steps, under 100)"
    # NLPs that are QPs (control/nlp_qp.py): the generated C solver, DAQP where slacks are free variables
    assert modes["double_integrator_discrete"].startswith("QP (generated C (dual active set, double); the NLP")
    assert modes["soft_constraint_double_integrator"].startswith("QP (condensed QP, daqp;")


def run_cli(tmp_path, name, *sets, out="out"):
    args = ["run", str(PROBLEMS / f"{name}.yaml"), "--out", str(tmp_path / out), "--no-plots"]
    for s in sets:
        args += ["--set", s]
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 0, r.output
    return json.loads((tmp_path / out / "summary.json").read_text()), r.output


def test_a_failed_fast_step_is_solved_by_ipopt_from_the_same_start_and_counted(tmp_path, monkeypatch):
    monkeypatch.setattr(solver_auto, "FAST_MAX_ITER", 1)  # one SQP iteration cannot solve the cold first step
    summ, out = run_cli(tmp_path, "bike_trajectory", "simulation.steps=6")
    assert summ["fallbacks"] >= 1 and 0 in summ["fallback_steps"]
    assert summ["fallbacks"] == len(summ["fallback_steps"]) == sum("IPOPT, after a failed step" in s["status"]
                                                                     for s in summ["steps"])
    assert summ["success"] and summ["solver_mode"].startswith("sqpmethod uncompiled (multiple shooting")
    assert "fallback" in out and "sqpmethod uncompiled" in out  # the terminal summary line says both
    # IPOPT solved step 0 from the cold start, which the pinned IPOPT loop starts from too: the same input
    pinned, _ = run_cli(tmp_path, "bike_trajectory", "simulation.steps=1", "controller.solver.name=ipopt",
                        out="ipopt")
    assert abs(summ["steps"][0]["cost"] - pinned["steps"][0]["cost"]) <= 1e-6 * abs(pinned["steps"][0]["cost"])
    u_auto, u_ipopt = (table(tmp_path / d / "trajectory.csv") for d in ("out", "ipopt"))
    for k in ("a", "delta"):
        assert abs(u_auto[k][0] - u_ipopt[k][0]) <= 1e-6
    assert pinned.get("fallbacks") == 0 and pinned["solver_mode"] == "ipopt"


def test_a_fast_mode_that_keeps_failing_hands_the_loop_to_ipopt(tmp_path, monkeypatch):
    monkeypatch.setattr(solver_auto, "FAST_MAX_ITER", 1)
    summ, _ = run_cli(tmp_path, "cartpole_swingup", "simulation.steps=8")
    assert summ["fallback_steps"][:3] == [0, 1, 2] and summ["fallbacks"] == 3
    assert summ["solver_mode"].startswith("sqpmethod uncompiled") and ", then ipopt (from step 3" in \
        summ["solver_mode"]


def test_the_bike_set_point_compiles_once_and_runs_faster_than_ipopt(tmp_path, monkeypatch):
    monkeypatch.delenv("HILO_COMPILE")  # tests/conftest.py's: auto compiles here as it does for a user
    first, out = run_cli(tmp_path, "bike_setpoint", out="a")  # 100 steps: auto compiles
    cache = Path(os.environ["HILO_CACHE_DIR"])
    libs = sorted(cache.rglob("hilo_esqp.so"))
    second, _ = run_cli(tmp_path, "bike_setpoint", out="b")
    assert libs and sorted(cache.rglob("hilo_esqp.so")) == libs  # the second run compiled nothing
    assert second["setup_time_s"] < first["setup_time_s"]
    ipopt, _ = run_cli(tmp_path, "bike_setpoint", "controller.solver.name=ipopt", out="c")
    for s in (first, second):
        assert s["solver_mode"] == "SQP compiled, collocation values eliminated (multiple shooting; states " \
                                   "condensed, QPs by DAQP, by qrqp where it fails)"
        assert s["fallbacks"] == 0
        assert abs(s["closed_loop_cost"] - ipopt["closed_loop_cost"]) <= 1e-6 * ipopt["closed_loop_cost"]
    # measured 20x on the 2-core machine (bench/nmpc_peers.py: 0.18 against 3.6 ms; CasADi's sqpmethod compiled:
    # 0.9 ms); 8x leaves room for a noisy CI runner
    assert ipopt["solve_time_s"]["median"] >= 8 * second["solve_time_s"]["median"]


@pytest.mark.parametrize("name, large", [("cstr_nominal", False), ("tank_dae", False), ("cstr_nominal", True)])
def test_the_compiled_eliminated_sqp_closed_loop_equals_ipopt_within_the_tolerance(name, large, monkeypatch):
    """The collocation problems under auto's compiled mode (control/eliminated_sqp.py), held as the uncompiled
    modes are in the first test: against IPOPT at tol 1e-11, no farther than 10 times IPOPT's own distance.
    ``large``: the CSTR treated as an NLP above qrqp's cold-start size and the optimized-linearization size (the
    robust CSTR's case, whose compile alone takes ~40 s): its first step is IPOPT's, not counted as a fallback."""
    monkeypatch.delenv("HILO_COMPILE")
    if large:
        monkeypatch.setattr(solver_auto, "MAX_SQP_VARIABLES", 100)
        monkeypatch.setattr(eliminated_sqp, "PLAIN_LINEARIZATION", 100)
    auto = loop(name, "controller.solver.name=auto", "controller.solver.compile=true")[1]
    ipopt = loop(name, "controller.solver.name=ipopt")[1]
    exact = loop(name, "controller.solver.name=ipopt", "controller.solver.tol=1e-11")[1]
    assert auto.infos[0].mode.startswith("SQP compiled, collocation values eliminated")
    assert ("cold steps by IPOPT" in auto.infos[0].mode) == large
    assert auto.infos[0].status.endswith("(IPOPT: a cold step of this size)") == large
    assert not any(i.fallback for i in auto.infos)
    n = solved_steps(auto, ipopt, exact)
    assert n == auto.steps
    X, U = np.vstack([auto.X, ipopt.X, exact.X]), np.vstack([auto.U, ipopt.U, exact.U])
    scale_x, scale_u = (np.maximum.reduce([np.ptp(M, axis=0), 1e-3 * np.max(np.abs(M), axis=0),
                                           np.full(M.shape[1], 1e-3)]) for M in (X, U))
    assert distance(auto, exact, n, scale_x, scale_u) <= 10 * distance(ipopt, exact, n, scale_x, scale_u) + 1e-6


def test_without_a_c_compiler_auto_runs_uncompiled_and_says_so(tmp_path, monkeypatch):
    monkeypatch.setenv("CC", "no-such-compiler-hilo")
    monkeypatch.delenv("HILO_COMPILE")
    summ, _ = run_cli(tmp_path, "bike_setpoint", "simulation.steps=100")
    assert summ["success"] and summ["solver_mode"].startswith("SQP uncompiled, collocation values eliminated "
                                                              "(multiple shooting; states condensed")
    assert "not compiled: no C compiler ($CC is 'no-such-compiler-hilo'" in summ["solver_mode"]
    # an NLP that is a QP (control/nlp_qp.py) goes to DAQP on the condensed QP instead of the generated C
    summ, _ = run_cli(tmp_path, "double_integrator_discrete", "simulation.steps=100", out="qp")
    assert summ["success"] and summ["solver_mode"].startswith("QP (condensed QP, daqp;")


@pytest.mark.parametrize("setting, words", [("controller.solver.options={max_iter: 3}", "pin name"),
                                            ("controller.solver.real_time_iteration=true", "auto solves")])
def test_auto_refuses_what_belongs_to_one_solver(setting, words):
    with pytest.raises(SpecError, match=words):
        load_problem(PROBLEMS / "bike_setpoint.yaml", [setting])


def test_c_too_large_to_wait_for_runs_uncompiled_under_auto_and_at_O0_when_pinned(monkeypatch):
    """The robot GP reference's step is 13.4 MB of C (its GP inlined at 51 stages), over 10 minutes of gcc -O3:
    auto runs such a step uncompiled and says why (and an eliminated iteration over its limit: the robust batch
    bioreactor's 8.5 MB took 62 s and 4.6 GB); a pinned compile: true gets -O0 there, or the compiler. Held here with the
    limits lowered to 0.1 MB on the bike (its step: ~1 MB, its eliminated iteration: ~3 MB)."""
    import hilo_cli.control.compiled_nmpc as compiled_nmpc
    import hilo_cli.control.nmpc as nmpc

    monkeypatch.delenv("HILO_COMPILE")
    monkeypatch.setattr(nmpc, "SLOW_C_BYTES", 100_000)
    monkeypatch.setattr(eliminated_sqp, "ESQP_C_BYTES", 100_000)
    built, orig = [], compiled_nmpc.compile_library
    monkeypatch.setattr(compiled_nmpc, "compile_library", lambda *a, **k: built.append(a[3]))
    monkeypatch.setattr(eliminated_sqp, "compile_library", lambda *a, **k: built.append(a[3]))
    rk4 = nmpc.NMPC.from_problem(load_problem(PROBLEMS / "bike_trajectory.yaml", ["simulation.steps=100"]))
    assert rk4.mode.startswith("sqpmethod uncompiled (multiple shooting; not compiled: the step's C would be ")
    assert rk4.mode.endswith(" MB, beyond 0.1 MB, where gcc takes minutes)")
    colloc = nmpc.NMPC.from_problem(load_problem(PROBLEMS / "bike_setpoint.yaml", ["simulation.steps=100"]))
    assert colloc.mode.startswith("SQP uncompiled, collocation values eliminated (multiple shooting; states "
                                  "condensed, QPs by DAQP, by qrqp where it fails; not compiled: the iteration's C")
    assert built == []  # nothing went to the compiler
    # auto with compile: true pinned lifts the iteration's limit: it goes to the compiler (which fails here, so
    # the same iteration runs uncompiled and says why)
    def refuse(*a, **k):
        built.append(a[3])
        raise ToolchainError("no compiler in this test")

    monkeypatch.setattr(eliminated_sqp, "compile_library", refuse)
    forced = nmpc.NMPC.from_problem(load_problem(PROBLEMS / "bike_setpoint.yaml", ["simulation.steps=100",
                                                                                   "controller.solver.compile=true"]))
    assert len(built) == 1 and "not compiled: compiling failed: no compiler in this test" in forced.mode
    built.clear()
    # pinned (no limit of auto's): compiled at -O0 beyond SLOW_C_BYTES, the same loop as uncompiled
    monkeypatch.setattr(compiled_nmpc, "SLOW_C_BYTES", 100_000)
    monkeypatch.setattr(compiled_nmpc, "compile_library", lambda *a, **k: built.append(a[3]) or orig(*a, **k))
    pinned = loop("bike_trajectory", "controller.solver.name=sqpmethod", "controller.solver.compile=true", steps=5)[1]
    plain = loop("bike_trajectory", "controller.solver.name=sqpmethod", "controller.solver.compile=false", steps=5)[1]
    assert built == [("-O0",)] and pinned.infos[0].mode == "sqpmethod compiled"
    assert np.max(np.abs(pinned.U - plain.U)) <= 1e-8


def test_an_elimination_that_cannot_be_built_falls_back_and_says_why(monkeypatch):
    """Compiling it fails: the same iteration uncompiled. Building it fails even uncompiled (say a learned
    function that CasADi cannot expand): CasADi's sqpmethod, or IPOPT above qrqp's size, with the reason."""
    import hilo_cli.control.nmpc as nmpc

    real = nmpc.EliminatedSQP

    def failing(compiled_too):
        def build(tr, groups, tol, max_iter, compile_c, **kw):
            if compile_c or compiled_too:
                raise RuntimeError("boom\nsecond line")
            return real(tr, groups, tol, max_iter, compile_c, **kw)
        return build

    def mode(name, *over):
        return nmpc.NMPC.from_problem(load_problem(PROBLEMS / f"{name}.yaml", ["simulation.steps=100", *over])).mode

    monkeypatch.delenv("HILO_COMPILE")
    monkeypatch.setattr(nmpc, "EliminatedSQP", failing(False))
    assert mode("bike_setpoint") == "SQP uncompiled, collocation values eliminated (multiple shooting; states " \
                                    "condensed, QPs by DAQP, by qrqp where it fails; not compiled: compiling " \
                                    "failed: boom)"
    monkeypatch.setattr(nmpc, "EliminatedSQP", failing(True))
    assert mode("bike_setpoint") == "sqpmethod uncompiled (multiple shooting; not compiled: compiling failed: " \
                                    "boom; the elimination failed: boom)"
    monkeypatch.setenv("HILO_COMPILE", "0")
    assert mode("cstr_robust") == "ipopt (not compiled: HILO_COMPILE=0; the elimination failed: boom)"
    # qpoases asked for: no elimination, so the robust CSTR's whole NLP (3026 variables) is over qrqp's size too
    monkeypatch.setattr(nmpc, "EliminatedSQP", real)
    assert mode("cstr_robust", "controller.solver.qpsol=qpoases") == \
        "ipopt (3026 variables: qrqp's QPs are slow there)"
