"""The learned controller (issue 12): a network learns an NMPC teacher's law from its closed loops and replaces
it; scored against the teacher on the same plant, the samples plans against numpy, bad specs located."""

import csv
import json
import re
import time

import numpy as np
import pytest
from typer.testing import CliRunner

from hilo_cli.cli.app import app
from hilo_cli.loop.teacher import sample_states

from helpers import PROBLEMS, SMD_MODEL, problem_from_text

pytest.importorskip("torch")


def cli(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


def test_the_learned_spring_damper_law_ends_at_the_set_point_at_the_teachers_cost(tmp_path):
    """problems/smd_learned_mpc.yaml, the paper's example: 666 samples of the NMPC teacher from (12.5, 0), a
    3 x 10 ReLU network, then 666 steps from (10, 0). The learned loop ends within 1e-3 of the set point
    x0 = 1 (HILO-MPC's run: 9e-4 off) at a cost within 2% of the teacher's own loop from the same start; the
    teacher asked along the learned loop differs from the law by little; both loops respect the bounds."""
    r = cli("run", PROBLEMS / "smd_learned_mpc.yaml", "--out", tmp_path / "o", "--no-plots")
    assert r.exit_code == 0, r.output
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert abs(s["final_state"]["x0"] - 1.0) < 1e-3 and abs(s["final_state"]["x1"]) < 1e-3
    c = s["comparison"]
    assert c["teacher"] == "nmpc" and c["teacher_status"] == "completed"
    assert c["cost_ratio"] < 1.02 and c["max_input_difference"] < 0.05
    assert c["learned_max_constraint_violation"] <= 1e-9 and c["teacher_max_constraint_violation"] <= 1e-9
    assert abs(c["teacher_final_state"]["x0"] - 1.0) < 1e-3
    with open(tmp_path / "o" / "trajectory.csv") as f:
        U = np.array([float(row["u"]) for row in csv.DictReader(f) if row["u"]])
    assert U.min() >= -20 and U.max() <= 15  # projected onto the input bounds
    data = tmp_path / "o" / "learning" / "law" / "data.csv"
    with open(data) as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 666 and float(rows[0]["x0"]) == 12.5  # the teacher's one loop from (12.5, 0)
    card = json.loads((tmp_path / "o" / "learning" / "law" / "card.json").read_text())
    assert "the teacher's 666 samples" in card["data"]["origin"]
    # a second run reuses the law without asking the teacher again, and scores the same
    start = time.perf_counter()
    r = cli("run", PROBLEMS / "smd_learned_mpc.yaml", "--out", tmp_path / "o", "--no-plots")
    assert r.exit_code == 0 and "law: reused" in r.output, r.output
    assert json.loads((tmp_path / "o" / "summary.json").read_text())["comparison"]["cost_ratio"] == c["cost_ratio"]
    assert time.perf_counter() - start < 30
    assert (tmp_path / "o" / "learning" / "law" / "data.csv").read_text() == data.read_text()


MODEL = SMD_MODEL


def test_samples_plans_draw_the_states_numpy_draws():
    m = problem_from_text(MODEL).model
    from hilo_cli.spec.learning import Samples

    rand = Samples(random=7, box={"x1": [-2.0, 3.0]}, seed=5)
    S = sample_states(rand, m, None, ())
    ref = -2.0 + 5.0 * np.random.default_rng(5).random((7, 1))
    assert np.array_equal(S[:, 1:], ref) and np.all(S[:, 0] == 10.0)  # x0 not boxed keeps model.x0
    grid = Samples(grid=3, box={"x0": [0.0, 1.0], "x1": [-1.0, 1.0]}, kind="states")
    S = sample_states(grid, m, None, ())
    assert S.shape == (9, 2) and {tuple(r) for r in S} == {(a, b) for a in (0, .5, 1) for b in (-1, 0, 1)}
    listed = Samples(x0=[{"x0": 12.5}, {"x1": -1.0}])
    assert sample_states(listed, m, None, ()).tolist() == [[12.5, 0.0], [10.0, -1.0]]


LEARNED = MODEL + """learned:
  law:
    type: ann
    inputs: [x0, x1]
    outputs: [u]
    layers: [8]
    epochs: 5
    teacher:
      controller: {type: lqr, Q: [100, 100], R: 10}
      samples: SAMPLES
controller: {type: learned, law: law}
simulation: {steps: 20}
"""
GOOD_SAMPLES = "{grid: 4, box: {x0: [-1, 1], x1: [-1, 1]}, kind: states}"

BAD = [
    (("law: law}", "law: lawn}"), "controller.law: 'lawn' is not a learned component"),
    (("inputs: [x0, x1]\n    outputs: [u]", "inputs: [x0]\n    outputs: [x1]"),
     "controller.law: the law's outputs (x1) must be the model's inputs (u), in order"),
    (("{grid: 4, box: {x0: [-1, 1], x1: [-1, 1]}, kind: states}", "{random: 4}"),
     "random draws from box: give box"),
    (("{grid: 4, box: {x0: [-1, 1], x1: [-1, 1]}, kind: states}", "{grid: 4, box: {x9: [0, 1]}}"),
     "learned.law.teacher.samples: 'x9' is not a state of the model"),
    (("{grid: 4, box: {x0: [-1, 1], x1: [-1, 1]}, kind: states}", "{random: 100000, box: {x0: [0, 1]}, steps: 100}"),
     "the samples plan asks the teacher 10,000,000 times"),
    (("controller: {type: lqr, Q: [100, 100], R: 10}", "controller: {type: learned, law: law}"),
     "a teacher cannot itself be a learned controller"),
    (("controller: {type: lqr, Q: [100, 100], R: 10}", "controller: {type: lqr, Q: [100, 100, 1], R: 10}"),
     "learned.law.teacher.controller.Q"),
    (("controller: {type: lqr, Q: [100, 100], R: 10}", "file: nowhere.yaml"), "nowhere.yaml"),
    (("controller: {type: learned, law: law}", "controller: {type: learned, law: law, compare: true}\nx: 1"),
     "unknown key 'x'"),
]


@pytest.mark.parametrize("how, message", BAD, ids=[m for _, m in BAD])
def test_bad_learned_controllers_are_one_located_line(tmp_path, how, message):
    old, new = how
    text = LEARNED.replace("SAMPLES", GOOD_SAMPLES)
    assert old in text
    (tmp_path / "s.yaml").write_text(text.replace(old, new, 1))
    r = cli("validate", tmp_path / "s.yaml")
    lines = r.output.strip().splitlines()
    assert r.exit_code == 2 and len(lines) == 1 and "Traceback" not in r.output, r.output
    assert re.match(r"error: .*s\.yaml:\d+:\d+: ", lines[0]) and message in lines[0], lines[0]


def test_a_teacher_from_another_spec_file_and_single_solves(tmp_path):
    """The teacher as another spec (an LQR), asked once at each state of a grid: the samples are exactly
    -K x (python-control's LQR gain of the same ZOH model), and the learned law is run."""
    control = pytest.importorskip("control")
    (tmp_path / "teacher.yaml").write_text(MODEL + "controller: {type: lqr, Q: [100, 100], R: 10}\n")
    text = LEARNED.replace("SAMPLES", GOOD_SAMPLES).replace(
        "      controller: {type: lqr, Q: [100, 100], R: 10}\n", "      file: teacher.yaml\n")
    (tmp_path / "s.yaml").write_text(text)
    r = cli("run", tmp_path / "s.yaml", "--out", tmp_path / "o", "--no-plots")
    assert r.exit_code == 0, r.output
    with open(tmp_path / "o" / "learning" / "law" / "data.csv") as f:
        rows = list(csv.DictReader(f))
    X = np.array([[float(r["x0"]), float(r["x1"])] for r in rows])
    U = np.array([float(r["u"]) for r in rows])
    sys_d = control.c2d(control.ss([[0, 1], [-2, -0.8]], [[0], [1]], np.eye(2), np.zeros((2, 1))), 0.015)
    K, _, _ = control.dlqr(sys_d.A, sys_d.B, np.diag([100.0, 100.0]), np.array([[10.0]]))
    assert len(rows) == 16 and np.max(np.abs(U - np.clip(-(X @ K.T).ravel(), -20, 15))) < 1e-8


def test_a_terminal_weight_dare_is_the_riccati_solution_of_the_zoh_model():
    """weight: dare in the spring-damper's terminal cost: the terminal cost's Hessian / 2 is scipy's DARE
    solution for the ZOH model (scipy's cont2discrete) with the stage weights diag(100, 100) and 10, and
    HILO-MPC's P [[8358.1, 1161.7], [1161.7, 2022.9]] to its printed digits."""
    import casadi as ca
    import scipy.linalg as sl
    import scipy.signal as ss

    spec = MODEL + """controller:
  type: nmpc
  horizon: 15
  stage_cost:
    - {vars: [x0, x1], ref: [1, 0], weight: [100, 100]}
    - {var: u, ref: 2, weight: 10}
  terminal_cost:
    - {vars: [x1, x0], ref: [0, 1], weight: dare}
"""
    problem = problem_from_text(spec)
    m, e = problem.controller_model, problem.objective.terminal
    x = ca.SX.sym("x", 2)
    P = np.array(ca.Function("H", [x], [ca.hessian(e(0, x, ca.SX(0, 1), m.p_values), x)[0]])(np.zeros(2))) / 2
    Ad, Bd, *_ = ss.cont2discrete((np.array([[0, 1], [-2, -0.8]]), np.array([[0], [1]]), np.eye(2),
                                   np.zeros((2, 1))), 0.015)
    ref = sl.solve_discrete_are(Ad, Bd, np.diag([100.0, 100.0]), np.array([[10.0]]))
    assert np.max(np.abs(P - ref)) < 1e-6 * np.abs(ref).max()
    assert np.max(np.abs(P - [[8358.1, 1161.7], [1161.7, 2022.9]])) < 0.06
    bad = spec.replace("{var: u, ref: 2, weight: 10}", "{var: u, ref: 2, weight: dare}")
    with pytest.raises(Exception, match="weight dare is for a terminal cost term"):
        problem_from_text(bad)
    with pytest.raises(Exception, match="weight dare needs a reference of x0 that is a number"):
        problem_from_text(spec.replace("ref: [0, 1], weight: dare", "ref: [0, x0], weight: dare"))


def test_the_teacher_asked_in_two_processes_gives_the_same_samples(tmp_path):
    """Eight loops from random starts shared out over two worker processes: the samples are the ones of one
    process, bit for bit, and the law is reused across the two (the number of workers is not in its
    fingerprint)."""
    samples = "{random: 8, box: {x0: [-1, 1], x1: [-1, 1]}, steps: 30, seed: 2, workers: WORKERS}"
    outs = []
    for workers in (1, 2):
        text = LEARNED.replace("SAMPLES", samples.replace("WORKERS", str(workers)))
        (tmp_path / "s.yaml").write_text(text)
        r = cli("run", tmp_path / "s.yaml", "--out", tmp_path / "o", "--no-plots")
        assert r.exit_code == 0, r.output
        outs.append((tmp_path / "o" / "learning" / "law" / "data.csv").read_text())
        assert ("law: reused" in r.output) == (workers == 2), r.output
    assert outs[0] == outs[1] and len(outs[0].splitlines()) == 8 * 30 + 1
    from hilo_cli.loop.problem import load_problem
    from hilo_cli.loop.teacher import sample_teacher

    p = load_problem(tmp_path / "s.yaml")
    ds, info = sample_teacher(p, "law", p.spec.learned["law"])
    assert info["workers"] == 2 and info["samples"] == 240 and info["dropped"] == 0
    rows = list(csv.DictReader(outs[0].splitlines()))
    for col in ("t", "x0", "x1", "u"):  # the two processes' samples, against the one process's data.csv
        assert np.array_equal(ds.columns[col], [float(r[col]) for r in rows]), col


def test_a_law_exported_to_onnx_and_read_back_drives_the_same_loop(tmp_path):
    """hilo train --onnx writes the trained law as ONNX; a spec whose law is that file (no teacher, not trained)
    runs the same closed loop to 1e-12."""
    import shutil

    text = LEARNED.replace("SAMPLES", GOOD_SAMPLES)
    (tmp_path / "s.yaml").write_text(text)
    r = cli("train", tmp_path / "s.yaml", "--out", tmp_path / "o", "--onnx")
    assert r.exit_code == 0, r.output
    r = cli("run", tmp_path / "s.yaml", "--out", tmp_path / "o", "--no-plots")
    assert r.exit_code == 0 and "law: reused" in r.output, r.output
    shutil.copy(tmp_path / "o" / "learning" / "law" / "model.onnx", tmp_path / "law.onnx")
    start = text.index("learned:")
    onnx_text = text[:start] + "learned:\n  law: {type: ann, onnx: law.onnx, inputs: [x0, x1], outputs: [u]}\n" + \
        text[text.index("controller: {type: learned"):]
    (tmp_path / "onnx.yaml").write_text(onnx_text.replace("name: smd", "name: smd_onnx"))
    r = cli("run", tmp_path / "onnx.yaml", "--out", tmp_path / "o2", "--no-plots")
    assert r.exit_code == 0, r.output
    a, b = (np.array([[float(v) for v in row.values()] for row in csv.DictReader(open(tmp_path / d / "trajectory.csv"))
                      if row["u"]]) for d in ("o", "o2"))
    assert a.shape == b.shape and np.max(np.abs(a - b)) < 1e-12


UNDER_KF = SMD_MODEL.replace("  x0: {x0: 10", "  outputs: {y: {expr: x0}}\n  x0: {x0: 10") + """\
LEARNED_AND_CONTROLLER
estimator: {type: kf, x0: {x0: 9, x1: 1}, P0: [1, 1], Q: [1.0e-6, 1.0e-6], R: 1.0e-4}
simulation: {steps: 80, noise: {measurement: {y: 0.01}, seed: 3}}
"""
LQR_TEACHER = "{type: lqr, Q: [100, 100], R: 10}"


def test_compare_runs_the_teacher_under_the_same_estimator_and_asks_it_at_the_estimates(tmp_path):
    """A law learned from an LQR, run under a Kalman filter that measures x0 alone (noisy). The comparison's
    teacher loop is the loop of a spec whose controller is that LQR, under the same filter and noise; its
    inputs along the learned loop are the LQR's (scipy's Riccati equation on the exactly sampled model) at the
    filter's estimates, which the learned law was given."""
    import scipy.linalg as sl

    learned = (f"learned:\n  law:\n    type: ann\n    inputs: [x0, x1]\n    outputs: [u]\n    layers: [8]\n"
               f"    epochs: 30\n    teacher:\n      controller: {LQR_TEACHER}\n"
               f"      samples: {{grid: 5, box: {{x0: [-2, 12], x1: [-6, 6]}}, kind: states}}\n"
               f"controller: {{type: learned, law: law, compare: true}}")
    (tmp_path / "learned.yaml").write_text(UNDER_KF.replace("LEARNED_AND_CONTROLLER", learned))
    (tmp_path / "teacher.yaml").write_text(UNDER_KF.replace("LEARNED_AND_CONTROLLER", f"controller: {LQR_TEACHER}"))
    for name in ("learned", "teacher"):
        r = cli("run", tmp_path / f"{name}.yaml", "--out", tmp_path / name, "--no-plots")
        assert r.exit_code == 0, r.output
    c = json.loads((tmp_path / "learned" / "summary.json").read_text())["comparison"]
    t = json.loads((tmp_path / "teacher" / "summary.json").read_text())
    assert c["teacher_estimator"] == "kf"
    assert c["teacher_closed_loop_cost"] == pytest.approx(t["closed_loop_cost"], rel=1e-12)
    for n in ("x0", "x1"):
        assert c["teacher_final_state"][n] == pytest.approx(t["final_state"][n], rel=1e-12, abs=1e-12)
    # the LQR's gain from scipy, on the model sampled exactly (zero-order hold)
    A, B = np.array([[0.0, 1.0], [-2.0, -0.8]]), np.array([[0.0], [1.0]])
    M = sl.expm(np.block([[A, B], [np.zeros((1, 3))]]) * 0.015)
    Ad, Bd = M[:2, :2], M[:2, 2:]
    Q, R = np.diag([100.0, 100.0]), np.array([[10.0]])
    P = sl.solve_discrete_are(Ad, Bd, Q, R)
    K = np.linalg.solve(R + Bd.T @ P @ Bd, Bd.T @ P @ Ad)
    with open(tmp_path / "learned" / "trajectory.csv") as f:
        rows = [r for r in csv.DictReader(f) if r["u"]]
    est = np.array([[float(r["est_x0"]), float(r["est_x1"])] for r in rows])
    true = np.array([[float(r["x0"]), float(r["x1"])] for r in rows])
    u = np.array([float(r["u"]) for r in rows])
    assert np.abs(est - true).max() > 0.05  # the filter's estimates are not the states
    assert c["max_input_difference"] == pytest.approx(np.abs(-(est @ K.T).ravel() - u).max(), rel=1e-5)
