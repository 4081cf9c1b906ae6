"""The estimator in the closed loop from the command line: its estimates are filterpy's on the measurements the
loop recorded, the noise is reproducible by seed, and bad settings are one located line."""

import json
import re

import numpy as np
import pytest
from typer.testing import CliRunner

from hilo_cli.cli.app import app

from helpers import CSTR, table

filterpy_kalman = pytest.importorskip("filterpy.kalman")

SPEC = CSTR.replace("name: cstr", "name: cstr_ekf") + """estimator:
  type: ekf
  x0: {x1: 0, x2: 0}
  P0: [0.25, 0.25]
  Q: [1.0e-6, 1.0e-7]
  R: 1.0e-4
simulation:
  steps: 120
  inputs: {u: "-0.002 + 0.01*sin(t)"}
  noise: {measurement: {y: 0.01}, seed: 1}
"""


def cli(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


@pytest.mark.parametrize("kind", ["ekf", "ukf"])
def test_the_loops_estimates_are_filterpys_on_its_measurements(tmp_path, kind):
    from hilo_cli.estimation.system import EstimationSystem
    from hilo_cli.loop.problem import load_problem

    text = SPEC.replace("type: ekf", f"type: {kind}" + ("\n  alpha: 1\n  beta: 0\n  kappa: 1" if kind == "ukf" else ""))
    (tmp_path / "s.yaml").write_text(text)
    r = cli("run", tmp_path / "s.yaml", "--out", tmp_path / "o", "--no-plots")
    assert r.exit_code == 0, r.output
    tr = table(tmp_path / "o" / "trajectory.csv")
    system = EstimationSystem(load_problem(tmp_path / "s.yaml").model)
    p = system.model.p_values
    x0, P0, Q, R = np.zeros(2), np.diag([0.25, 0.25]), np.diag([1e-6, 1e-7]), np.array([[1e-4]])
    held = {"u": [0.0]}  # the input over the coming interval, as the loop applied it
    assert np.allclose(tr["u"][:-1], -0.002 + 0.01 * np.sin(tr["t"][:-1]), rtol=0, atol=1e-15)
    if kind == "ekf":
        ref = filterpy_kalman.ExtendedKalmanFilter(dim_x=2, dim_z=1)
        ref.x, ref.P, ref.Q, ref.R = x0.copy(), P0.copy(), Q, R
    else:
        pts = filterpy_kalman.MerweScaledSigmaPoints(2, alpha=1.0, beta=0.0, kappa=1.0)
        ref = filterpy_kalman.UnscentedKalmanFilter(
            dim_x=2, dim_z=1, dt=0.1, points=pts, fx=lambda x, dt: np.array(system.f(x, held["u"], p, 0.0)).ravel(),
            hx=lambda x: np.array(system.h(x, [0.0], p, 0.0)).ravel())
        ref.x, ref.P, ref.Q, ref.R = x0.copy(), P0.copy(), Q, R
        ref.sigmas_f = pts.sigma_points(x0, P0)
    steps = len(tr["t"]) - 1
    for k in range(steps):
        y = np.array([tr["meas_y"][k]])
        if kind == "ekf":
            ref.update(y, lambda x: np.array(system.H(x, [0.0], p, 0.0)),
                       lambda x: np.array(system.h(x, [0.0], p, 0.0)).ravel())
        else:
            ref.update(y)
        assert abs(tr["est_x1"][k] - ref.x[0]) < 1e-10 and abs(tr["est_x2"][k] - ref.x[1]) < 1e-10
        assert abs(tr["std_x1"][k] - np.sqrt(ref.P[0, 0])) < 1e-10
        held["u"] = [tr["u"][k]]
        if kind == "ekf":
            ref.F = np.array(system.A(ref.x, held["u"], p, 0.0))
            ref.predict_x = lambda u: setattr(ref, "x", np.array(system.f(ref.x, held["u"], p, 0.0)).ravel())
        ref.predict()
    # the measurement noise has the declared size, and the estimate converges from its wrong guess
    assert abs(np.nanstd(tr["meas_y"] - tr["y"]) - 0.01) < 0.002
    s = json.loads((tmp_path / "o" / "summary.json").read_text())["estimation"]
    assert s["type"] == kind and s["inside_3_sigma"]["x2"] > 0.9
    assert abs(tr["est_x1"][steps - 1] - tr["x1"][steps - 1]) < 0.02


def test_noise_is_reproducible_by_seed(tmp_path):
    text = SPEC.replace("noise: {measurement: {y: 0.01}, seed: 1}",
                        "noise: {measurement: {y: 0.01}, process: {x1: 1.0e-3, x2: 1.0e-4}, seed: 1}")
    (tmp_path / "s.yaml").write_text(text)
    outs = []
    for name, sets in (("a", []), ("b", []), ("c", ["--set", "simulation.noise.seed=2"])):
        assert cli("run", tmp_path / "s.yaml", "--out", tmp_path / name, "--no-plots", *sets).exit_code == 0
        outs.append((tmp_path / name / "trajectory.csv").read_bytes())
    assert outs[0] == outs[1] and outs[0] != outs[2]
    tr = table(tmp_path / "a" / "trajectory.csv")
    assert np.nanmax(np.abs(tr["x1"][1:] - tr["x1"][:-1])) > 0  # the process noise moves the truth


BAD = [
    (("P0: [0.25, 0.25]", "P0: [0.25, -0.25]"), "estimator.P0: a covariance matrix must be positive semidefinite"),
    (("P0: [0.25, 0.25]", "P0: [0.25, 0]"), "estimator.P0: P0 must be positive definite"),
    (("Q: [1.0e-6, 1.0e-7]", "Q: [1.0e-6, 1.0e-7, 1.0]"), "estimator.Q: a diagonal covariance over 2 variables needs 2"),
    (("R: 1.0e-4", "R: [[1, 0], [0, 1]]"), "estimator.R: the covariance must be 1x1, got 2x2"),
    (("type: ekf", "type: ekf\n  measurements: [z]"), "estimator.measurements.z: 'z' is not an output of the model"),
    (("type: ekf", "type: ekf\n  measurements: []"), "estimator.measurements: no measurements"),
    (("type: ekf", "type: ekf\n  measurements: [y, y]"), "estimator.measurements[1]: 'y' is listed twice"),
    (("P0: [0.25, 0.25]", "P0: 1.0e+308"), "estimator.P0: P0 has an entry of 1e+308; covariances here are at most"),
    (("type: ekf", "type: mhe\n  horizon: 5\n  bounds: {x1: {min: 0.5}}"),
     "estimator.x0.x1: the guess of 'x1' (0) lies outside its bounds [0.5, inf]"),
    (("type: ekf", "type: kalman"), "estimator.type: unknown estimator type 'kalman'; expected one of kf, ekf, ukf, "
                                    "pf, mhe"),
    (("type: ekf", "type: mhe\n  horizon: 0"), "estimator.horizon: input should be greater than or equal to 1"),
    (("type: ekf", "type: mhe\n  horizon: 5\n  bounds: {x9: {min: 0}}"),
     "estimator.bounds.x9: 'x9' is not a state or estimated parameter"),
    (("type: ekf", "type: mhe\n  horizon: 5\n  bounds: {x1: {min: 1, max: 0}}"),
     "estimator.bounds.x1: the bounds of 'x1' are empty (min 1 > max 0)"),
    (("type: ekf", "type: mhe\n  horizon: 5\n  solver: {name: fatrop}"), "estimator.solver.name: expected"),
    (("type: ekf", "type: mhe\n  horizon: 5\n  solver: {options: {max_cpu_time: 1}}"),
     "gauss_newton takes no options"),
    (("type: ekf", "type: mhe\n  horizon: 1000"), "estimator.horizon: the variables of the estimation window would "
                                                  "be 2,002, more than hilo sets up without --allow-large (2,000)"),
    (("type: ekf", "type: pf\n  particles: 1000000\n  parameters: [a1, a2, g, E, b1, b2, b1, b1, b1, b1]"),
     "estimator.particles: the particles' values would be"),
    (("type: ekf", "type: ekf\n  parameters: [a1, zz]"), "estimator.parameters.zz: 'zz' is not a parameter"),
    (("type: ekf", "type: ekf\n  parameters: [a1]"), "estimator.P0: a diagonal covariance over 3 variables needs 3"),
    (("type: ekf", "type: pf\n  particles: 1"), "estimator.particles: input should be greater than or equal to 2"),
    (("x0: {x1: 0, x2: 0}", "x0: {x1: 0, x3: 0}"), "estimator.x0.x3: 'x3' is not a state or estimated parameter"),
    (("measurement: {y: 0.01}", "measurement: {w: 0.01}"), "simulation.noise.measurement.w: 'w' is not a measured"),
    (('inputs: {u: "-0.002 + 0.01*sin(t)"}', 'inputs: {v: "1"}'), "simulation.inputs.v: 'v' is not an input"),
    (('inputs: {u: "-0.002 + 0.01*sin(t)"}', 'inputs: {u: "1 + x1"}'), "simulation.inputs.u: unknown name 'x1'"),
]


@pytest.mark.parametrize("how, message", BAD, ids=[m for _, m in BAD])
def test_bad_estimator_settings_are_one_located_line(tmp_path, how, message):
    old, new = how
    assert old in SPEC
    (tmp_path / "s.yaml").write_text(SPEC.replace(old, new, 1))
    for command in ("validate", "run"):
        r = cli(command, tmp_path / "s.yaml", *([] if command == "validate" else ["--out", tmp_path / "o"]))
        lines = r.output.strip().splitlines()
        assert r.exit_code == 2 and len(lines) == 1 and "Traceback" not in r.output, r.output
        assert re.match(r"error: .*s\.yaml:\d+:\d+: ", lines[0]) and message in lines[0], lines[0]


@pytest.mark.parametrize("kind", ["ekf", "ukf"])
def test_the_shipped_cstr_estimators_find_the_unmeasured_concentration(tmp_path, kind):
    """problems/cstr_ekf.yaml and cstr_ukf.yaml: from the guess (0, 0) against the truth (0.5, 0), measuring the
    temperature only, the concentration's error (against the CVODES-simulated plant) falls below 0.02 within
    3 s (24 steps measured) and stays there; 3 sigma covers the error at (nearly) every step."""
    from helpers import PROBLEMS

    r = cli("run", PROBLEMS / f"cstr_{kind}.yaml", "--out", tmp_path / "o", "--no-plots")
    assert r.exit_code == 0, r.output
    tr = table(tmp_path / "o" / "trajectory.csv")
    e = np.abs(tr["est_x1"][:-1] - tr["x1"][:-1])
    late = np.flatnonzero(e >= 0.02)
    assert len(late) and late[-1] < 30 and e[-1] < 0.005
    s = json.loads((tmp_path / "o" / "summary.json").read_text())["estimation"]
    assert s["inside_3_sigma"]["x1"] >= 0.98 and s["inside_3_sigma"]["x2"] >= 0.98


def test_the_shipped_cstr_particle_filter(tmp_path):
    """problems/cstr_pf.yaml (HILO-MPC's settings: 50 particles, Q diag(1e-4, 1e-7), guess (0.4, 0.1)): the
    concentration's error against the plant ends below 0.01 and stays below 0.05 over the second half; the
    effective sample size is in trajectory.csv; the same seed gives the same file."""
    from helpers import PROBLEMS

    files = []
    for name in ("a", "b"):
        r = cli("run", PROBLEMS / "cstr_pf.yaml", "--out", tmp_path / name, "--no-plots")
        assert r.exit_code == 0, r.output
        files.append((tmp_path / name / "trajectory.csv").read_bytes())
    assert files[0] == files[1]
    tr = table(tmp_path / "a" / "trajectory.csv")
    e = np.abs(tr["est_x1"][:-1] - tr["x1"][:-1])
    assert e[-1] < 0.01 and e[100:].max() < 0.05
    ess = tr["pf_ess"][:-1]
    assert np.all((ess >= 1) & (ess <= 50)) and ess.min() < 25  # it resamples (below half of 50)


def test_full_noise_covariances_are_drawn_as_given(tmp_path):
    """process_covariance and measurement_covariance with correlations: on a discrete model that holds its
    state (x+ = x), the trajectory's increments are the process noise and meas - output the measurement noise;
    their sample covariances over 4,000 steps match the given ones within 5 standard errors of a sample
    covariance (sqrt((S_ij^2 + S_ii S_jj) / K))."""
    spec = """hilo: 1
name: hold
model:
  time: discrete
  dt: 1
  states: {a: {}, b: {}}
  equations: |
    a(k+1) = a
    b(k+1) = b
  outputs: {ya: {expr: a}, yb: {expr: b}}
  x0: {a: 0, b: 0}
simulation:
  steps: 4000
  noise:
    process_covariance: [[4.0e-2, 3.0e-2], [3.0e-2, 9.0e-2]]
    measurement_covariance: [[1.0e-2, -8.0e-3], [-8.0e-3, 1.0e-2]]
    seed: 3
"""
    (tmp_path / "s.yaml").write_text(spec)
    r = cli("run", tmp_path / "s.yaml", "--out", tmp_path / "o", "--no-plots")
    assert r.exit_code == 0, r.output
    tr = table(tmp_path / "o" / "trajectory.csv")
    W = np.column_stack([np.diff(tr["a"]), np.diff(tr["b"])])
    V = np.column_stack([tr["meas_ya"][:-1] - tr["a"][:-1], tr["meas_yb"][:-1] - tr["b"][:-1]])
    for sample, given in ((W, [[4e-2, 3e-2], [3e-2, 9e-2]]), (V, [[1e-2, -8e-3], [-8e-3, 1e-2]])):
        S, K = np.array(given), len(sample)
        se = np.sqrt((S ** 2 + np.outer(np.diag(S), np.diag(S))) / K)
        assert np.all(np.abs(np.cov(sample.T) - S) < 5 * se), (np.cov(sample.T), S)
    (tmp_path / "s.yaml").write_text(spec.replace("    seed: 3", "    process: {a: 0.1}\n    seed: 3"))
    r = cli("run", tmp_path / "s.yaml", "--out", tmp_path / "o2")
    lines = r.output.strip().splitlines()
    assert r.exit_code == 2 and len(lines) == 1 and re.match(r"error: .*s\.yaml:\d+:\d+: ", lines[0])
    assert "simulation.noise.process_covariance: give process or process_covariance, not both" in lines[0]


def test_an_estimator_that_fails_fails_the_run(tmp_path):
    """A non-finite estimate ends the run (status estimator_failure, exit 1, the steps before kept); moving
    horizon windows left unsolved (an iteration limit of 1) are counted and make the run unsuccessful."""
    tank = """hilo: 1
name: tank
model:
  dt: 0.5
  states: {h: {}}
  inputs: {q: {}}
  equations: |
    dh/dt = q - 0.2*sqrt(h)
  outputs: {level: {expr: h}}
  x0: {h: 1.0}
estimator: {type: kf, x0: {h: -0.5}, P0: 0.1, Q: 1.0e-6, R: 1.0e-4}
simulation: {steps: 20, inputs: {q: 0.2}}
"""
    (tmp_path / "nan.yaml").write_text(tank)  # linearized at a guess under the square root: NaN
    r = cli("run", tmp_path / "nan.yaml", "--out", tmp_path / "o1", "--no-plots")
    assert r.exit_code == 1 and "the estimate is not finite at step 1" in r.output, r.output
    s = json.loads((tmp_path / "o1" / "summary.json").read_text())
    assert s["status"] == "estimator_failure" and s["success"] is False and s["steps_completed"] == 1
    (tmp_path / "lim.yaml").write_text(SPEC.replace("type: ekf", "type: mhe\n  horizon: 5\n  solver: {name: ipopt, "
                                                                 "max_iter: 1}"))
    r = cli("run", tmp_path / "lim.yaml", "--out", tmp_path / "o2", "--no-plots")
    assert r.exit_code == 1, r.output
    s = json.loads((tmp_path / "o2" / "summary.json").read_text())
    assert s["success"] is False and s["estimation"]["failures"] > 0
