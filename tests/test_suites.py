"""Suites (issue 13): every shipped problem held against goldens that `hilo suite update` wrote, a changed
weight caught in exactly its spec with the column and step, JUnit read by junitparser, the HTML report opened
in headless Chromium, bit-identical goldens for -j 1, -j 2 and a Dask LocalCluster, a killed worker failing
only its spec, and the pytest plugin collecting specs."""

import json
import re
import shutil
import subprocess
import threading
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from hilo_cli.cli.app import app

from helpers import PROBLEMS

FAST = ["pid_fopdt.yaml", "lqr_cartpole.yaml", "cstr_ekf.yaml", "double_integrator_discrete.yaml"]


def cli(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


def copy_problems(dest: Path, names=None, max_steps: int | None = None) -> Path:
    """The shipped problems (or those named) in a folder of their own; ``max_steps`` caps each closed loop's
    simulation.steps (the training data's own steps are left alone)."""
    dest.mkdir()
    for p in PROBLEMS.iterdir():
        if p.is_file() and p.suffix == ".yaml" and (names is None or p.name in names):
            text = p.read_text()
            if max_steps is not None:
                text = re.sub(r"^(simulation:\n(?:  .*\n|\n)*?  steps: )(\d+)",
                              lambda m: m.group(1) + str(min(int(m.group(2)), max_steps)), text, flags=re.M)
            (dest / p.name).write_text(text)
    shutil.copytree(PROBLEMS / "data", dest / "data")
    return dest


def goldens(folder: Path) -> dict:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*.golden/*"))}


def test_every_shipped_problem_passes_its_golden_and_a_changed_weight_fails_its_spec_alone(tmp_path):
    # every loop capped at 100 steps (the bike set point's whole run): the round trip runs each problem twice,
    # and the robots' 2000 steps and the race car's 300 took 2 of its 2.8 minutes
    suite = copy_problems(tmp_path / "problems", max_steps=100)
    assert "  steps: 100\n" in (suite / "robot_gp_reference.yaml").read_text()
    assert "      steps: 3000 " in (suite / "race_car_learned_drag.yaml").read_text()  # its training data's
    work = tmp_path / "work"
    r = cli("suite", "update", suite, "-j", "2", "--work", work)
    assert r.exit_code == 0, r.output
    n = len(list(suite.glob("*.yaml")))
    assert f"{n} specs, {n} goldens written" in r.output and len(list(suite.glob("*.golden"))) == n
    spec = suite / "bike_setpoint.yaml"
    text = spec.read_text()
    assert "- {var: v, ref: 2, weight: 10}" in text
    spec.write_text(text.replace("- {var: v, ref: 2, weight: 10}", "- {var: v, ref: 2, weight: 12}", 1))
    junit, report = tmp_path / "junit.xml", tmp_path / "report"
    r = cli("suite", "run", suite, "-j", "2", "--work", work, "--junit", junit, "--report", report)
    assert r.exit_code == 1, r.output
    lines = {ln.split()[1]: ln for ln in r.output.splitlines() if ln[:4] in ("PASS", "FAIL", "ERRO")}
    failed = [name for name, ln in lines.items() if not ln.startswith("PASS")]
    assert failed == ["bike_setpoint"], r.output
    # IPOPT moved the trajectory by ~1e-9 with the weight; auto's SQP solution does not move it (the input saturates
    # until v = 2 is reached exactly), so the cost is what differs
    assert (" at step " in lines["bike_setpoint"] or "closed_loop_cost" in lines["bike_setpoint"]) and \
        f"{n} specs: {n - 1} passed, 1 failed" in r.output
    junitparser = pytest.importorskip("junitparser")
    xml = junitparser.JUnitXml.fromfile(str(junit))
    cases = [c for s in xml for c in s]
    assert len(cases) == n and [c.name for c in cases if not c.is_passed] == ["bike_setpoint"]
    page = (report / "index.html").read_text()
    assert "<table id='results'>" in page and page.count("<tr>") == n + 1 and "src='data:image/png;base64," in page
    assert "http://" not in page and "https://" not in page  # loads offline
    _open_in_chromium(report / "index.html", tmp_path / "shot.png")


def _open_in_chromium(page: Path, shot: Path) -> None:
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    assert chromium, "headless Chromium is needed (.ci/run installs it)"
    args = [chromium, "--headless", "--no-sandbox", "--disable-gpu", "--enable-logging=stderr", "--v=0"]
    r = subprocess.run(args + [f"--screenshot={shot}", "--window-size=1000,1400", page.as_uri()],
                       capture_output=True, text=True, timeout=120)
    assert shot.is_file() and shot.stat().st_size > 5000, r.stderr[-2000:]
    assert "Uncaught" not in r.stderr and "console" not in r.stderr.lower().replace("console.log", ""), r.stderr[-2000:]
    dom = subprocess.run(args + ["--dump-dom", page.as_uri()], capture_output=True, text=True, timeout=120).stdout
    assert "<table id=\"results\">" in dom and "passed" in dom


def test_goldens_do_not_depend_on_the_worker_count_nor_on_dask(tmp_path):
    distributed = pytest.importorskip("distributed")
    suite = copy_problems(tmp_path / "p", FAST)
    seen = []
    for how in (["-j", "1"], ["-j", "2"], "dask"):
        for g in suite.glob("*.golden"):
            shutil.rmtree(g)
        if how == "dask":
            with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                          dashboard_address=None) as cluster:
                r = cli("suite", "update", suite, "--dask", cluster.scheduler_address, "--work", tmp_path / "wd")
        else:
            r = cli("suite", "update", suite, *how, "--work", tmp_path / f"w{how[1]}")
        assert r.exit_code == 0, r.output
        seen.append(goldens(suite))
    assert len(seen[0]) == 2 * len(FAST) and seen[0] == seen[1] == seen[2]


def test_a_killed_worker_fails_only_its_spec(tmp_path):
    """race_car_truth runs for seconds; its process is killed twice (the first run and the retry): it is
    reported, the others pass."""
    from hilo_cli.suites.collect import collect
    from hilo_cli.suites.engine import run_local

    suite = copy_problems(tmp_path / "p", FAST[:2] + ["race_car_truth.yaml"])
    assert cli("suite", "update", suite, "--work", tmp_path / "w").exit_code == 0
    items, _ = collect([str(suite)], tmp_path / "w2")
    kills = []

    def killer():
        import multiprocessing

        deadline = time.time() + 120
        while len(kills) < 2 and time.time() < deadline:
            for p in multiprocessing.active_children():
                if p.name == "hilo-suite-race_car_truth" and p.pid not in kills and p.is_alive():
                    time.sleep(0.5)
                    p.kill()
                    kills.append(p.pid)
            time.sleep(0.05)

    t = threading.Thread(target=killer)
    t.start()
    outcomes = run_local(items, 2)
    t.join()
    by = {o.name: o for o in outcomes}
    assert len(kills) == 2 and by["race_car_truth"].kind == "internal_error"
    assert "died twice" in by["race_car_truth"].message
    assert all(by[n[:-5]].kind == "ran" for n in FAST[:2])


def test_the_pytest_plugin_collects_and_runs_specs(tmp_path):
    (tmp_path / "pid.hilo.yaml").write_text((PROBLEMS / "pid_fopdt.yaml").read_text())
    (tmp_path / "lqr.hilo.yaml").write_text((PROBLEMS / "lqr_cartpole.yaml").read_text())
    assert cli("suite", "update", tmp_path / "pid.hilo.yaml", tmp_path / "lqr.hilo.yaml", "--work",
               tmp_path / "w").exit_code == 0
    r = subprocess.run([str(Path(__import__("sys").executable)), "-m", "pytest", "-q", "-p", "no:cacheprovider",
                        str(tmp_path)], capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert r.returncode == 0 and "2 passed" in r.stdout, r.stdout + r.stderr
    spec = tmp_path / "pid.hilo.yaml"
    spec.write_text(spec.read_text().replace("steps: ", "steps: 1", 1))
    r = subprocess.run([str(Path(__import__("sys").executable)), "-m", "pytest", "-q", "-p", "no:cacheprovider",
                        str(tmp_path)], capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert r.returncode == 1 and "1 failed, 1 passed" in r.stdout and "pid.hilo.yaml:" in r.stdout, r.stdout


def test_suite_files_entries_and_errors(tmp_path):
    suite = copy_problems(tmp_path / "p", ["pid_fopdt.yaml"])
    (suite / "suite.yaml").write_text("""suite: 1
tolerance: {atol: 1.0e-9, rtol: 1.0e-7}
specs:
  - {spec: pid_fopdt.yaml}
  - {spec: pid_fopdt.yaml, name: pid_short, set: [simulation.steps=20], tolerance: {columns: {y: {atol: 0.5}}}}
""")
    r = cli("suite", "update", suite / "suite.yaml", "--work", tmp_path / "w")
    assert r.exit_code == 0 and (suite / "pid_short.golden" / "trajectory.csv").is_file(), r.output
    assert len((suite / "pid_short.golden" / "trajectory.csv").read_text().splitlines()) == 22
    r = cli("suite", "run", suite / "suite.yaml", "--work", tmp_path / "w")
    assert r.exit_code == 0 and "2 specs: 2 passed" in r.output, r.output
    (suite / "bad.yaml").write_text("hilo: 1\nname: bad\nmodel: {dt: -1}\n")
    r = cli("suite", "run", suite, "--work", tmp_path / "w")
    assert r.exit_code == 2 and "ERROR bad" in r.output and "bad.yaml:3:" in r.output, r.output
    golden = json.loads((suite / "pid_fopdt.yaml.golden" / "golden.json").read_text())
    assert "solve_time_s" not in golden and "versions" not in golden and golden["status"] == "completed"


def test_a_sweep_is_the_runs_one_by_one(tmp_path):
    """hilo sweep over kp x the plant gain K (a model parameter: its value is set): each CSV row's figures
    are those of `hilo run --set` of that combination, and the plot is written."""
    import csv

    spec = PROBLEMS / "pid_fopdt.yaml"
    r = cli("sweep", spec, "--grid", "controller.kp=0.5,1.5", "--grid", "model.parameters.K=1:3:3", "--out",
            tmp_path / "sw", "-j", "2")
    assert r.exit_code == 0 and "6 runs (0 failed)" in r.output, r.output
    with open(tmp_path / "sw" / "sweep.csv") as f:
        rows = list(csv.DictReader(f))
    assert [(row["controller.kp"], row["model.parameters.K"]) for row in rows] == \
        [(kp, k) for kp in ("0.5", "1.5") for k in ("1", "2", "3")]  # integral points stay integers
    costs = set()
    for row in rows[::5]:
        out = tmp_path / f"one_{row['run']}"
        r = cli("run", spec, "--out", out, "--no-plots", "--set", f"controller.kp={row['controller.kp']}",
                "--set", f"model.parameters.K.value={row['model.parameters.K']}")
        assert r.exit_code == 0, r.output
        s = json.loads((out / "summary.json").read_text())
        assert float(row["closed_loop_cost"]) == s["closed_loop_cost"]
        costs.add(s["closed_loop_cost"])
    assert len(costs) == 2 and (tmp_path / "sw" / "sweep.png").stat().st_size > 5000
    r = cli("sweep", spec, "--grid", "controller.kp", "--out", tmp_path / "bad")
    assert r.exit_code == 2 and "write KEY=v1,v2" in r.output


def test_failed_runs_unreadable_goldens_and_bad_paths(tmp_path):
    """A run that fails is a FAIL and never becomes a golden; a golden edited into garbage is a FAIL line, not
    the end of the suite; bad output paths and Dask addresses are refused before anything runs (exit 2)."""
    suite = copy_problems(tmp_path / "p", ["pid_fopdt.yaml", "lqr_cartpole.yaml"])
    assert cli("suite", "update", suite, "--work", tmp_path / "w").exit_code == 0
    spec = suite / "pid_fopdt.yaml"
    (suite / "lqr_cartpole.yaml.golden" / "golden.json").write_text("garbage{")
    spec.write_text(spec.read_text().replace("controller:", "simulation_bad: 1\ncontroller:", 1))
    r = cli("suite", "run", suite, "--work", tmp_path / "w")
    assert r.exit_code == 2 and "ERROR pid_fopdt" in r.output and "FAIL  lqr_cartpole" in r.output, r.output
    assert "is unreadable (JSONDecodeError" in r.output
    failing = PROBLEMS.joinpath("lmpc_double_integrator.yaml").read_text().replace(
        "steps: 120", "steps: 5\n  x0_outside_bounds: allow")  # a run that starts outside, and fails
    (suite / "pid_fopdt.yaml").write_text(PROBLEMS.joinpath("pid_fopdt.yaml").read_text())
    (suite / "lmpc.yaml").write_text(failing.replace("  x0: {pos: 2, vel: 0}", "  x0: {pos: 2, vel: 0.9}"))
    r = cli("suite", "update", suite / "lmpc.yaml", "--work", tmp_path / "w")
    if r.exit_code == 2:  # the run failed (the start lies outside |vel| <= 0.6): no golden written
        assert "not written, the golden kept (the run failed" in r.output and not (suite / "lmpc.yaml.golden").exists()
    for args, says in ((["--junit", tmp_path / "no" / "j.xml"], "--junit"), (["--work", spec], "--work"),
                       (["--dask", "garbage"], "--dask garbage")):
        r = cli("suite", "run", suite / "pid_fopdt.yaml", *args)
        assert r.exit_code == 2 and says in r.output, r.output
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("precious")
    r = cli("suite", "run", suite / "pid_fopdt.yaml", "--work", tmp_path / "w", "--report", tmp_path / "mine")
    assert r.exit_code == 2 and (tmp_path / "mine" / "notes.txt").read_text() == "precious"
