"""Issue 9, class 7: problem sizes are estimated when a spec is loaded and refused past the documented limits
(docs/security.md) unless --allow-large; before, an NMPC of millions of variables validated and then died of
MemoryError, codegen at horizon 10,000 the same, and 10^7 simulation steps ran for minutes writing nothing."""

import time

import pytest
from typer.testing import CliRunner

from hilo_cli.cli.app import app

from helpers import PROBLEMS

BIKE, CAR, DI = (str(PROBLEMS / f) for f in ("bike_setpoint.yaml", "lateral_car_hil.yaml",
                                               "double_integrator_discrete.yaml"))


@pytest.mark.parametrize("args,message", [
    (["validate", BIKE, "--set", "controller.horizon=10000"], "the NLP's variables would be 180,004, more than "
                                                              "hilo sets up without --allow-large (20,000)"),
    (["validate", CAR, "--set", "controller.horizon=600", "--set", "controller.solver.name=daqp"],
     "the QP's variables (daqp) would be 2,403"),
    (["codegen", CAR, "--out", "OUT", "--set", "controller.horizon=10000", "--set", "controller.solver.name=osqp"],
     "the generated solver's inputs (horizon x inputs) would be 10,000, more than hilo sets up without "
     "--allow-large (1,000)"),
    (["run", DI, "--out", "OUT", "--set", "simulation.steps=10000000"],
     "simulation.steps: the numbers of trajectory.csv would be 40,000,004"),
])
def test_too_large_problems_are_refused_at_once(tmp_path, args, message):
    args = [str(tmp_path / "out") if a == "OUT" else a for a in args]
    start = time.perf_counter()
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 2 and message in r.output, r.output
    assert r.output.startswith("error: --set ") and "(hint: make it smaller, or pass --allow-large" in r.output
    assert time.perf_counter() - start < 10
    assert not (tmp_path / "out").exists()


def test_allow_large_lifts_the_limit():
    r = CliRunner().invoke(app, ["validate", CAR, "--set", "controller.horizon=600", "--set",
                                 "controller.solver.name=daqp", "--allow-large"])
    assert r.exit_code == 0 and ": ok (" in r.output, r.output


def test_a_limit_set_in_the_file_is_located_at_its_key(tmp_path):
    spec = tmp_path / "big.yaml"
    spec.write_text((PROBLEMS / "double_integrator_discrete.yaml").read_text().replace("steps: 120",
                                                                                       "steps: 10000000"))
    r = CliRunner().invoke(app, ["validate", str(spec)])
    line = next(i for i, t in enumerate(spec.read_text().splitlines(), 1) if "steps: 10000000" in t)
    assert r.exit_code == 2 and r.output.startswith(f"error: {spec}:{line}:"), r.output
