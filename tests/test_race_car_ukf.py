"""problems/race_car_ukf.yaml end to end from the command line: the race car with a learned drag, its NMPC fed
by the UKF's estimate from noisy measurements of every state. Checked from trajectory.csv against the TRUE
car (the state columns, not est_): it never enters the obstacle, whose geometry is read from the spec; the
estimate's position error is below a bound from the spec's sensor noise and the filter's own covariance; no
step failed."""

import csv
import json

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from hilo_cli.cli.app import app

from helpers import PROBLEMS

pytest.importorskip("torch")

SPEC = PROBLEMS / "race_car_ukf.yaml"


def columns(path):
    with open(path) as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) if r[k] != "" else np.nan for r in rows]) for k in rows[0]}


@pytest.fixture(scope="module")
def race(tmp_path_factory):
    out = tmp_path_factory.mktemp("race_car_ukf")
    r = CliRunner().invoke(app, ["run", str(SPEC), "--out", str(out), "--no-plots", "-q"])
    assert r.exit_code == 0, r.output
    spec = yaml.safe_load(SPEC.read_text())
    return spec, columns(out / "trajectory.csv"), json.loads((out / "summary.json").read_text())


def test_the_true_car_stays_outside_the_obstacle(race):
    """The obstacle as the spec gives it: the circle of radius r_obs round (ox, oy), which the constraint keeps
    the controller's (estimated) car out of with a margin. The true car's distance at every sample."""
    spec, traj, _ = race
    par = {k: v["value"] for k, v in spec["model"]["parameters"].items()}
    (constraint,) = spec["controller"]["constraints"]
    assert constraint["expr"].replace(" ", "") == "(px-ox)^2+(py-oy)^2>=(r_obs+margin)^2"
    dist = np.hypot(traj["px"] - par["ox"], traj["py"] - par["oy"])
    assert len(dist) == spec["simulation"]["steps"] + 1
    print(f"closest approach of the true car to the obstacle's centre: {dist.min():.4f} m (radius {par['r_obs']})")
    assert np.all(dist > par["r_obs"])
    assert dist.min() < par["r_obs"] + 2 * par["margin"]  # the car does pass the obstacle, close by
    # the estimate is what the controller acted on, and it differs from the truth (the noise is there)
    est = np.hypot(traj["est_px"] - par["ox"], traj["est_py"] - par["oy"])
    assert np.nanmin(est) > par["r_obs"] and not np.allclose(traj["est_px"][:-1], traj["px"][:-1])


def test_the_estimate_beats_the_sensor_and_matches_its_own_covariance(race):
    """Position error of the estimate, RMS over the steps: below 0.6 x the error of the position sensor read
    alone (sqrt(2) sigma, sigma from simulation.noise: the filter must do clearly better than its raw sensor;
    measured 0.44 x), and below 1.5 x the RMS error the filter itself predicts, sqrt(std_px^2 + std_py^2)
    (measured 0.99 x; with HILO-MPC's settings, a position noise 30 x larger and R 1000 x below its variance,
    the error is 0.37 m, docs/estimation.md). R is the variance of the noise injected on every output."""
    spec, traj, summary = race
    noise = spec["simulation"]["noise"]["measurement"]
    assert noise["y_px"] == noise["y_py"]
    assert set(noise) == set(spec["estimator"]["measurements"])
    for output, std in noise.items():  # the filter assumes the noise there is
        assert spec["estimator"]["R"] == pytest.approx(std ** 2), output
    n = np.isfinite(traj["est_px"])
    assert n.sum() == spec["simulation"]["steps"]
    err = np.hypot(traj["est_px"] - traj["px"], traj["est_py"] - traj["py"])[n]
    rms = np.sqrt(np.mean(err ** 2))
    sensor = np.sqrt(2) * noise["y_px"]
    meas = np.hypot(traj["meas_y_px"] - traj["px"], traj["meas_y_py"] - traj["py"])[n]
    own = np.sqrt(np.mean(traj["std_px"][n] ** 2 + traj["std_py"][n] ** 2))
    print(f"position error RMS {rms:.4f} m (max {err.max():.4f}), sensor alone {np.sqrt(np.mean(meas ** 2)):.4f} "
          f"(sigma sqrt 2 = {sensor:.4f}), the filter's own {own:.4f}")
    assert rms < 0.6 * sensor
    assert rms < 1.5 * own
    assert summary["estimation"]["type"] == "ukf"
    assert err.max() < spec["model"]["parameters"]["margin"]["value"]  # what the safety margin is for


def test_no_step_failed(race):
    spec, _, summary = race
    assert summary["success"] and summary["status"] == "completed"
    assert summary["solver_failures"] == 0
    assert summary["steps_completed"] == spec["simulation"]["steps"]
    assert summary["max_slack"] is not None and summary["max_slack"] <= 1e-6
