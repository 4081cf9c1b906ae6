"""Estimation on data (issue 11): inputs held from a table (simulation.inputs: {file: ...}), `hilo estimate --data`
on a recorded log, and NEES, NIS and the estimator's time per step in summary.json. Every number is held against
an independent reference: the exact solution of a linear ODE under held inputs, filterpy's EKF, a Kalman filter
written here in numpy, scipy's chi-square quantiles."""

import json
import re
import shutil

import numpy as np
import pytest
from scipy.stats import chi2
from typer.testing import CliRunner

from hilo_cli.cli.app import app

from helpers import PROBLEMS, table

filterpy_kalman = pytest.importorskip("filterpy.kalman")


def cli(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


def write_csv(path, columns: dict, rows: int | None = None):
    names = list(columns)
    n = rows if rows is not None else len(columns[names[0]])
    lines = [",".join(names)] + [",".join(repr(float(columns[c][k])) for c in names) for k in range(n)]
    path.write_text("\n".join(lines) + "\n")


def one_line_error(r, file_pattern: str, message: str):
    lines = r.output.strip().splitlines()
    assert r.exit_code == 2 and len(lines) == 1 and "Traceback" not in r.output, r.output
    assert re.match(rf"error: {file_pattern}: ", lines[0]) and message in lines[0], lines[0]
    return lines[0]


# --- 1. inputs from a table -------------------------------------------------------------------------------------

HELD = """hilo: 1
name: held
model:
  dt: 0.1
  states: {x1: {}, x2: {}}
  inputs: {u1: {}, u2: {}}
  equations: |
    dx1/dt = -x1 + u1
    dx2/dt = -2*x2 + u2
  x0: {x1: 0.5, x2: -0.2}
simulation:
  steps: 15
  inputs: {file: data/u.csv}
"""
T_ROWS = [0.0, 0.25, 0.3, 0.7, 0.9, 1.4]  # off the samples, on them (0.3 = 3 * 0.1 only up to rounding), the end
U1 = [1.0, -0.5, 0.25, 2.0, 0.0, 0.3]
U2 = [0.0, 1.0, -3.0, 1.0, -1.0, 4.0]


def held_spec(tmp_path, t=T_ROWS, cols=None, text=HELD):
    (tmp_path / "data").mkdir(exist_ok=True)
    write_csv(tmp_path / "data" / "u.csv", cols or {"t": t, "u1": U1[:len(t)], "u2": U2[:len(t)]})
    (tmp_path / "s.yaml").write_text(text)
    return tmp_path / "s.yaml"


def test_inputs_from_a_table_are_held_from_each_rows_t_to_the_next(tmp_path):
    r = cli("run", held_spec(tmp_path), "--out", tmp_path / "o", "--no-plots")
    assert r.exit_code == 0, r.output
    tr = table(tmp_path / "o" / "trajectory.csv")
    tk = 0.1 * np.arange(15)
    # zero-order hold, written here: the last row at or before each sampling instant
    i = np.array([max(j for j, tj in enumerate(T_ROWS) if tj <= k / 10 + 1e-12) for k in range(15)])
    assert np.array_equal(tr["u1"][:-1], np.array(U1)[i]) and np.array_equal(tr["u2"][:-1], np.array(U2)[i])
    assert tr["u1"][2] == 1.0 and tr["u1"][3] == 0.25  # the row at 0.3 holds from the sample at 0.3 on
    assert -0.5 not in tr["u1"]  # the row at 0.25 held only until 0.3: no sample saw it
    # the exact solution of dx/dt = -a x + u under a held u: x+ = e^(-a dt) x + (1 - e^(-a dt)) u / a
    x = np.array([0.5, -0.2])
    a = np.array([1.0, 2.0])
    for k in range(15):
        u = np.array([tr["u1"][k], tr["u2"][k]])
        x = np.exp(-a * 0.1) * x + (1 - np.exp(-a * 0.1)) * u / a
        assert np.allclose([tr["x1"][k + 1], tr["x2"][k + 1]], x, rtol=0, atol=1e-8)
    assert np.isclose(tk[-1], tr["t"][-2])


def test_a_table_that_ends_at_the_last_sampling_instant_is_enough(tmp_path):
    """The loop reads the inputs at t_0 .. t_{steps-1}: a table up to the last of them holds over the last
    interval; one sample short is refused (below)."""
    r = cli("run", held_spec(tmp_path, t=[0.0, 0.5, 1.4]), "--out", tmp_path / "o", "--no-plots")
    assert r.exit_code == 0, r.output
    tr = table(tmp_path / "o" / "trajectory.csv")
    assert np.array_equal(tr["u1"][:-1], [U1[0]] * 5 + [U1[1]] * 9 + [U1[2]])


BAD_TABLES = [
    ({"t": T_ROWS, "u1": U1}, "data/u.csv: no column for the input 'u2'"),
    ({"t": T_ROWS, "u1": U1, "u2": U2, "u3": U2}, "data/u.csv: the column 'u3' is not an input of the model"),
    ({"time": T_ROWS, "u1": U1, "u2": U2}, "data/u.csv: no column t"),
    ({"t": [0.0, 0.25, 0.25, 0.7, 0.9, 1.4], "u1": U1, "u2": U2},
     "data/u.csv: line 4: t is not increasing (0.25 after 0.25)"),
    ({"t": [0.0, 0.5, 0.4, 0.7, 0.9, 1.4], "u1": U1, "u2": U2}, "data/u.csv: line 4: t is not increasing"),
    ({"t": [0.0, 0.25, 0.3, 0.7, 0.9, 1.3], "u1": U1, "u2": U2},
     "data/u.csv: the table ends at t = 1.3, before the run's last sampling instant t = 1.4 (15 steps of 0.1)"),
    ({"t": [0.05, 0.25, 0.3, 0.7, 0.9, 1.4], "u1": U1, "u2": U2},
     "data/u.csv: the table starts at t = 0.05, after the run's start"),
]


@pytest.mark.parametrize("cols, message", BAD_TABLES, ids=[m for _, m in BAD_TABLES])
def test_bad_input_tables_are_one_line_at_the_file_name(tmp_path, cols, message):
    spec = held_spec(tmp_path, cols=cols)
    for command in ("validate", "run"):
        r = cli(command, spec, *([] if command == "validate" else ["--out", tmp_path / "o"]))
        one_line_error(r, r".*s\.yaml:13:18", "simulation.inputs.file: " + message)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("text, message", [
    (HELD.replace("data/u.csv", "../u.csv"), "simulation.inputs.file: '../u.csv' points outside the spec's folder"),
    (HELD.replace("data/u.csv", "data/v.csv"), "simulation.inputs.file: data file 'data/v.csv' not found"),
    (HELD.replace("{file: data/u.csv}", "{file: data/u.csv, u1: 1}"),
     "simulation.inputs.file: 'file' is not an input of the model (hint: a table of inputs is the mapping"),
    (HELD + "controller: {type: pid, input: u1, measure: x1, setpoint: 0, kp: 1}\n",
     "simulation.inputs: simulation.inputs are for a loop without a controller"),
])
def test_bad_input_table_settings(tmp_path, text, message):
    one_line_error(cli("validate", held_spec(tmp_path, text=text)), r".*s\.yaml:\d+:\d+", message)


# --- 2. hilo estimate on recorded data ----------------------------------------------------------------------


def simulated_log(tmp_path, problem="cstr_ekf", truth=True):
    """problems/<problem>.yaml run by hilo, its trajectory.csv turned into a log: t, u, the measurement (meas_y,
    as column y) and the true states, one row per step (the last row of trajectory.csv has no measurement)."""
    shutil.copy(PROBLEMS / f"{problem}.yaml", tmp_path / "s.yaml")
    r = cli("run", tmp_path / "s.yaml", "--out", tmp_path / "run", "--no-plots")
    assert r.exit_code == 0, r.output
    tr = table(tmp_path / "run" / "trajectory.csv")
    cols = {"t": tr["t"], "u": tr["u"], "y": tr["meas_y"], **({"x1": tr["x1"], "x2": tr["x2"]} if truth else {})}
    write_csv(tmp_path / "log.csv", cols, rows=len(tr["t"]) - 1)
    return tr


def ekf_reference(tr, steps):
    """filterpy's EKF on the recorded measurements, with the step and Jacobians of the CSTR from hilo's own
    EstimationSystem (as tests/test_estimation_loop.py does): per step its estimate, covariance, innovation and S."""
    from hilo_cli.estimation.system import EstimationSystem
    from hilo_cli.loop.problem import load_problem

    system = EstimationSystem(load_problem(PROBLEMS / "cstr_ekf.yaml").model)
    p = system.model.p_values
    ref = filterpy_kalman.ExtendedKalmanFilter(dim_x=2, dim_z=1)
    ref.x, ref.P, ref.Q, ref.R = np.zeros(2), np.diag([0.25, 0.25]), np.diag([1e-6, 1e-7]), np.array([[1e-4]])
    out = []
    for k in range(steps):
        ref.update(np.array([tr["meas_y"][k]]), lambda x: np.array(system.H(x, [0.0], p, 0.0)),
                   lambda x: np.array(system.h(x, [0.0], p, 0.0)).ravel())
        out.append((ref.x.copy(), ref.P.copy(), np.ravel(ref.y).copy(), np.atleast_2d(ref.S).copy()))
        u = [tr["u"][k]]
        ref.F = np.array(system.A(ref.x, u, p, 0.0))
        ref.predict_x = lambda _u, u=u: setattr(ref, "x", np.array(system.f(ref.x, u, p, 0.0)).ravel())
        ref.predict()
    return out


def test_estimate_on_a_simulated_log_is_the_closed_loop_and_filterpys_ekf(tmp_path):
    tr = simulated_log(tmp_path)
    steps = len(tr["t"]) - 1
    r = cli("estimate", tmp_path / "s.yaml", "--data", tmp_path / "log.csv", "--out", tmp_path / "est")
    assert r.exit_code == 0, r.output
    assert "cstr_ekf: 200 rows with ekf" in r.output
    es = table(tmp_path / "est" / "estimates.csv")
    assert len(es["t"]) == steps and np.array_equal(es["meas_y"], tr["meas_y"][:-1])
    for col in ("est_x1", "est_x2", "std_x1", "std_x2", "nees", "nis"):  # what the closed loop computed
        assert np.array_equal(es[col], tr[col][:-1]), col  # the same operations: bit-equal
    ref = ekf_reference(tr, steps)
    for k, (x, P, v, S) in enumerate(ref):
        assert np.allclose([es["est_x1"][k], es["est_x2"][k]], x, rtol=0, atol=1e-10)
        assert np.allclose([es["std_x1"][k], es["std_x2"][k]], np.sqrt(np.diag(P)), rtol=0, atol=1e-10)
        e = x - np.array([tr["x1"][k], tr["x2"][k]])
        assert np.isclose(es["nees"][k], e @ np.linalg.solve(P, e), rtol=1e-6, atol=1e-12)
        assert np.isclose(es["nis"][k], v @ np.linalg.solve(S, v), rtol=1e-6, atol=1e-12)
    s = json.loads((tmp_path / "est" / "summary.json").read_text())
    assert s["status"] == "completed" and s["rows_estimated"] == steps and s["truth"] is True
    loop = json.loads((tmp_path / "run" / "summary.json").read_text())["estimation"]
    for key in ("rms_error", "max_error", "inside_3_sigma"):
        for state in ("x1", "x2"):
            assert np.isclose(s["estimation"][key][state], loop[key][state], rtol=1e-10, atol=0)
    E = np.column_stack([es["est_x1"] - tr["x1"][:-1], es["est_x2"] - tr["x2"][:-1]])
    assert np.allclose([s["estimation"]["rms_error"][x] for x in ("x1", "x2")], np.sqrt(np.mean(E ** 2, axis=0)))
    t = s["estimation"]["time_per_step_s"]
    assert 0 < t["median"] <= t["max"] < 0.05 and t["total"] >= t["max"]
    png = tmp_path / "est" / "plots" / "estimates.png"
    assert s["plots"] == ["plots/estimates.png"] and s["plot_error"] is None
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000


@pytest.mark.parametrize("problem", ["cstr_ukf", "cstr_pf"])
def test_estimate_repeats_the_closed_loop_of_the_other_estimators(tmp_path, problem):
    """The UKF (filterpy's in tests/test_estimation_loop.py) and the seeded particle filter draw the same numbers
    in the same order over the log as in the loop."""
    tr = simulated_log(tmp_path, problem, truth=False)
    r = cli("estimate", tmp_path / "s.yaml", "--data", tmp_path / "log.csv", "--out", tmp_path / "est", "-q")
    assert r.exit_code == 0 and r.output == "", r.output
    es = table(tmp_path / "est" / "estimates.csv")
    for col in ("est_x1", "est_x2", "std_x1", "std_x2") + (("pf_ess",) if problem == "cstr_pf" else ("nis",)):
        assert np.array_equal(es[col], tr[col][:-1]), col  # the same operations: bit-equal
    s = json.loads((tmp_path / "est" / "summary.json").read_text())
    assert s["truth"] is False and "rms_error" not in s["estimation"]
    assert (s["estimation"]["nis"] is None) == (problem == "cstr_pf")


def bad_log(tmp_path, how):
    tr = simulated_log(tmp_path)
    cols = {"t": tr["t"], "u": tr["u"], "y": tr["meas_y"], "x1": tr["x1"], "x2": tr["x2"]}
    write_csv(tmp_path / "log.csv", cols, rows=20)
    lines = (tmp_path / "log.csv").read_text().splitlines()
    lines = how(lines)
    (tmp_path / "bad.csv").write_text("\n".join(lines) + "\n")
    return tmp_path / "bad.csv"


def _cell(lines, row, col, text):
    cells = lines[row].split(",")
    cells[col] = text
    lines[row] = ",".join(cells)
    return lines


BAD_LOGS = [  # (how the log is spoilt, file:line:column, message)
    (lambda L: [L[0].replace("t,u,y", "t,v,y")] + L[1:], "1:1", "no column 'u' (an input of the model)"),
    (lambda L: [L[0].replace("t,u,y", "t,u,w")] + L[1:], "1:1", "no column 'y' (a measured output)"),
    (lambda L: _cell(L, 5, 2, "abc"), "6:{col}", "'abc' is not a number (column y)"),
    (lambda L: _cell(L, 5, 2, ""), "6:{col}", "'' is not a number (column y)"),
    (lambda L: _cell(L, 5, 2, "nan"), "6:{col}", "nan is not a finite number (column y)"),
    (lambda L: L[:7] + L[8:], "8:1", "t goes from 0.5 to 0.7 (a step of 0.2); the rows are the model's dt = 0.1"),
    (lambda L: _cell(L, 3, 0, "0.25"), "4:1", "t goes from 0.1 to 0.25"),
    (lambda L: [L[0] + ",extra"] + L[1:], "2:{end}", "5 values for 6 columns"),
    (lambda L: [L[0].replace(",x2", "")] + [r.rsplit(",", 1)[0] for r in L[1:]], "1:1",
     "the log has columns for the states x1 but not x2"),
    (lambda L: [L[0].replace("x2", "x1")] + L[1:], "1:{dup}", "the header names the column 'x1' twice"),
]


@pytest.mark.parametrize("how, where, message", BAD_LOGS, ids=[m for _, _, m in BAD_LOGS])
def test_a_bad_log_is_one_line_at_its_line_and_column(tmp_path, how, where, message):
    path = bad_log(tmp_path, how)
    lines = path.read_text().splitlines()
    row = int(where.split(":")[0]) - 1
    cells = lines[row].split(",")
    col = {"col": 1 + sum(len(c) + 1 for c in cells[:2]), "end": 1 + sum(len(c) + 1 for c in cells[:4]),
           "dup": 1 + sum(len(c) + 1 for c in cells[:4])}
    r = cli("estimate", tmp_path / "s.yaml", "--data", path, "--out", tmp_path / "est")
    one_line_error(r, re.escape(f"{path}:{where.format(**col)}"), message)
    assert not (tmp_path / "est").exists()


def test_a_log_outside_the_specs_folder_or_missing_or_without_an_estimator(tmp_path):
    simulated_log(tmp_path)
    (tmp_path / "sub").mkdir()
    shutil.copy(tmp_path / "s.yaml", tmp_path / "sub" / "s.yaml")
    r = cli("estimate", tmp_path / "sub" / "s.yaml", "--data", tmp_path / "log.csv", "--out", tmp_path / "est")
    one_line_error(r, re.escape(f"--data {tmp_path / 'log.csv'}"), "points outside the spec's folder")
    r = cli("estimate", tmp_path / "s.yaml", "--data", tmp_path / "nope.csv", "--out", tmp_path / "est")
    one_line_error(r, re.escape(f"--data {tmp_path / 'nope.csv'}"), "data file")
    (tmp_path / "plain.yaml").write_text((tmp_path / "s.yaml").read_text().split("estimator:")[0])
    r = cli("estimate", tmp_path / "plain.yaml", "--data", tmp_path / "log.csv", "--out", tmp_path / "est")
    one_line_error(r, r".*plain\.yaml:\d+:\d+", "hilo estimate needs an estimator section")
    assert not (tmp_path / "est").exists()


# --- 3. NEES and NIS in summary.json ------------------------------------------------------------------------

A = np.array([[0.5, 0.1], [-0.1, 0.3]])  # fast: the estimation errors of steps apart are nearly independent
B = np.array([0.0, 0.1])
Q = np.diag([1e-4, 4e-4])
R = 2.5e-3
LINEAR = f"""hilo: 1
name: lg
model:
  time: discrete
  dt: 0.1
  states: {{x1: {{}}, x2: {{}}}}
  inputs: {{u: {{}}}}
  equations: |
    x1(k+1) = {A[0, 0]}*x1 + {A[0, 1]}*x2
    x2(k+1) = {A[1, 0]}*x1 + {A[1, 1]}*x2 + {B[1]}*u
  outputs: {{y: {{expr: x1}}}}
  x0: {{x1: 1, x2: 0}}
estimator:
  type: kf
  x0: {{x1: 1.05, x2: -0.08}}
  P0: [0.01, 0.01]
  Q: [{Q[0, 0]}, {Q[1, 1]}]
  R: {R}
simulation:
  steps: 400
  inputs: {{u: "sin(t)"}}
  noise: {{process: {{x1: {np.sqrt(Q[0, 0])}, x2: {np.sqrt(Q[1, 1])}}}, measurement: {{y: {np.sqrt(R)}}}, seed: SEED}}
"""


def kalman_reference(tr, steps):
    """The linear Kalman filter in numpy (Joseph's form), on the loop's measurements and inputs: per step NEES
    against the recorded truth and NIS."""
    x, P = np.array([1.05, -0.08]), np.diag([0.01, 0.01])
    H = np.array([[1.0, 0.0]])
    nees, nis = [], []
    for k in range(steps):
        S = H @ P @ H.T + R
        K = P @ H.T / S
        v = tr["meas_y"][k] - x[0]
        x = x + (K * v).ravel()
        I_KH = np.eye(2) - K @ H
        P = I_KH @ P @ I_KH.T + R * K @ K.T
        e = x - np.array([tr["x1"][k], tr["x2"][k]])
        nees.append(e @ np.linalg.solve(P, e))
        nis.append(v * v / S[0, 0])
        x = A @ x + B * tr["u"][k]
        P = A @ P @ A.T + Q
    return np.array(nees), np.array(nis)


def test_nees_and_nis_of_a_consistent_linear_gaussian_filter(tmp_path):
    """With the plant's noise the filter's Q and R, the per-step NEES and NIS are the numpy filter's, their
    averages in summary.json are the averages of the trajectory's columns and the bounds scipy's chi-square
    quantiles."""
    (tmp_path / "s.yaml").write_text(LINEAR.replace("SEED", "0"))
    r = cli("run", tmp_path / "s.yaml", "--out", tmp_path / "o", "--no-plots")
    assert r.exit_code == 0, r.output
    tr = table(tmp_path / "o" / "trajectory.csv")
    steps = len(tr["t"]) - 1
    nees, nis = kalman_reference(tr, steps)
    assert np.allclose(tr["nees"][:-1], nees, rtol=1e-8) and np.allclose(tr["nis"][:-1], nis, rtol=1e-8)
    s = json.loads((tmp_path / "o" / "summary.json").read_text())["estimation"]
    for key, values, dof in (("nees", tr["nees"][:-1], 2), ("nis", tr["nis"][:-1], 1)):
        band = s[key]
        assert band["steps"] == steps and band["dof"] == dof
        assert np.isclose(band["average"], np.mean(values), rtol=1e-12)
        assert np.isclose(band["lower_95"], chi2.ppf(0.025, steps * dof) / steps, rtol=1e-12)
        assert np.isclose(band["upper_95"], chi2.ppf(0.975, steps * dof) / steps, rtol=1e-12)
        assert band["inside_95"] == (band["lower_95"] <= band["average"] <= band["upper_95"])


def test_a_consistent_filters_averages_fall_inside_the_bounds():
    """Over 20 seeds of the plant's noise the NEES and NIS averages of the right filter fall inside their 95%
    bounds (at least 17 times each: the steps' values are only nearly independent)."""
    from hilo_cli.loop.closed_loop import run_closed_loop
    from hilo_cli.output.results import summary

    from helpers import problem_from_text

    inside = {"nees": 0, "nis": 0}
    averages = []
    for seed in range(20):
        problem = problem_from_text(LINEAR.replace("SEED", str(seed)))
        s = summary(problem, run_closed_loop(problem))["estimation"]
        averages.append(s["nees"]["average"])
        for key in inside:
            inside[key] += s[key]["lower_95"] <= s[key]["average"] <= s[key]["upper_95"]
    assert inside["nees"] >= 17 and inside["nis"] >= 17, inside
    assert abs(np.mean(averages) - 2) < 0.05  # E[NEES] = n


def test_an_overconfident_filter_falls_outside_the_nees_bounds(tmp_path):
    """Q 100 times too small: the filter trusts its model too much, and its NEES average is far above the upper
    bound (the check can fail)."""
    text = LINEAR.replace("SEED", "0").replace(f"Q: [{Q[0, 0]}, {Q[1, 1]}]", f"Q: [{Q[0, 0] / 100}, {Q[1, 1] / 100}]")
    (tmp_path / "s.yaml").write_text(text)
    assert cli("run", tmp_path / "s.yaml", "--out", tmp_path / "o", "--no-plots").exit_code == 0
    s = json.loads((tmp_path / "o" / "summary.json").read_text())["estimation"]
    assert s["nees"]["average"] > 2 * s["nees"]["upper_95"] and s["nees"]["inside_95"] is False


def test_the_particle_filter_has_nees_but_no_nis(tmp_path):
    r = cli("run", PROBLEMS / "cstr_pf.yaml", "--out", tmp_path / "o", "--no-plots")
    assert r.exit_code == 0, r.output
    tr = table(tmp_path / "o" / "trajectory.csv")
    s = json.loads((tmp_path / "o" / "summary.json").read_text())["estimation"]
    assert "nis" not in tr and s["nis"] is None
    assert np.isclose(s["nees"]["average"], np.nanmean(tr["nees"]), rtol=1e-12)
    t = s["time_per_step_s"]
    assert 0 < t["median"] <= t["max"]
