"""The paper's two learning examples as shipped specs, run end to end from the command line: the race car with
a learned drag (nominal vs hybrid vs the NMPC that knows the truth) and the robots with a GP-learned
reference (against the true reference, a simulation of the leader by scipy)."""

import csv
import json

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from typer.testing import CliRunner

from hilo_cli.cli.app import app

from helpers import PROBLEMS

pytest.importorskip("torch")
pytest.importorskip("sklearn")


def run(*args, codes=(0,)):
    r = CliRunner().invoke(app, [str(a) for a in args])
    assert r.exit_code in codes, r.output
    return r


def columns(path):
    with open(path) as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) if r[k] != "" else np.nan for r in rows]) for k in rows[0]}


# ------------------------------------------------------------------------------------------------ race car

THETA = np.linspace(0, 2 * np.pi, 20001)
TRACK = np.column_stack([30 - 14 * np.cos(THETA), 30 - 16 * np.sin(THETA)])


def path_error(traj):
    """Distance of each sample to the ellipse (dense sampling: within 3 mm)."""
    P = np.column_stack([traj["px"], traj["py"]])
    return np.array([np.min(np.hypot(*(TRACK - p).T)) for p in P])


@pytest.fixture(scope="module")
def race(tmp_path_factory):
    out = tmp_path_factory.mktemp("race")
    res = {}
    for name in ("race_car_nominal", "race_car_learned_drag", "race_car_truth"):
        # the nominal controller, surprised by the drag, has steps IPOPT does not solve (exit 1, failed steps
        # reported); the two others solve every step
        run("run", PROBLEMS / f"{name}.yaml", "--out", out / name, "--no-plots", "-q",
            codes=(0, 1) if name == "race_car_nominal" else (0,))
        traj = columns(out / name / "trajectory.csv")
        summ = json.loads((out / name / "summary.json").read_text())
        err = path_error(traj)
        on = np.argmax(err < 0.5)  # the lap starts once the car is on the path (it starts 1 m off, at rest)
        assert on > 0 and traj["t"][on] < 5.0
        res[name] = {"traj": traj, "summary": summ, "err": err[on:], "out": out / name}
    return res


def test_race_car_hybrid_model_follows_the_path_and_the_nominal_does_not(race):
    nominal, hybrid, truth = (race[n]["err"].max() for n in ("race_car_nominal", "race_car_learned_drag",
                                                           "race_car_truth"))
    print(f"max path error: nominal {nominal:.3f} m, hybrid {hybrid:.3f} m, true drag {truth:.3f} m")
    assert nominal >= 3 * hybrid
    assert abs(hybrid - truth) <= 0.2 * truth
    for n in race:
        s = race[n]["summary"]
        assert s["steps_completed"] == 300


def test_race_car_never_enters_the_obstacle(race):
    for name in ("race_car_learned_drag", "race_car_truth"):
        traj, s = race[name]["traj"], race[name]["summary"]
        dist = np.hypot(traj["px"] - 30, traj["py"] - 15)
        assert dist.min() >= 2.0 - 1e-3, name  # radius 2 (soft: a violation shows in max_slack too)
        assert s["max_slack"] is not None and s["max_slack"] <= 1e-3 and s["success"]


def test_race_car_learned_model_predicts_the_plant_better_than_the_nominal(race):
    """summary.json's model mismatch: the hybrid's one-step predictions of the speed err far less than the
    nominal's, whose error is the drag it ignores: about dt * (cd v^2 + cr tanh(2v)) (cd 0.02, cr 0.5)."""
    nom = race["race_car_nominal"]["summary"]["model_mismatch"]
    hyb = race["race_car_learned_drag"]["summary"]["model_mismatch"]
    assert nom["plant"] == hyb["plant"] == "simulation.plant"
    v = race["race_car_nominal"]["traj"]["v"][:-1]
    drag = 0.1 * (0.02 * v ** 2 + 0.5 * np.tanh(2 * v))
    assert abs(nom["one_step_error_rms"]["v"] - np.sqrt(np.mean(drag ** 2))) < 0.15 * np.sqrt(np.mean(drag ** 2))
    assert hyb["one_step_error_rms"]["v"] < 0.1 * nom["one_step_error_rms"]["v"]
    assert hyb["one_step_error_rms"]["phi"] < 0.1 * nom["one_step_error_rms"]["phi"]
    assert race["race_car_truth"]["summary"]["model_mismatch"] is None  # no separate plant: nothing to compare


def test_race_car_writes_its_learning_artefacts(race):
    folder = race["race_car_learned_drag"]["out"] / "learning" / "drag"
    card = json.loads((folder / "card.json").read_text())
    data = columns(folder / "data.csv")
    assert len(data["t"]) == 3000 and {"v", "delta", "dv_loss", "dphi_loss", "dv_dt"} <= set(data)
    # the derived column is the truth's drag, by its definition in race_car_truth.yaml
    truth_drag = 0.02 * data["v"] * np.abs(data["v"]) + 0.5 * np.tanh(2 * data["v"])
    assert np.max(np.abs(data["dv_loss"] - truth_drag)) < 1e-9
    assert card["rmse"]["dv_loss"] < 0.05 and card["rmse_on"] == "validation"


# ------------------------------------------------------------------------------------------------- robots

def leader(t_end=30.0, dt=0.01):
    """The leader's true path by scipy (the reference the GPs learn), on the grid t = k dt."""
    def f(t, x):
        return [(2 + 0.1 * np.sin(t)) * np.cos(x[2]), (2 + 0.1 * np.sin(t)) * np.sin(x[2]), 0.5 + np.sin(t)]
    t = np.arange(0, t_end + dt / 2, dt)
    return t, solve_ivp(f, (0, t_end), [1, 1, 0], t_eval=t, rtol=1e-12, atol=1e-12).y


def test_the_shipped_recording_is_the_leader(tmp_path):
    t, X = leader()
    rec = columns(PROBLEMS / "data" / "robot_leader.csv")
    assert np.allclose(rec["t"], t)
    assert np.max(np.abs(np.vstack([rec["x1"], rec["x2"], rec["x3"]]) - X)) < 1e-5  # RK4 at dt 0.01


@pytest.mark.parametrize("name, gp", [("robot_gp_reference", "reference"), ("robot_gp_cooperative", "leader")])
def test_robot_tracks_the_true_reference_within_the_gp_bound(tmp_path, name, gp):
    """Tracking error against the true reference r(t) = the leader's path, below the bound of the triangle
    inequality |x - r| <= |x - m| + |m - r|, with |m - r| <= 3 sigma(t) (sigma: the GP's posterior std of the
    position, latent, at t): the controller's error on its own reference m plus three standard deviations.
    And the fitted periods: 2 pi for the heading's periodic part (turn rate 0.5 + sin t), 4 pi for the
    positions (the heading grows by pi every 2 pi seconds, so the velocity repeats every 4 pi)."""
    from hilo_cli.loop.learned import prepare
    from hilo_cli.loop.problem import load_problem

    steps = 1000
    out = tmp_path / name
    run("run", PROBLEMS / f"{name}.yaml", "--out", out, "--no-plots", "-q", "--set", f"simulation.steps={steps}")
    traj = columns(out / "trajectory.csv")
    t, X = leader(steps * 0.01)
    fns = prepare(load_problem(PROBLEMS / f"{name}.yaml"), out)[gp].functions
    std = np.array(fns[gp + "_latent_std"].map(len(t))(t[None, :]))
    m = np.vstack([traj["ref_x1"][:-1], traj["ref_x2"][:-1]])
    pos = np.vstack([traj["x1"][:-1], traj["x2"][:-1]])
    err = np.hypot(*(pos - X[:2, :-1]))
    own = np.hypot(*(pos - m))
    bound = own + 3 * np.hypot(std[0, :-1], std[1, :-1])
    print(f"{name}: max tracking error {err.max():.2e} m, max bound {bound.max():.2e} m")
    assert np.all(err <= bound)
    assert err.max() < (1e-3 if name == "robot_gp_reference" else 0.05)
    card = json.loads((out / "learning" / gp / "card.json").read_text())
    hyper = card["hyperparameters"]  # constant, then the periodic's period and length scale
    assert abs(hyper["x3"][1] - 2 * np.pi) < 0.05 * 2 * np.pi
    for x in ("x1", "x2"):
        assert abs(hyper[x][1] - 4 * np.pi) < 0.05 * 4 * np.pi
