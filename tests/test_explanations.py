"""Explanations for a newcomer: x0 and u0 against their bounds (located spec errors before the loop), the likely
cause of the first infeasible step (a feasibility solve, checked against the reachable set computed by hand), and
solver statuses in words in summary.json and on the terminal."""

import csv
import json
import math
import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from hilo_cli.cli.app import app
from hilo_cli.loop.problem import load_problem
from hilo_cli.loop.status_words import BY_CODE, BY_STATUS, explain, lookup

HERE = Path(__file__).parent / "start_specs"
PROBLEMS = HERE.parent.parent / "problems"

CASES = [
    ("x0_above_max.yaml", "12:13", "model.x0.T_R: x0 of T_R is 150, above its max 140 (model.states.T_R.max)",
     "simulation.x0_outside_bounds: allow"),
    # no x0 given: the default 0, reported at the bound it breaks
    ("x0_default_below_min.yaml", "6:28", "model.x0.T_R: x0 of T_R is 0 (the default: model.x0 does not name it), "
                                          "below its min 20 (model.states.T_R.min)", "within [20, 140]"),
]


@pytest.mark.parametrize("name,where,message,hint", CASES, ids=[c[0] for c in CASES])
def test_start_outside_a_bound_is_a_located_error(name, where, message, hint, tmp_path):
    path = HERE / name
    v = CliRunner().invoke(app, ["validate", str(path)])
    assert v.exit_code == 2, v.output
    assert v.output.startswith(f"error: {path}:{where}: {message} (hint: "), v.output
    assert hint in v.output and "Traceback" not in v.output
    r = CliRunner().invoke(app, ["run", str(path), "--out", str(tmp_path / "out"), "--no-plots", "--quiet"])
    assert r.exit_code == 2 and r.output == v.output  # before the loop: the same lines, nothing written
    assert not (tmp_path / "out").exists()


def test_u0_outside_the_input_bounds_is_a_past_input_the_rate_term_starts_from():
    """u0 is what the plant ran with before the controller: it may lie outside the controller's bounds, and
    the first rate term is counted from it."""
    from hilo_cli.control.nmpc import NMPC
    from hilo_cli.loop.problem import load_problem

    first = []
    for u0 in ("-12", "-10"):
        p = load_problem(HERE / "u0_outside.yaml", [f"model.u0.Q={u0}"])
        u, info = NMPC.from_problem(p).solve(p.model.x0)
        assert info.success and -10 - 1e-8 <= u[0] <= 10 + 1e-8
        first.append(u[0])
    assert abs(first[0] - first[1]) > 1e-3


def test_several_starts_outside_are_all_reported(tmp_path):
    text = (HERE / "x0_above_max.yaml").read_text().replace(
        "    T_R: {unit: degC, min: 20, max: 140}", "    T_R: {unit: degC, min: 20, max: 140}\n    T_K: {max: 5}").replace(
        "dT_R/dt = -0.1*(T_R - 20) + Q", "dT_R/dt = -0.1*(T_R - 20) + Q\n    dT_K/dt = -T_K").replace(
        "x0: {T_R: 150}", "x0: {T_R: 150, T_K: 9}")
    path = tmp_path / "two.yaml"
    path.write_text(text)
    r = CliRunner().invoke(app, ["validate", str(path)])
    lines = r.output.strip().splitlines()
    assert r.exit_code == 2 and len(lines) == 2, r.output
    assert "x0 of T_R is 150" in lines[0] and "x0 of T_K is 9, above its max 5" in lines[1]


def test_the_shipped_problems_start_inside_their_bounds():
    for spec in sorted(PROBLEMS.glob("*.yaml")):
        r = CliRunner().invoke(app, ["validate", str(spec)])
        assert "x0 of" not in r.output and "u0 of" not in r.output, r.output


def _decay(T0: float, Q: float, t: float) -> float:
    """dT/dt = -0.1 (T - 20) + Q, exactly: T(t) = T_eq + (T0 - T_eq) exp(-0.1 t), T_eq = 20 + 10 Q."""
    eq = 20 + 10 * Q
    return eq + (T0 - eq) * math.exp(-0.1 * t)


def test_a_start_outside_allowed_runs_when_one_step_brings_it_back(tmp_path):
    path = HERE / "x0_above_max.yaml"
    assert _decay(150, -10, 0.5) < 140  # the full cooling input is back below the max after one step
    r = CliRunner().invoke(app, ["run", str(path), "--out", str(tmp_path / "o"), "--no-plots", "--quiet",
                                 "--set", "simulation.x0_outside_bounds=allow", "--set", "simulation.steps=2"])
    assert r.exit_code == 0, r.output


def test_a_start_too_far_out_names_the_bound_it_cannot_get_back_to(tmp_path):
    """From 160 the state is 148.3 after one step of the largest cooling input (exact solution of the linear
    ODE): the bound T_R <= 140 is off by that much more at k = 1, and nothing else must give."""
    path = HERE / "x0_above_max.yaml"
    r = CliRunner().invoke(app, ["run", str(path), "--out", str(tmp_path / "o"), "--no-plots", "--quiet",
                                 "--set", "simulation.x0_outside_bounds=allow", "--set", "model.x0.T_R=160"])
    assert r.exit_code == 1, r.output
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    d = s["first_step_diagnosis"]
    assert d["feasible"] is False and len(d["causes"]) == 1, d
    cause = d["causes"][0]
    assert cause["what"] == "the bound T_R <= 140" and cause["spec"] == "model.states.T_R.max"
    assert cause["stages"] == [1]
    assert cause["needs"] == pytest.approx(_decay(160, -10, 0.5) - 140, rel=1e-5)
    assert "likely cause: the bound T_R <= 140 (model.states.T_R.max) cannot be met at k = 1" in r.output


def test_a_later_failed_step_names_the_measured_state_and_the_bound_it_cannot_get_back_to(tmp_path):
    """The plant heats more than the controller's model knows (drift_above_max.yaml): T_R passes 140 while the
    NMPC still brings its model back below; the first step whose measured T_k the largest cooling cannot bring
    under 140 within one step fails. Its diagnosis names that step, the measured state outside its bound, and
    the bound, off by the exact one-step decay of the model from T_k minus 140."""
    path = HERE / "drift_above_max.yaml"
    r = CliRunner().invoke(app, ["run", str(path), "--out", str(tmp_path / "o"), "--no-plots", "--quiet"])
    assert r.exit_code == 1, r.output
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    d = s["failed_step_diagnosis"]
    k = d["step"]
    assert s["first_step_diagnosis"] is None and k > 0 and not s["steps"][k]["success"]
    assert all(st["success"] for st in s["steps"][:k])
    rows = list(csv.DictReader((tmp_path / "o" / "trajectory.csv").open()))
    T_k = float(rows[k]["T_R"])
    assert _decay(T_k, -10, 0.5) > 140 >= _decay(float(rows[k - 1]["T_R"]), -10, 0.5)  # the first that cannot
    assert d["t"] == pytest.approx(0.5 * k) and d["feasible"] is False and len(d["causes"]) == 1
    assert d["outside"] == [{"state": "T_R", "value": pytest.approx(T_k, rel=1e-12), "side": "max", "bound": 140.0,
                             "spec": "model.states.T_R.max"}]
    cause = d["causes"][0]
    assert cause["what"] == "the bound T_R <= 140" and cause["spec"] == "model.states.T_R.max"
    assert cause["stages"] == [1] and cause["needs"] == pytest.approx(_decay(T_k, -10, 0.5) - 140, rel=1e-5)
    assert f"step {k} (t = {0.5 * k:g}): the measured state is outside its bounds: T_R = {T_k:.6g} is above its " \
           "max 140 (model.states.T_R.max); likely cause: the bound T_R <= 140 (model.states.T_R.max) cannot be " \
           "met at k = 1" in r.output


def test_a_start_on_the_edge_of_feasibility_is_told_apart_from_a_feasible_one(tmp_path):
    """edge_above_max.yaml: T_1 = 0.9 T_0 + Q_0 with Q_0 >= -10 ends 5e-5 past T_R <= 140, less than IPOPT's
    feasibility tolerance of the bound's size, and IPOPT (bounds kept exactly) reports the NLP infeasible. The
    diagnosis says it is feasible only on the edge and by how much: 0.9 T_0 - 10 - 140, exactly."""
    path = HERE / "edge_above_max.yaml"
    r = CliRunner().invoke(app, ["run", str(path), "--out", str(tmp_path / "o"), "--no-plots", "--quiet"])
    assert r.exit_code == 1, r.output
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["steps"][0]["status"] == "Infeasible_Problem_Detected"
    d = s["failed_step_diagnosis"]
    assert d["feasible"] is True and d["causes"] == [] and len(d["edge"]) == 1
    edge = d["edge"][0]
    T0 = load_problem(path, []).model.x0[0]
    assert edge["what"] == "the bound T_R <= 140" and edge["stages"] == [1]
    assert edge["needs"] == pytest.approx(0.9 * T0 - 10 - 140, rel=1e-5)
    assert "feasible only on the edge: the closest point still misses the bound T_R <= 140 " \
           "(model.states.T_R.max) at k = 1 by 5e-05" in r.output


def test_an_unreachable_terminal_constraint_is_named(tmp_path):
    """x(k+1) = A x + B u from rest: pos_N = sum_k (0.005 + 0.01 (N-1-k)) u_k, at most 0.25 for N = 10 and
    u <= 0.5, so 'pos >= 5' is off by 4.75 at k = 10."""
    path = HERE / "terminal_unreachable.yaml"
    reach = sum((0.005 + 0.01 * (10 - 1 - k)) * 0.5 for k in range(10))
    r = CliRunner().invoke(app, ["run", str(path), "--out", str(tmp_path / "o"), "--no-plots", "--quiet"])
    assert r.exit_code == 1, r.output
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["steps"][0]["status"] == "Infeasible_Problem_Detected"
    d = s["first_step_diagnosis"]
    assert d["feasible"] is False and len(d["causes"]) == 1
    cause = d["causes"][0]
    assert cause["what"] == "the terminal constraint 'pos >= 5'"
    assert cause["spec"] == "controller.terminal_constraints[0]" and cause["stages"] == [10]
    assert cause["needs"] == pytest.approx(5 - reach, rel=1e-6)
    words = s["solver_statuses"]["Infeasible_Problem_Detected"]
    assert words["steps"] == 1 and words["first_step"] == 0 and not words["success"]
    assert "no inputs within their bounds" in words["meaning"] and "soft" in words["try"]
    assert "first step: likely cause: the terminal constraint 'pos >= 5' (controller.terminal_constraints[0]) " \
           "cannot be met at k = 10: it is off by 4.75" in r.output
    assert re.search(r"Infeasible_Problem_Detected \(1 step, the first k = 0\): no inputs", r.output)


def test_contradicting_constraints_are_both_named(tmp_path):
    path = HERE / "terminal_unreachable.yaml"
    r = CliRunner().invoke(app, ["run", str(path), "--out", str(tmp_path / "o"), "--no-plots", "--quiet",
                                 "--set", "controller.terminal_constraints=[]",
                                 "--set", "controller.constraints=['u >= 0.2', 'u <= 0.1']"])
    assert r.exit_code == 1, r.output
    d = json.loads((tmp_path / "o" / "summary.json").read_text())["first_step_diagnosis"]
    named = {c["spec"] for c in d["causes"]}
    assert named <= {"controller.constraints[0]", "controller.constraints[1]"} and named, d
    # however the 0.1 between them is split, each stage needs it in all
    assert sum(c["needs"] for c in d["causes"]) >= 0.1 - 1e-6


def test_an_iteration_limit_is_explained_and_the_problem_found_feasible(tmp_path):
    """max_iter: 1 stops IPOPT on the bike's first step; the same step solves with the default limit, and the
    feasibility solve agrees that the problem itself is feasible."""
    spec = PROBLEMS / "bike_setpoint.yaml"
    ok = CliRunner().invoke(app, ["run", str(spec), "--out", str(tmp_path / "ok"), "--no-plots", "--quiet",
                                  "--set", "simulation.steps=1"])
    assert ok.exit_code == 0, ok.output
    r = CliRunner().invoke(app, ["run", str(spec), "--out", str(tmp_path / "o"), "--no-plots", "--quiet",
                                 "--set", "simulation.steps=3", "--set", "controller.solver.max_iter=1",
                                 "--set", "controller.solver.name=ipopt"])
    assert r.exit_code == 1, r.output
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    e = s["solver_statuses"]["Maximum_Iterations_Exceeded"]
    assert e["first_step"] == 0 and e["steps"] == 1 and e["success"] is False
    assert "iteration limit (1)" in e["meaning"] and "raise controller.solver.max_iter (now 1)" in e["try"]
    assert s["first_step_diagnosis"]["feasible"] is True and s["first_step_diagnosis"]["causes"] == []
    assert "Maximum_Iterations_Exceeded (1 step, the first k = 0): the solver stopped at its iteration limit (1)" \
        in r.output
    assert "Try: raise controller.solver.max_iter (now 1)" in r.output


def test_a_qp_solvers_code_is_explained_by_its_solver(tmp_path):
    """Linear MPC from a speed the input cannot bring under the bound in one step: DAQP says -1 (infeasible)."""
    spec = PROBLEMS / "lmpc_double_integrator.yaml"
    r = CliRunner().invoke(app, ["run", str(spec), "--out", str(tmp_path / "o"), "--no-plots", "--quiet",
                                 "--set", "simulation.x0_outside_bounds=allow", "--set", "model.x0.vel=0.8"])
    assert r.exit_code == 1, r.output
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["solver_statuses"]["-1"]["meaning"].startswith("the QP of this step has no solution")
    assert s["first_step_diagnosis"] is None  # no NLP to ask


def test_the_table():
    p = load_problem(PROBLEMS / "bike_setpoint.yaml", ["controller.solver.name=ipopt", "controller.solver.options={max_iter: 7}"])
    assert "(7)" in explain("Maximum_Iterations_Exceeded", p.spec)["meaning"]  # the option wins, as in IPOPT
    assert explain("Solve_Succeeded", p.spec)["ok"] and explain("Solve_Succeeded", p.spec)["try"] is None
    assert lookup("-1", "daqp") is BY_CODE[("daqp", "-1")] and lookup("-1", "osqp") is None
    assert lookup("0", "fatrop").ok and not lookup("1", "fatrop").ok and lookup("1", "fatrop") is lookup("7", "fatrop")
    assert lookup("Maximum_Iterations_Exceeded (IPOPT, after a failed real-time iteration: Bounds_Violated)") is \
        BY_STATUS["Maximum_Iterations_Exceeded"]
    assert lookup("Initial QP could not be solved due to infeasibility!") is BY_STATUS["infeasible"]
    assert lookup("solver error: Error in Function::call for 'F'") is not None
    assert "no words" in explain("Something_New", p.spec)["meaning"]
    for status in ("Infeasible_Problem_Detected", "Restoration_Failed", "Search_Direction_Becomes_Too_Small",
                   "Invalid_Number_Detected", "Failed to calculate search direction", "primal infeasible"):
        words = explain(status, p.spec)
        assert not words["ok"] and words["try"] and "{" not in words["meaning"] + words["try"]
