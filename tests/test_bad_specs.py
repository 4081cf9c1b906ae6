"""Malformed specs: each gives file:line:column, a message naming the problem, exit code 2, no traceback."""

import re
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from hilo_cli.cli.app import app

HERE = Path(__file__).parent / "bad_specs"
PROBLEMS = HERE.parent.parent / "problems"

# file, line:column the message must name, and a piece of the message
CASES = [
    ("alias_bomb.yaml", "3:44", "alias bomb"),
    ("rate_cost_on_state.yaml", "14:13", "'v' is a state, not an input"),
    ("rate_bound_unknown.yaml", "14:13", "unknown input 'b'"),
    ("scale_zero.yaml", "6:40", "model.inputs.a.scale: input should be greater than 0, got 0"),
    ("scale_negative.yaml", "5:23", "model.states.x.scale: input should be greater than 0, got -2"),
    ("scenarios_not_parameter.yaml", "15:18", "'kk' is not a parameter of the model"),
    ("scenarios_empty_list.yaml", "15:21", "controller.scenarios.parameters.k: expected at least 1 item"),
    ("scenarios_empty.yaml", "15:17", "controller.scenarios.parameters: expected at least 1 item"),
    ("bad_constraint.yaml", "14:7", "a constraint is a comparison"),
    ("bad_literal.yaml", "14:15", "simulation.integrator: expected 'auto', 'cvodes', 'idas' or 'discretization', got 'rk5'"),
    ("bad_weight_shape.yaml", "13:30", "controller.stage_cost[0].weight: a diagonal weight over 2 variables needs 2"),
    ("cycle_definitions.yaml", "10:5", "cycle: c1 -> c2 -> c1"),
    ("duplicate_equation.yaml", "10:6", "state 'x' has a second equation"),
    ("duplicate_key.yaml", "10:3", "duplicate key 'dt' (first at line 4)"),
    ("empty.yaml", "1:1", "the file is empty"),
    ("equation_list_item.yaml", "9:24", "expected ')' to close the '('"),
    ("file_outside.yaml", "9:15", "points outside the spec's folder"),
    ("json_duplicate.json", "7:5", "duplicate key 'dt'"),
    ("json_trailing_comma.json", "7:3", "invalid JSON"),
    ("json_wrong_type.json", "6:27", "model.states.x.max: expected a number, got 'big'"),
    ("matrix_ragged.yaml", "9:8", "rows of a matrix must all have the same"),
    ("matrix_wrong_shape.yaml", "9:8", "model.linear.A: A must be 2x2, got 2x3"),
    ("merge_key.yaml", "6:16", "merge keys ('<<') are not supported"),
    ("min_above_max.yaml", "6:15", "min (1) is above max (-1)"),
    ("missing_dt.yaml", "4:3", "missing required key 'dt'"),
    ("missing_file.yaml", "9:15", "data file 'no_such_matrix.csv' not found"),
    ("missing_version.yaml", "1:1", "missing the format version"),
    ("mixed_model.yaml", "4:3", "either 'equations' or 'linear'"),
    ("nan_value.yaml", "5:21", "expected a finite number, got nan"),
    ("negative_weight.yaml", "13:30", "positive semidefinite"),
    ("not_mapping.yaml", "1:1", "a spec is a mapping"),
    ("number_runs_into_name.yaml", "9:13", "a number cannot run into a name: '2a'"),
    ("python_tag.yaml", "3:8", "python/object/apply:os.system' is not allowed"),
    ("recursive_alias.yaml", "3:8", "recursive alias"),
    ("reserved_name.yaml", "5:12", "'sin' is reserved"),
    ("state_without_equation.yaml", "7:14", "state v has no equation"),
    ("string_number.yaml", "4:7", "model.dt: expected a number, got '0.05'"),
    ("syntax_error_in_equation.yaml", "9:16", "expected a number, a name or '(', found '*'"),
    ("syntax_indent.yaml", "5:10", "YAML syntax error"),
    ("syntax_unclosed_flow.yaml", "6:3", "YAML syntax error"),
    ("tab_indent.yaml", "4:1", "YAML syntax error"),
    ("terminal_uses_input.yaml", "14:7", "a terminal cost cannot depend on inputs"),
    ("unknown_controller_type.yaml", "11:9", "unknown controller type 'mpc'; expected one of nmpc, lmpc, lqr, pid, learned (hint: did you mean 'nmpc'?)"),
    ("unknown_cost_var.yaml", "13:13", "unknown variable 'vv' (hint: did you mean 'v'?)"),
    ("unknown_function.yaml", "8:13", "unknown function 'sinn' (hint: did you mean 'sin'?)"),
    ("unknown_name_in_equation.yaml", "9:13", "unknown name 'acc'"),
    ("unknown_nested_key.yaml", "10:3", "model.x00: unknown key 'x00' (hint: did you mean 'x0'?)"),
    ("unknown_top_key.yaml", "10:1", "unknown key 'controler' (hint: did you mean 'controller'?)"),
    ("update_in_continuous.yaml", "9:5", "a continuous-time model takes equations 'dx/dt = ...'"),
    ("wrong_arity.yaml", "8:13", "'atan2' takes 2 arguments, got 1"),
    ("wrong_type_number.yaml", "7:23", "model.inputs.a.max: expected a number, got 'wide'"),
    ("wrong_version.yaml", "1:7", "unknown format version 2"),
    ("x0_unknown_state.yaml", "10:14", "'w' is not one of the model's states"),
    ("zero_horizon.yaml", "12:12", "controller.horizon: input should be greater than or equal to 1, got 0"),
    ("compile_needs_sqp.yaml", "13:11", "controller.solver: compile needs name: sqpmethod or auto"),
    ("lqr_not_equilibrium.yaml", "12:10", "controller.x_ref: the set point is no equilibrium"),
    ("pid_unknown_measure.yaml", "12:12", "controller.measure: 'speed' is neither a state nor an output"),
    ("table_bad_keys.yaml", "13:21", "controller.stage_cost[0].ref: a reference table is a mapping"),
    ("path_name_taken.yaml", "12:16", "the path variable needs the name 'x', which the model already uses"),
    ("control_horizon_too_long.yaml", "13:20", "controller.control_horizon: control_horizon (8) may not exceed"),
    ("lmpc_singular_R.yaml", "12:6", "controller.R: R must be positive definite"),
    # what only a run found before (a traceback after 'ok' from validate)
    ("cvodes_dae.yaml", "14:15", "simulation.integrator: cvodes integrates ODEs; use idas"),
    ("discrete_cvodes.yaml", "8:26", "simulation.integrator: a discrete-time model is simulated by its own update"),
    ("unknown_sim_parameter.yaml", "9:16", "'lamda' is not one of the model's parameters (hint: did you mean 'lam'?)"),
    ("unknown_solver_option.yaml", "15:15", "controller.solver.options.max_itr: 'max_itr' is not an option hilo "
                                            "lets a spec set for ipopt: did you mean 'max_iter'?"),
    ("unknown_qp_option.yaml", "12:34", "'eps_abs' is not an option hilo lets a spec set for daqp (written "
                                        "daqp.<name>)"),
    ("several_errors.yaml", "4:7", "model.dt: expected a number, got 'fast'"),
    # found in review: tracebacks, or accepted and then wrong
    ("path_named_t.yaml", "12:16", "controller.path.name: 't' is reserved (time, a constant or a function)"),
    ("lqr_without_inputs.yaml", "4:3", "a lqr controller needs a model with at least one input"),
    ("empty_vars.yaml", "10:23", "controller.stage_cost[0].vars: expected at least 1 item, got none"),
    ("codegen_name_host_board.yaml", "10:17", "codegen.name: the name host_board would overwrite"),
    ("table_header_only.yaml", "10:38", "header_only.csv: a table needs a header row and at least two rows"),
    # names that would clash with columns hilo writes (duplicate columns in trajectory.csv before)
    ("column_name_taken.yaml", "5:19", "'ref_x' is a column hilo writes into trajectory.csv itself"),
    ("output_name_taken.yaml", "8:55", "the outputs of C are named y1..y1, and 'y1' is a name of the model"),
    ("slack_column.yaml", "6:12", "'max_slack' is a column hilo writes into trajectory.csv itself"),
    # limits (docs/security.md): tracebacks or memory exhaustion before
    ("deep_nesting.yaml", "7:83", "brackets, signs, powers or calls nest more than 60 deep here"),
    ("long_sum.yaml", "7:23", "the expression is too deep: more than 250 operators on one path"),
    ("big_eye.yaml", "9:28", "'eye(1000000)' is larger than hilo builds: at most 10000 rows and columns"),
    ("big_int.json", "1:44", "(5000 characters) is not an integer Python can read"),
    ("nested_solver_option.yaml", "12:40", "controller.solver.options.daqp: expected a number, an integer, a "
                                           "string or true or false, got a mapping (hint: a solver's own setting "
                                           "is one key: 'daqp.<name>: value')"),
    ("control_char_in_value.yaml", "11:9", r"unknown controller type 'lqr\x0cx\nthen'; expected one of"),
    ("form_feed.yaml", "3:13", "the character U+000C is not allowed in a spec (not even in a comment)"),
    ("nul_byte.yaml", "3:13", "the character U+0000 is not allowed in a spec"),
    ("big_dt.yaml", "4:7", "model.dt: input should be less than or equal to 1000000, got 1e+308"),
    ("too_large_horizon.yaml", "10:35", "the NLP's variables would be 90,002, more than hilo sets up without "
                                        "--allow-large (20,000)"),
]


def test_every_file_has_a_case():
    assert len(CASES) >= 30
    assert sorted(c[0] for c in CASES) == sorted(p.name for p in HERE.iterdir() if p.suffix in (".yaml", ".json"))


@pytest.mark.parametrize("name,where,message", CASES, ids=[c[0] for c in CASES])
def test_bad_spec(name, where, message):
    path = HERE / name
    result = CliRunner().invoke(app, ["validate", str(path)])
    assert result.exit_code == 2, result.output
    assert result.exception is None or isinstance(result.exception, SystemExit)
    first = result.output.strip().splitlines()[0]
    assert first.startswith(f"error: {path}:{where}: "), first
    assert message in result.output
    for line in result.output.strip().splitlines():  # one line per problem, each located
        assert re.match(rf"error: {re.escape(str(path))}:\d+:\d+: ", line), line
    assert "Traceback" not in result.output


@pytest.mark.parametrize("name", ["python_tag.yaml", "unknown_name_in_equation.yaml", "json_trailing_comma.json",
                                  "alias_bomb.yaml"])
def test_bad_spec_in_a_real_process(name):
    """The installed command: exit code 2, one paragraph on stderr, no traceback, nothing on stdout."""
    path = HERE / name
    proc = subprocess.run([sys.executable, "-m", "hilo_cli", "validate", str(path)], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert proc.stderr.startswith(f"error: {path}:")
    assert "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("name", [c[0] for c in CASES])
def test_validate_and_run_refuse_the_same_specs(name, tmp_path):
    """Whatever validate refuses, run refuses with the same lines, before writing anything."""
    path = HERE / name
    v = CliRunner().invoke(app, ["validate", str(path)])
    r = CliRunner().invoke(app, ["run", str(path), "--out", str(tmp_path / "out"), "--no-plots", "--quiet"])
    assert v.exit_code == r.exit_code == 2
    assert r.output == v.output
    assert not (tmp_path / "out").exists()


def test_several_errors_in_one_spec_are_all_reported():
    path = HERE / "several_errors.yaml"
    result = CliRunner().invoke(app, ["validate", str(path)])
    lines = result.output.strip().splitlines()
    assert result.exit_code == 2
    assert lines == [f"error: {path}:4:7: model.dt: expected a number, got 'fast'",
                     f"error: {path}:5:22: model.states.x.unit: expected a string, got 3",
                     f"error: {path}:7:3: model.x00: unknown key 'x00' (hint: did you mean 'x0'?)",
                     f"error: {path}:8:21: simulation.steps: input should be greater than or equal to 1, got 0"]


def test_run_refuses_a_bad_spec_and_keeps_earlier_results(tmp_path):
    good = Path(__file__).parent.parent / "problems" / "double_integrator_discrete.yaml"
    out = tmp_path / "res"
    r = CliRunner().invoke(app, ["run", str(good), "--out", str(out), "--quiet", "--no-plots",
                                 "--set", "simulation.steps=3"])
    assert r.exit_code == 0, r.output
    before = (out / "summary.json").read_text()
    r = CliRunner().invoke(app, ["run", str(HERE / "unknown_name_in_equation.yaml"), "--out", str(out)])
    assert r.exit_code == 2
    assert (out / "summary.json").read_text() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res"]  # no temporary folder left behind


def test_a_spec_that_links_outside_its_folder_is_not_read(tmp_path):
    """A submission unpacked with a link spec.yaml -> ~/grades.yaml had hilo read (and quote, in its errors) a
    file of the grader's; a link inside the folder is still followed."""
    (tmp_path / "grader").mkdir()
    secret = tmp_path / "grader" / "grades.yaml"
    secret.write_text("alice: 1.0\nbob: 5.0\n")
    student = tmp_path / "student"
    student.mkdir()
    (student / "spec.yaml").symlink_to(secret)
    r = CliRunner().invoke(app, ["validate", str(student / "spec.yaml")])
    assert r.exit_code == 2 and "a link to a file outside its folder" in r.output and "alice" not in r.output
    (student / "real.yaml").write_text((PROBLEMS / "double_integrator_discrete.yaml").read_text())
    (student / "alias.yaml").symlink_to(student / "real.yaml")
    assert CliRunner().invoke(app, ["validate", str(student / "alias.yaml")]).exit_code == 0
