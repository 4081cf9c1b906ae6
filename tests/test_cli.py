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
    """An override has the effect of the same edit in the file; a bound override shows in the result."""
    r = run("run", BIKE, "--out", str(tmp_path / "b"), "--quiet", "--no-plots", "--set", "simulation.steps=5",
            "--set", "controller.horizon=8", "--set", "model.inputs.a.max=0.5")
    assert r.exit_code == 0, r.output
    s = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert s["steps_completed"] == 5 and "plots" not in s
    assert not (tmp_path / "b" / "plots").exists()
    assert s["final_state"]["v"] == pytest.approx(5 * 0.05 * 0.5, abs=1e-6)  # a at its overridden bound 0.5
    edited = tmp_path / "edited.yaml"
    text = open(BIKE).read()
    edits = (("horizon: 20", "horizon: 8"), ("steps: 100", "steps: 5"), ("min: -1, max: 1}", "min: -1, max: 0.5}"))
    for old, new in edits:
        assert text.count(old) == 1
        text = text.replace(old, new)
    edited.write_text(text)
    r = run("run", str(edited), "--out", str(tmp_path / "e"), "--quiet", "--no-plots")
    assert r.exit_code == 0, r.output
    assert (tmp_path / "e" / "trajectory.csv").read_bytes() == (tmp_path / "b" / "trajectory.csv").read_bytes()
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
    """SIGINT once the loop has finished a few steps (read from the progress bar, which hilo draws when its
    stderr is a terminal: here a pty): the finished steps are written, exit code 130."""
    import os
    import pty
    import re
    import select

    out = tmp_path / "long"
    master, slave = pty.openpty()
    proc = subprocess.Popen([sys.executable, "-m", "hilo_cli", "run", BIKE, "--out", str(out), "--no-plots",
                             "--set", "simulation.steps=1000000"], stdout=subprocess.PIPE, stderr=slave)
    os.close(slave)
    seen, deadline = b"", time.monotonic() + 120
    while time.monotonic() < deadline:
        if select.select([master], [], [], 1.0)[0]:
            seen += os.read(master, 4096)
        if any(int(n) >= 3 for n in re.findall(rb"(\d+)/1000000", seen)):
            break
    else:
        proc.kill()
        raise AssertionError(f"no progress within 120 s: {seen[-300:]!r}")
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=60)
    err = b""
    while select.select([master], [], [], 0.5)[0]:
        try:
            chunk = os.read(master, 4096)
        except OSError:  # the pty is closed once the process has gone
            break
        if not chunk:
            break
        err += chunk
    os.close(master)
    err = err.decode(errors="replace")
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
    """The plant runs with simulation.parameters (k = 0.25), the controller with the model's k = 0.2: the
    recorded states are those of dh/dt = q_in - 0.25 sqrt(h) integrated by scipy under the recorded inputs, not
    those of the controller's model, and the level settles below the reference (more outflow than the
    controller expects)."""
    from scipy.integrate import solve_ivp

    p = load_problem(PROBLEMS / "tank_dae.yaml", ["simulation.parameters={k: 0.25}", "simulation.steps=30"])
    res = run_closed_loop(p)
    assert res.success

    def integrate(k):
        h = [0.5]
        for u in res.U[:, 0]:
            sol = solve_ivp(lambda t, y: [u - k * np.sqrt(max(y[0], 0.0))], (0, 1.0), [h[-1]], rtol=1e-11,
                            atol=1e-12)
            h.append(sol.y[0, -1])
        return np.array(h)

    np.testing.assert_allclose(res.X[:, 0], integrate(0.25), atol=1e-7)
    np.testing.assert_allclose(res.Z[:, 0], 0.25 * np.sqrt(res.X[:, 0]), atol=1e-9)  # the plant's outflow
    assert np.abs(res.X[:, 0] - integrate(0.2)).max() > 0.1
    assert 1.5 < res.X[-1, 0] < 1.99


def test_help_is_fast_and_does_not_import_heavy_modules():
    code = ("import sys; from hilo_cli.cli.app import app; "
            "print(','.join(m for m in ('torch', 'casadi', 'matplotlib') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert out.stdout.strip() == ""
    r = subprocess.run([sys.executable, "-m", "hilo_cli", "--help"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "validate" in r.stdout and "run" in r.stdout


@pytest.mark.parametrize("command", [["validate", BIKE], ["--help"], ["run", BIKE, "--no-plots", "--quiet",
                                                                      "--set", "simulation.steps=2"]])
def test_no_command_imports_torch_or_sklearn_without_a_learned_component(tmp_path, command):
    """Stand-in torch and sklearn packages lie first on the path, so an import of either would succeed and
    show in sys.modules (whether or not the real ones are installed)."""
    for name in ("torch", "sklearn"):
        (tmp_path / "fake" / name).mkdir(parents=True)
        (tmp_path / "fake" / name / "__init__.py").write_text("")
    if command[0] == "run":
        command = command + ["--out", str(tmp_path / "out")]
    code = ("import sys; sys.path.insert(0, sys.argv[1]); from typer.testing import CliRunner; "
            "from hilo_cli.cli.app import app; r = CliRunner().invoke(app, sys.argv[2:]); "
            "print(r.exit_code, 'torch' in sys.modules, 'sklearn' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code, str(tmp_path / "fake"), *command], capture_output=True,
                         text=True, timeout=120)
    assert out.stdout.split() == ["0", "False", "False"], out.stdout + out.stderr
    probe = subprocess.run([sys.executable, "-c", "import sys; sys.path.insert(0, sys.argv[1]); import torch; "
                            "print('torch' in sys.modules)", str(tmp_path / "fake")], capture_output=True, text=True)
    assert probe.stdout.strip() == "True"  # the stand-in is what an import would find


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


def test_an_internal_error_is_one_line_exit_3_and_a_file(monkeypatch, tmp_path):
    """A bug (any exception that is not a HiloError) prints one line naming a file with the traceback."""
    import hilo_cli.loop.problem as problem_module

    def broken(*args, **kwargs):
        raise ZeroDivisionError("a bug in hilo")

    monkeypatch.setattr(problem_module, "load_problem", broken)
    monkeypatch.setattr("tempfile.tempdir", str(tmp_path))
    r = run("validate", BIKE)
    assert r.exit_code == 3
    lines = r.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("internal error: ZeroDivisionError: a bug in hilo; details in ")
    report = lines[0].split("details in ")[1].split(" (please report it)")[0]
    assert report.startswith(str(tmp_path)) and "Traceback" not in r.output
    text = open(report).read()
    assert "Traceback" in text and "ZeroDivisionError: a bug in hilo" in text and "def broken" not in r.output


def test_a_user_error_is_not_an_internal_error():
    r = run("hil", BIKE)  # neither --port nor --emulate
    assert r.exit_code == 2 and r.output.strip() == "error: give either --port URL or --emulate qemu|host"


def test_a_plant_that_blows_up_keeps_its_finished_steps(tmp_path):
    """Issue 9, class 5: dx/dt = x^2 from x = 1 escapes to infinity at t = 1 (x = 1/(1 - t)). CVODES fails in
    the step that reaches it; the run is marked failed (exit 1), and the steps before are written and are the
    analytic solution (before: a CVODES traceback and nothing written)."""
    spec = tmp_path / "blowup.yaml"
    spec.write_text("hilo: 1\nname: blowup\nmodel:\n  dt: 0.1\n  states: {x: {}}\n  equations: 'dx/dt = x^2'\n"
                    "  x0: {x: 1}\nsimulation: {steps: 20}\n")
    r = run("run", str(spec), "--out", str(tmp_path / "out"), "--no-plots")
    assert r.exit_code == 1 and "the plant's simulation failed in step 9" in r.output and "Traceback" not in r.output
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert s["success"] is False and s["status"] == "simulation_failure" and s["steps_completed"] == 9
    rows = np.loadtxt(tmp_path / "out" / "trajectory.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(rows[:, 1], 1 / (1 - rows[:, 0]), rtol=1e-6)
    assert rows[-1, 0] == pytest.approx(0.9)
