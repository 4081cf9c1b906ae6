"""`hilo run` end to end: results files, overrides, solver failures, Ctrl-C, open loop; `hilo --help`."""

import csv
import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from typer.testing import CliRunner

from hilo_cli.cli.app import app
from hilo_cli.loop.closed_loop import run_closed_loop
from hilo_cli.loop.problem import load_problem
from hilo_cli.output.results import write_results

from helpers import PROBLEMS, ROOT

BIKE = str(PROBLEMS / "bike_setpoint.yaml")


def run(*args):
    return CliRunner().invoke(app, list(args))


def test_discrete_problem_reaches_the_origin(tmp_path):
    r = run("run", str(PROBLEMS / "double_integrator_discrete.yaml"), "--out", str(tmp_path / "d"))
    assert r.exit_code == 0, r.output
    assert "double_integrator_discrete: 120 steps" in r.output
    rows = list(csv.DictReader(open(tmp_path / "d" / "trajectory.csv")))
    assert len(rows) == 121 and rows[-1]["u"] == ""  # no input after the last state
    assert abs(float(rows[-1]["pos"])) < 1e-6 and abs(float(rows[-1]["vel"])) < 1e-6
    u = np.array([float(r["u"]) for r in rows[:-1]])
    assert np.all(np.abs(u) <= 0.5 + 1e-9) and np.isclose(u[0], -0.5, atol=1e-6)  # saturated at first
    s = json.loads((tmp_path / "d" / "summary.json").read_text())
    assert s["steps_completed"] == 120 and s["success"] and s["max_constraint_violation"] <= 1e-9
    # the closed-loop cost is the stage cost summed along the trajectory, recomputed here independently
    pos, vel = np.array([float(r["pos"]) for r in rows]), np.array([float(r["vel"]) for r in rows])
    cost = np.sum(pos[:-1] ** 2 + 0.1 * vel[:-1] ** 2 + 0.01 * u ** 2)
    assert s["closed_loop_cost"] == pytest.approx(cost, rel=1e-12)
    assert len(s["spec_sha256"]) == 64 and s["versions"]["casadi"]


def test_overrides_on_the_command_line(tmp_path):
    r = run("run", BIKE, "--out", str(tmp_path / "b"), "--quiet", "--no-plots", "--set", "simulation.steps=5",
            "--set", "controller.horizon=8")
    assert r.exit_code == 0, r.output
    s = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert s["steps_completed"] == 5 and "plots" not in s
    assert not (tmp_path / "b" / "plots").exists()
    r = run("validate", BIKE, "--set", "controller.horizon=-1")
    assert r.exit_code == 2
    assert "--set controller.horizon=-1: controller.horizon: input should be greater than or equal to 1" in r.output


INFEASIBLE = ["--set", "controller.horizon=3", "--set", "controller.terminal_constraints=['v == 5']",
              "--set", "simulation.steps=4"]


def test_solver_failure_stops_and_is_never_reported_as_success(tmp_path):
    r = run("run", BIKE, "--out", str(tmp_path / "f"), "--no-plots", *INFEASIBLE)
    assert r.exit_code == 1
    assert "failed: the solver failed at step 0" in r.output
    s = json.loads((tmp_path / "f" / "summary.json").read_text())
    assert s["success"] is False and s["status"] == "solver_failure"
    assert s["steps_completed"] == 0 and s["solver_failures"] == 1
    assert s["steps"][0]["success"] is False
    assert s["steps"][0]["status"] not in ("", "Solve_Succeeded", "unknown")


def test_solver_failure_can_continue(tmp_path):
    r = run("run", BIKE, "--out", str(tmp_path / "c"), "--no-plots", *INFEASIBLE,
            "--set", "simulation.on_solver_failure=continue")
    assert r.exit_code == 1
    s = json.loads((tmp_path / "c" / "summary.json").read_text())
    assert s["steps_completed"] == 4 and s["solver_failures"] == 4 and s["success"] is False


def test_interrupted_loop_keeps_the_finished_steps(tmp_path):
    p = load_problem(BIKE)

    def stop(k, info):
        if k == 5:
            raise KeyboardInterrupt

    res = run_closed_loop(p, on_step=stop)
    assert res.status == "interrupted" and res.steps == 6
    write_results(p, res, tmp_path / "i", plots=False)
    s = json.loads((tmp_path / "i" / "summary.json").read_text())
    assert s["status"] == "interrupted" and s["success"] is False and s["steps_completed"] == 6
    assert len(list(csv.DictReader(open(tmp_path / "i" / "trajectory.csv")))) == 7


def test_ctrl_c_in_a_real_process(tmp_path):
    out = tmp_path / "long"
    proc = subprocess.Popen([sys.executable, "-m", "hilo_cli", "run", BIKE, "--out", str(out), "--no-plots",
                             "--set", "simulation.steps=1000000"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    time.sleep(6)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted: stopped by the user after" in err and "Traceback" not in err
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "interrupted" and s["steps_completed"] > 0
    rows = list(csv.DictReader(open(out / "trajectory.csv")))
    assert len(rows) == s["steps_completed"] + 1


def test_open_loop_without_controller(tmp_path):
    spec = tmp_path / "ol.yaml"
    spec.write_text("""hilo: 1
name: decay
model:
  dt: 0.5
  states: {x: {unit: m}}
  equations: 'dx/dt = -lam*x'
  parameters: {lam: 0.4}
  x0: {x: 3}
simulation:
  steps: 10
""")
    r = run("run", str(spec), "--out", str(tmp_path / "o"))
    assert r.exit_code == 0, r.output
    rows = list(csv.DictReader(open(tmp_path / "o" / "trajectory.csv")))
    x = np.array([float(r["x"]) for r in rows])
    np.testing.assert_allclose(x, 3 * np.exp(-0.4 * 0.5 * np.arange(11)), rtol=1e-8)


def test_plant_model_mismatch(tmp_path):
    p = load_problem(PROBLEMS / "tank_dae.yaml", ["simulation.parameters={k: 0.25}", "simulation.steps=30"])
    res = run_closed_loop(p)
    # the controller believes k = 0.2; on the real plant (k = 0.25) the level settles below the reference
    assert res.success and res.X[-1, 0] < 1.99


def test_help_is_fast_and_does_not_import_heavy_modules():
    code = ("import sys; from hilo_cli.cli.app import app; "
            "print(','.join(m for m in ('torch', 'casadi', 'matplotlib') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert out.stdout.strip() == ""
    r = subprocess.run([sys.executable, "-m", "hilo_cli", "--help"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "validate" in r.stdout and "run" in r.stdout


def test_validate_never_imports_torch():
    code = ("import sys; from typer.testing import CliRunner; from hilo_cli.cli.app import app; "
            f"r = CliRunner().invoke(app, ['validate', {BIKE!r}]); print(r.exit_code, 'torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.stdout.split() == ["0", "False"]


def test_a_model_that_evaluates_to_nan_fails_cleanly(tmp_path):
    spec = tmp_path / "nan.yaml"
    spec.write_text("""hilo: 1
name: nan
model:
  dt: 0.1
  states: {x: {}}
  inputs: {u: {min: -1, max: 1}}
  equations: 'dx/dt = sqrt(-1 - x^2) + u'
controller:
  type: nmpc
  horizon: 5
  stage_cost: [{var: x}]
simulation: {steps: 3}
""")
    for solver in ("ipopt", "sqpmethod"):
        r = run("run", str(spec), "--out", str(tmp_path / solver), "--no-plots", "--set",
                f"controller.solver.name={solver}")
        assert r.exit_code == 1, r.output
        assert "failed: the solver failed at step 0" in r.output and "Traceback" not in r.output
        s = json.loads((tmp_path / solver / "summary.json").read_text())
        assert s["success"] is False and s["steps_completed"] == 0


def test_every_shipped_problem_validates():
    specs = sorted(str(p) for p in PROBLEMS.glob("*.yaml"))
    assert len(specs) >= 10
    r = run("validate", *specs)
    assert r.exit_code == 0, r.output
    assert r.output.count(": ok (") == len(specs)
