"""auto's SQP with the collocation values eliminated from its QPs (control/eliminated_sqp.py): its steps are the
full-space SQP's (CasADi's sqpmethod on the same NLP, exact Hessian), its solutions and multipliers IPOPT's at a
tight tolerance, on the bike (Legendre), the CSTR (Radau, rate terms through input copies, a soft row, scaled
variables) and the tank DAE (algebraic values among the collocation values); its line search; which NLPs it
takes; and the compiled closed loop of the bike set point against IPOPT's."""

import subprocess

import casadi as ca
import numpy as np
import pytest

import hilo_cli.control.eliminated_sqp as esqp
from hilo_cli.control import condensed_qp, reduced_qp
from hilo_cli.control.qp_options import qp_options
from hilo_cli.embedded.toolchain import c_compiler
from hilo_cli.loop.closed_loop import run_closed_loop
from hilo_cli.loop.problem import load_problem
from hilo_cli.ocp.transcription import Transcription
from hilo_cli.ocp.warm_start import WarmStart

from helpers import PROBLEMS


def nlp_of(name, *overrides):
    p = load_problem(PROBLEMS / f"{name}.yaml", ["controller.solver.name=auto", *overrides])
    m = p.controller_model
    return m, Transcription(m, p.objective, p.spec.controller, fix_x0=True)


def start(m, tr, x0=None):
    x0 = m.x0 if x0 is None else np.asarray(x0, dtype=float)
    return tr.initial_guess(x0, m.z0), tr.parameters(x0, m.p_values, 0.0, m.u_before)


def ipopt(tr, w0, p, tol=1e-12):
    s = ca.nlpsol("ref", "ipopt", tr.nlp, {"print_time": False, "ipopt": {
        "print_level": 0, "sb": "yes", "tol": tol, "bound_relax_factor": 0.0}})
    sol = s(x0=w0, p=p, lbx=tr.lbw, ubx=tr.ubw, lbg=tr.lbg, ubg=tr.ubg)
    assert s.stats()["success"]
    return (np.array(sol[k]).ravel() for k in ("x", "lam_x", "lam_g"))


def eliminated(tr, tol=1e-10):
    groups, why = esqp.interval_groups(tr)
    assert why is None
    return esqp.EliminatedSQP(tr, groups, tol, 50, compile_c=False)


def test_the_intervals_of_a_collocation_nlp_and_the_nlps_it_refuses():
    _, tr = nlp_of("bike_setpoint")
    groups, why = esqp.interval_groups(tr)
    assert why is None and len(groups) == 20
    assert all(len(v) == len(r) == 12 for v, r in groups)  # degree 3, 4 states
    assert all({tr.w.labels[i][0] for i in v} == {k} for k, (v, _) in enumerate(groups))
    for name, over in (("cartpole_swingup", ()), ("bike_setpoint", ("model.discretization.method=rk4",))):
        assert esqp.interval_groups(nlp_of(name, *over)[1])[1].startswith("not a multiple-shooting collocation")
    m, _ = nlp_of("bike_setpoint")
    p = load_problem(PROBLEMS / "bike_setpoint.yaml", ["controller.solver.name=ipopt"])
    assert esqp.interval_groups(Transcription(m, p.objective, p.spec.controller))[0] == []  # x_0 a variable


@pytest.mark.parametrize("route", ["condensed", "condensed, MX products", "qrqp, unrolled", "qrqp, MX products"])
def test_its_steps_are_the_full_space_sqp_steps(route, monkeypatch):
    if not route.startswith("condensed"):  # control/condensed_qp.py's route off; control/reduced_qp.py's MX form
        monkeypatch.setattr(condensed_qp, "MAX_CONDENSED", 0)
    if route.endswith("MX products"):
        monkeypatch.setattr(reduced_qp, "UNROLLED", 0)
    m, tr = nlp_of("bike_setpoint")
    w0, p = start(m, tr, [0.5, 0.2, 0.3, 0.1])
    ref = ca.nlpsol("sqp", "sqpmethod", tr.nlp, {
        "qpsol": "qrqp", "qpsol_options": qp_options("qrqp"), "convexify_strategy": "none", "print_time": False,
        "print_header": False, "print_iteration": False, "print_status": False, "tol_pr": 1e-10,
        "tol_du": 1e-10, "max_iter": 1})  # one full-space step from the same start
    step = ref(x0=w0, p=p, lbx=tr.lbw, ubx=tr.ubw, lbg=tr.lbg, ubg=tr.ubg)
    es = eliminated(tr)
    assert (es.dense is not None) == route.startswith("condensed")
    es.max_iter = 1
    w1 = es.solve(w0, np.zeros(len(w0)), np.zeros(len(tr.lbg)), p)[0]
    assert np.max(np.abs(w1 - np.array(step["x"]).ravel())) <= 1e-9
    w, lx, lg, f, ok, status, iters = eliminated(tr).solve(w0, np.zeros(len(w0)), np.zeros(len(tr.lbg)), p)
    wr, lxr, lgr = ipopt(tr, w0, p)
    assert ok and status == "Solve_Succeeded"
    assert np.max(np.abs(w - wr)) <= 1e-7
    # the multipliers of the eliminated rows too: they start the next step's Hessian and the KKT check
    assert np.max(np.abs(lg - lgr)) <= 1e-6 * max(1.0, np.max(np.abs(lgr)))
    assert np.max(np.abs(lx - lxr)) <= 1e-6 * max(1.0, np.max(np.abs(lxr)))


@pytest.mark.parametrize("name, x0, unrolled", [("cstr_nominal", [0.8, 0.5, 139.0, 135.0], True),
                                               ("cstr_nominal", [0.8, 0.5, 139.0, 135.0], False),
                                               ("tank_dae", None, True)])
def test_rates_soft_rows_scaling_and_algebraic_values(name, x0, unrolled, monkeypatch):
    if not unrolled:
        monkeypatch.setattr(reduced_qp, "UNROLLED", 0)
    m, tr = nlp_of(name)
    assert {"uc", "spath"} <= {kind for _, kind, _ in tr.w.labels} if name == "cstr_nominal" else m.nz > 0
    w0, p = start(m, tr, x0)
    w, lx, lg, f, ok, status, iters = eliminated(tr).solve(w0, np.zeros(len(w0)), np.zeros(len(tr.lbg)), p)
    wr, _, lgr = ipopt(tr, w0, p)
    assert ok, status
    span = np.maximum(np.abs(wr), 1.0)
    assert np.max(np.abs(w - wr) / span) <= 1e-6
    assert np.max(np.abs(lg - lgr)) <= 1e-5 * max(1.0, np.max(np.abs(lgr)))


def test_the_line_search_brings_far_starts_home_that_full_steps_do_not(monkeypatch):
    """From 12 starts 30% off the initial guess the solution is IPOPT's from 6 (the line search) against 5
    (full steps); which starts these are moves with the last digits of the linear algebra, so the test asks
    that the line search reaches IPOPT's solution from a start that full steps do not, and that every start
    either ends there, ends at a KKT point the method reports, or fails as a failure."""
    m, tr = nlp_of("cstr_nominal")
    w0, p = start(m, tr)
    wr, _, _ = ipopt(tr, tr.initial_guess(m.x0, m.z0), p)
    rng = np.random.default_rng(1)
    starts = [np.clip(w0 * (1 + 0.3 * rng.standard_normal(len(w0))), tr.lbw, tr.ubw) for _ in range(12)]
    zeros = (np.zeros(len(w0)), np.zeros(len(tr.lbg)))
    e = eliminated(tr, 1e-8)

    def home():
        out = []
        for w_start in starts:
            w, _, _, f, ok, status, _ = e.solve(w_start, *zeros, p)
            assert ok == (status == "Solve_Succeeded")
            out.append(ok and np.max(np.abs(w - wr) / np.maximum(np.abs(wr), 1.0)) <= 1e-6)
        return np.array(out)

    searched = home()
    monkeypatch.setattr(esqp, "ARMIJO", -np.inf)  # every full step accepted
    full = home()
    assert np.any(searched & ~full)


def test_functions_are_marked_for_their_optimization_level(tmp_path):
    x = ca.SX.sym("x")
    cg = ca.CodeGenerator("probe.c", {"with_header": False})
    cg.add(ca.Function("hilo_lin", [x], [ca.sin(x)]))
    cg.add(ca.Function("other", [x], [ca.cos(x)]))
    source = cg.dump()
    marked = esqp._optimized(source, {"hilo_lin": "HILO_NO_OPT", "other": "HILO_O1", "missing": "HILO_O1"})
    head = marked.index("/* hilo_lin:(")
    assert marked.count("HILO_NO_OPT static int") == 1 and marked.index("HILO_NO_OPT static int") > head
    assert marked.index("HILO_NO_OPT static int") < marked.index("/* other:(") < marked.index("HILO_O1 static int")
    assert marked.index("#define HILO_O1") < marked.index("#include")  # defined before any use
    (tmp_path / "probe.c").write_text(marked)  # and it compiles, the attributes known
    run = subprocess.run([*c_compiler(), "-O3", "-Werror=attributes", "-c", str(tmp_path / "probe.c"), "-o",
                          str(tmp_path / "probe.o")], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr


def test_ipopts_multipliers_of_inactive_constraints_are_dropped_before_a_warm_sqp_step():
    m, tr = nlp_of("cstr_nominal")
    w0, p = start(m, tr, [0.8, 0.5, 139.0, 135.0])
    w, lx, lg = ipopt(tr, w0, p, tol=1e-10)
    clx, clg = eliminated(tr).active_multipliers(w, lx, lg, p)
    at_bound = (np.abs(w - tr.lbw) <= 1e-6 * np.maximum(1, np.abs(np.nan_to_num(tr.lbw, posinf=0, neginf=0)))) | \
        (np.abs(tr.ubw - w) <= 1e-6 * np.maximum(1, np.abs(np.nan_to_num(tr.ubw, posinf=0, neginf=0))))
    assert np.count_nonzero(lx[~at_bound]) > 0 and not np.any(clx[~at_bound])  # IPOPT's are all nonzero
    assert np.any(at_bound) and np.array_equal(clx[at_bound], lx[at_bound])
    eq = np.asarray(tr.equality)
    assert np.array_equal(clg[eq], lg[eq])  # an equality's multiplier stays whatever its sign


def test_a_row_that_evaluates_to_nan_is_no_feasible_row():
    g = ca.SX.sym("g", 2)
    viol = ca.Function("viol", [g], [esqp._violation(g, ca.DM([0, 0]), ca.DM([1, 1]))])
    assert float(viol(ca.DM([0.5, 2.0]))) == 1.0
    assert np.isnan(float(viol(ca.DM([np.nan, 0.5]))))  # CasADi's fmax alone gives 0 for it


def test_a_qp_that_qrqp_cannot_solve_fails_its_step_instead_of_returning_the_last_one(monkeypatch):
    """Compiled, a failed qrqp call returns early and leaves the outputs of the previous call, which had
    converged: before the return code was read, the step 'converged' to the previous sample's solution (the
    bike's path following with collocation, step 39: qrqp cycles on a degenerate bound; from there the loop left
    IPOPT's by 4.6 m). The path variable is held at every step, as the warm start did then (shifted, as it is
    before the path's end now, the loop never meets that QP)."""
    monkeypatch.delenv("HILO_COMPILE")
    monkeypatch.setattr(WarmStart, "w_map", lambda self, w: self.held)
    over = ["model.discretization.method=collocation", "simulation.steps=42"]
    auto = run_closed_loop(load_problem(PROBLEMS / "bike_path_following.yaml", over + [
        "controller.solver.name=auto", "controller.solver.compile=true"]))
    exact = run_closed_loop(load_problem(PROBLEMS / "bike_path_following.yaml", over + [
        "controller.solver.name=ipopt", "controller.solver.tol=1e-11"]))
    assert auto.infos[0].mode.startswith("SQP compiled, collocation values eliminated")
    failed = [k for k, i in enumerate(auto.infos) if i.fallback]
    assert failed and all("QP_Failed" in auto.infos[k].status for k in failed)
    assert np.max(np.abs(auto.X - exact.X)) <= 1e-6
