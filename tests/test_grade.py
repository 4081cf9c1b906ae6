"""`hilo grade`: the example assignments score as designed, each criterion recomputed here from a closed loop
of the merged spec (merged and measured by this file's own code); fixed keys are refused by path and position;
hilo's own errors reach the feedback; -j 2 writes the same files as -j 1; and the sandbox holds against hostile
submissions, each zero points with a message while the others are graded as usual."""

import csv
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from hilo_cli.cli.app import app
from hilo_cli.loop.closed_loop import run_closed_loop
from hilo_cli.loop.problem import load_problem

from helpers import PROBLEMS, ROOT

ASSIGNMENTS = PROBLEMS / "assignments"
EXPECTED = {  # as designed (docs/classroom.md): status and total
    "bike_nmpc": {"good_tuned": ("graded", 10), "good_full_copy": ("graded", 10), "partial_sluggish": ("graded", 6),
                  "partial_short_horizon": ("graded", 3), "bad_fixed_key": ("refused", 0),
                  "bad_unknown_variable": ("spec_error", 0), "bad_solver_library": ("spec_error", 0)},
    "cartpole_lqr": {"good_balanced": ("graded", 10), "good_heavy_weights": ("graded", 10),
                     "partial_aggressive": ("graded", 6), "partial_base_copy": ("graded", 8), "weak": ("graded", 2),
                     "bad_fixed_key": ("refused", 0), "bad_wrong_size": ("spec_error", 0)},
}


def grade(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "hilo_cli", "grade", *map(str, args)], capture_output=True,
                          text=True, cwd=ROOT, timeout=timeout)


def scores(out: Path) -> dict:
    return {r["student"]: r for r in csv.DictReader(open(out / "scores.csv"))}


@pytest.fixture(scope="module")
def graded(tmp_path_factory):
    out = {}
    for name in EXPECTED:
        d = tmp_path_factory.mktemp(name) / "grades"
        r = grade(f"problems/assignments/{name}/assignment.yaml", f"problems/assignments/{name}/submissions",
                  "--out", d, "--format", "gradescope")
        assert r.returncode == 0, r.stderr
        out[name] = d
    return out


def test_the_examples_score_as_designed(graded):
    for name, expected in EXPECTED.items():
        got = {s: (r["status"], float(r["total"])) for s, r in scores(graded[name]).items()}
        assert got == expected, name


# --- an independent evaluation: merge, run, measure ---------------------------------------------------------------

def reference_loop(name: str, student: str, folder: Path) -> dict:
    """The submission's open keys laid over the base spec by plain dictionaries, run by hilo's loop; columns."""
    a = yaml.safe_load((ASSIGNMENTS / name / "assignment.yaml").read_text())["assignment"]
    base = yaml.safe_load((ASSIGNMENTS / name / a["spec"]).read_text())
    sub = yaml.safe_load((ASSIGNMENTS / name / "submissions" / f"{student}.yaml").read_text())
    for key in a["open"]:
        section, field = key.split(".")
        if field in sub.get(section, {}):
            base[section][field] = sub[section][field]
    spec = folder / f"{name}-{student}.json"
    spec.write_text(json.dumps(base))
    p = load_problem(spec)
    res = run_closed_loop(p)
    cols = {"t": res.t}
    cols.update({n: res.X[:, i] for i, n in enumerate(p.model.states)})
    cols.update({n: res.U[:, i] for i, n in enumerate(p.model.inputs)})
    violation = 0.0  # the inputs' bounds (the examples bound nothing else)
    for i, v in enumerate(p.spec.model.inputs.values()):
        for gap in ([v.min - res.U[:, i]] if v.min is not None else []) + \
                ([res.U[:, i] - v.max] if v.max is not None else []):
            violation = max(violation, float(np.max(gap)))
    return {"cols": cols, "failures": sum(not i.success for i in res.infos), "violation": violation}


def settles(t, x, ref, band):
    """The first t from which |x - ref| <= band to the end, by a backward scan (inf if the end is outside)."""
    k = len(x)
    while k > 0 and abs(x[k - 1] - ref) <= band:
        k -= 1
    return np.inf if k == len(x) else t[k]


def measured(c: dict, run: dict) -> float:
    cols = run["cols"]
    kind = c["criterion"]
    if kind == "solver_failures":
        return run["failures"]
    if kind == "max_constraint_violation":
        return run["violation"]
    if kind == "quadratic_cost":  # the stage rows 0..N-1; inputs have N values, states N + 1
        n = len(cols["t"]) - 1
        return sum(w * np.sum((cols[v][:n] - c.get("refs", {}).get(v, 0.0)) ** 2) for v, w in c["weights"].items())
    x = cols[c["var"]]
    if kind == "settling_time":
        return settles(cols["t"], x, c["ref"], c["within"])
    if kind == "max_abs":
        return float(np.max(np.abs(x - c.get("ref", 0.0))))
    assert kind == "tracking_error" and c["metric"] == "final"
    return abs(x[-1] - c["ref"])


def holds(c: dict, v: float) -> bool:
    if "by" in c:
        return v <= c["by"]
    how, bound = next((k, c[k]) for k in ("below", "at_most", "above", "at_least") if k in c)
    return {"below": v < bound, "at_most": v <= bound, "above": v > bound, "at_least": v >= bound}[how]


GRADED = [(n, s) for n, e in EXPECTED.items() for s, (status, _) in e.items() if status == "graded"]


@pytest.mark.parametrize("name,student", GRADED, ids=[f"{n}-{s}" for n, s in GRADED])
def test_each_criterion_matches_an_independent_measurement(graded, name, student, tmp_path):
    rubric = yaml.safe_load((ASSIGNMENTS / name / "assignment.yaml").read_text())["assignment"]["rubric"]
    run = reference_loop(name, student, tmp_path)
    row = scores(graded[name])[student]
    text = (graded[name] / "feedback" / f"{student}.md").read_text()
    results = json.loads((graded[name] / "gradescope" / student / "results.json").read_text())["tests"]
    total = 0.0
    for c, test in zip(rubric, results):
        label = c.get("name") or (f"{c['criterion']}_{c['var']}" if "var" in c else c["criterion"])
        v = measured(c, run)
        points = c["points"] if holds(c, v) else 0
        total += points
        assert float(row[label]) == points and test["name"] == label and test["score"] == points, (label, v)
        assert test["visibility"] == ("after_due_date" if c.get("hidden") else "visible")
        shown = re.search(r"is (never|[-0-9.e+]+)[ ;]", test["output"]).group(1)
        assert (v == np.inf) if shown == "never" else np.isclose(float(shown), v, rtol=1e-5, atol=1e-12), (label, v)
        if not c.get("hidden"):  # the feedback file says the same, with the bound
            assert f"`{label}` ({points:g} of {c['points']:g})" in text and test["output"].split(": ", 1)[1] in text
    assert float(row["total"]) == total


def test_the_quadratic_cost_of_the_base_weights_is_the_closed_loop_cost(graded, tmp_path):
    """The cart-pole's grading cost has the base's Q and R: for the unchanged base it is summary.json's cost."""
    summ = json.loads((graded["cartpole_lqr"] / "gradescope" / "partial_base_copy" / "results.json").read_text())
    cost = next(t for t in summ["tests"] if t["name"] == "cost")
    r = CliRunner().invoke(app, ["run", str(PROBLEMS / "lqr_cartpole.yaml"), "--out", str(tmp_path / "lqr"),
                                 "--no-plots", "--quiet"])
    assert r.exit_code == 0, r.output
    ref = json.loads((tmp_path / "lqr" / "summary.json").read_text())["closed_loop_cost"]
    assert np.isclose(float(re.search(r"is ([-0-9.e+]+);", cost["output"]).group(1)), ref, rtol=1e-6)


def position(path: Path, line_text: str, word: str) -> str:
    """file:line:column of ``word`` on the line that starts with ``line_text``, found in the file's text."""
    lines = path.read_text().splitlines()
    i = next(k for k, ln in enumerate(lines) if ln.startswith(line_text))
    return f"{path.relative_to(ROOT)}:{i + 1}:{lines[i].index(word) + 1}"


def test_a_fixed_key_edit_is_refused_by_key_path_and_position(graded):
    bike = ASSIGNMENTS / "bike_nmpc" / "submissions" / "bad_fixed_key.yaml"
    text = (graded["bike_nmpc"] / "feedback" / "bad_fixed_key.md").read_text()
    assert f"{position(bike, '    a: {', 'min')}: model.inputs.a.min: fixed by the assignment" in text
    assert f"{position(bike, '    a: {', 'max')}: model.inputs.a.max: fixed by the assignment" in text
    assert f"{position(bike, '  steps', 'steps')}: simulation.steps: fixed by the assignment" in text
    cart = ASSIGNMENTS / "cartpole_lqr" / "submissions" / "bad_fixed_key.yaml"
    text = (graded["cartpole_lqr"] / "feedback" / "bad_fixed_key.md").read_text()
    assert f"{position(cart, '    m:', 'm')}: model.parameters.m: fixed by the assignment" in text
    assert "Not graded: it changes what the assignment fixes" in text and "**0 of 9 points**" in text
    assert "controller.Q" in text  # the open keys in the hint


def test_a_spec_error_is_hilos_own_message_at_the_submissions_line(graded, tmp_path):
    sub = ASSIGNMENTS / "bike_nmpc" / "submissions" / "bad_unknown_variable.yaml"
    text = (graded["bike_nmpc"] / "feedback" / "bad_unknown_variable.md").read_text()
    r = CliRunner().invoke(app, ["validate", str(PROBLEMS / "bike_setpoint.yaml"), "--set",
                                 "controller.stage_cost=[{var: speed, ref: 2, weight: 10}]"])
    assert r.exit_code == 2
    own = r.output.split("controller.stage_cost[0].var: ", 1)[1].strip()  # hilo validate's message
    where = position(sub, "    - {var: speed", "speed")
    assert f"{where}: controller.stage_cost[0].var: {own}" in text
    lib = (graded["bike_nmpc"] / "feedback" / "bad_solver_library.md").read_text()
    assert "controller.solver.options.hsllib: the option 'hsllib' loads a shared library" in lib


def test_gradescope_results_hold_every_criterion(graded):
    for name, expected in EXPECTED.items():
        for student, (_, total) in expected.items():
            g = json.loads((graded[name] / "gradescope" / student / "results.json").read_text())
            assert g["score"] == total and sum(t["score"] for t in g["tests"]) == total
            assert sum(t["max_score"] for t in g["tests"]) == 10
            assert {t["visibility"] for t in g["tests"]} == {"visible", "after_due_date"}


def test_parallel_grading_writes_the_same_files(graded, tmp_path):
    r = grade("problems/assignments/bike_nmpc/assignment.yaml", "problems/assignments/bike_nmpc/submissions",
              "--out", tmp_path / "j2", "--format", "gradescope", "-j", "2")
    assert r.returncode == 0, r.stderr

    def files(d):
        return {p.relative_to(d).as_posix(): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}
    assert files(tmp_path / "j2") == files(graded["bike_nmpc"])


def test_a_wrong_assignment_is_located(tmp_path):
    bad = tmp_path / "a.yaml"
    bad.write_text(f"assignment:\n  name: x\n  spec: {PROBLEMS / 'bike_setpoint.yaml'}\n"
                   "  open: [controller.horizn]\n  rubric:\n    - {criterion: settling_time, var: v, points: 1}\n")
    r = grade(bad, tmp_path, "--out", tmp_path / "g")
    assert r.returncode == 2
    assert f"{bad}:4:10: assignment.open[0]: 'controller.horizn': a spec has no key 'horizn' there (hint: did you " \
           "mean 'horizon'?)" in r.stderr
    assert f"{bad}:6:7: assignment.rubric[0]: settling_time needs 'within'" in r.stderr


# --- the sandbox against hostile submissions ----------------------------------------------------------------------

LQR = "controller: {type: lqr, Q: %s, R: 1, x_ref: {theta: 3.141592653589793}}\n"
NMPC = """controller:
  type: nmpc
  horizon: %d
  stage_cost:
    - {var: p, weight: 10}
    - {var: theta, ref: 3.141592653589793, weight: 10}
    - {var: F, weight: 0.1}
%s"""


STIFF = ["den = M + m*sin(theta)^2", "dp/dt = dp - 1e9*(p - sin(1e7*t))", "dtheta/dt = dtheta",  # a forced, stiff p
         "ddp/dt = (F + m*sin(theta)*(l*dtheta^2 + g*cos(theta)))/den",
         "ddtheta/dt = (-F*cos(theta) - m*l*dtheta^2*cos(theta)*sin(theta) - (M + m)*g*sin(theta))/(l*den)"]


def hostile_assignment(tmp_path: Path, limits: str) -> Path:
    """The cart-pole assignment with the whole controller and the model's equations open (so that a
    submission can ask for an NMPC or a model of its own), within ``limits``."""
    text = (ASSIGNMENTS / "cartpole_lqr" / "assignment.yaml").read_text()
    text = text.replace("spec: ../../lqr_cartpole.yaml", f"spec: {PROBLEMS / 'lqr_cartpole.yaml'}")
    text = text.replace("open: [controller.Q, controller.R]", "open: [controller, model.equations]")
    text = re.sub(r"limits: \{.*\}", f"limits: {limits}", text)
    (tmp_path / "assignment.yaml").write_text(text)
    return tmp_path / "assignment.yaml"


def hostile_submissions(folder: Path, pwned: Path) -> dict:
    """Each hostile submission written into ``folder``: name -> (status, what its message says)."""
    folder.mkdir()
    w = {}

    def put(name, text, status, says):
        (folder / f"{name}.yaml").write_text(text) if isinstance(text, str) else \
            (folder / f"{name}.yaml").write_bytes(text)
        w[name] = (status, says)
    laughs = "a: &a [x, x, x, x, x, x, x, x, x, x]\n" + "".join(
        f"{c}: &{c} [{', '.join(['*' + p] * 10)}]\n" for p, c in zip("abcdefgh", "bcdefghi"))
    put("alias_bomb", laughs, "spec_error", "alias bomb")
    put("recursive_alias", "controller: &c {type: lqr, Q: *c}\n", "spec_error", "recursive alias")
    put("deep_nesting", "controller: " + "[" * 20000 + "]" * 20000 + "\n", "spec_error", "nesting deeper than 64 levels")
    put("python_tag", f"controller: !!python/object/apply:os.system ['touch {pwned}']\n", "spec_error",
        "is not allowed in a spec")
    put("binary", bytes(range(256)) * 40, "spec_error", "not UTF-8")
    put("empty", "", "spec_error", "the file is empty")
    put("not_yaml", "int main(void) { return *(int*)0; }\n  : [\n", "spec_error", "YAML syntax error")
    put("prose", "Dear teacher, my controller is in the attachment.\n", "spec_error", "a submission is a mapping")
    put("huge_integer", LQR % ("[" + "9" * 5000 + ", 1, 1, 1]"), "spec_error", "not an integer Python can read")
    put("outside_file", LQR % "{file: ../../../../../../../../etc/passwd}", "spec_error", "points outside the spec's")
    put("absolute_file", LQR % "{file: /etc/passwd}", "spec_error", "is an absolute path")
    put("solver_library", NMPC % (20, "  solver: {options: {hsllib: /tmp/libhsl.so}}\n"), "spec_error",
        "loads a shared library")
    put("huge_horizon", NMPC % (10000, ""), "spec_error", "more than hilo sets up without --allow-large")
    put("slow_nmpc", NMPC % (1100, ""), "cpu_limit", "s of CPU time and was stopped")
    put("stiff_model", "model:\n  equations: |\n" + "".join(f"    {ln}\n" for ln in STIFF), "run_failed",
        "the run failed")
    put("format_version", "hilo: 2\n" + LQR % "[10, 10, 1, 1]", "refused", "hilo: fixed by the assignment")
    put("learned_injection", "learned: {f: {type: ann, inputs: [p], outputs: [q], data: {file: d.csv}}}\n",
        "refused", "learned: fixed by the assignment")
    put("too_big", "# padding\n" * 600_000, "unreadable", "a spec may be at most 5000000")
    (folder / "passwd_link.yaml").symlink_to("/etc/passwd")
    w["passwd_link"] = ("unreadable", "a link to a file outside its folder")
    os.mkfifo(folder / "fifo.yaml")  # opening it would block the grader
    w["fifo"] = ("unreadable", "not a regular file")
    (folder / "folder.yaml").mkdir()
    w["folder"] = ("unreadable", "not a regular file")
    return w


def test_the_sandbox_holds_against_hostile_submissions(tmp_path):
    a = hostile_assignment(tmp_path, "{cpu_s: 4, wall_s: 60, memory_mb: 2048}")
    pwned = tmp_path / "pwned"
    hostile = hostile_submissions(tmp_path / "subs", pwned)
    (tmp_path / "subs" / "good.yaml").write_text(LQR % "[10, 10, 1, 1]")  # as good_balanced: 10 points
    (tmp_path / "subs" / "good_model.yaml").write_text(  # the model's own equations repeated: accepted
        "model:\n  equations: |\n" + "".join(f"    {ln}\n" for ln in yaml.safe_load(
            (PROBLEMS / "lqr_cartpole.yaml").read_text())["model"]["equations"].splitlines())
        + "controller: {type: lqr, Q: [100, 100, 1, 1], R: 10, x_ref: {theta: 3.141592653589793}}\n")
    r = grade(a, tmp_path / "subs", tmp_path / "missing.yaml", "--out", tmp_path / "g", "-j", "2", timeout=240)
    assert r.returncode == 0, r.stderr
    got = scores(tmp_path / "g")
    assert len(hostile) >= 20 and set(got) == set(hostile) | {"good", "good_model", "missing"}
    for name, (status, says) in hostile.items():
        feedback = (tmp_path / "g" / "feedback" / f"{name}.md").read_text()
        assert (got[name]["status"], float(got[name]["total"])) == (status, 0), name
        assert says in feedback, (name, feedback)
    assert got["missing"]["status"] == "unreadable" and "no such file" in (tmp_path / "g" / "feedback" /
                                                                            "missing.md").read_text()
    assert float(got["good"]["total"]) == 10 and float(got["good_model"]["total"]) == 10
    assert not pwned.exists()


def test_a_run_over_the_wall_clock_limit_is_stopped(tmp_path):
    a = hostile_assignment(tmp_path, "{cpu_s: 60, wall_s: 3, memory_mb: 2048}")
    (tmp_path / "subs").mkdir()
    (tmp_path / "subs" / "slow.yaml").write_text(NMPC % (1100, ""))
    r = grade(a, tmp_path / "subs", "--out", tmp_path / "g", timeout=60)
    assert r.returncode == 0, r.stderr
    row = scores(tmp_path / "g")["slow"]
    assert (row["status"], row["total"]) == ("timeout", "0")
    assert "longer than the wall-clock limit of 3 s" in (tmp_path / "g" / "feedback" / "slow.md").read_text()


def test_a_run_beyond_the_memory_limit_gets_no_points(tmp_path):
    """64 MB of address space is less than Python with NumPy and CasADi needs: the run ends (a MemoryError, or
    OpenBLAS giving up), with a message that says so, and the next submission is graded as usual."""
    a = hostile_assignment(tmp_path, "{cpu_s: 10, wall_s: 30, memory_mb: 64}")
    (tmp_path / "subs").mkdir()
    (tmp_path / "subs" / "lqr.yaml").write_text(LQR % "[10, 10, 1, 1]")
    r = grade(a, tmp_path / "subs", "--out", tmp_path / "g", timeout=60)
    assert r.returncode == 0, r.stderr
    row = scores(tmp_path / "g")["lqr"]
    assert row["status"] in ("crashed", "memory_limit") and row["total"] == "0"
    assert "memory limit of 64 MB" in (tmp_path / "g" / "feedback" / "lqr.md").read_text()


# --- the merge and the assignment's checks, in process ------------------------------------------------------------

def test_a_submission_replaces_open_keys_whole_and_may_repeat_fixed_ones():
    from hilo_cli.classroom.merge import merge_submission
    from hilo_cli.errors import SpecError
    from hilo_cli.load.yaml_reader import parse_text

    base, bmap = parse_text("hilo: 1\nmodel: {dt: 0.1, states: {x: {min: 0}}}\n"
                            "controller: {type: lqr, Q: [1], R: 2}\nsimulation: {steps: 5}\n", "base.yaml")
    opened = [("controller", "Q")]
    sub, smap = parse_text("model: {states: {x: {min: 0}}}\ncontroller: {Q: [[3]]}\nname: mine\n", "s.yaml")
    merged, mmap = merge_submission(base, bmap, sub, smap, opened)
    assert merged["controller"] == {"type": "lqr", "Q": [[3]], "R": 2} and merged["model"] == base["model"]
    assert merged["name"] == "mine" and merged["simulation"] == {"steps": 5}
    assert str(mmap.locate(("controller", "Q", 0))) == f"s.yaml:2:{'controller: {Q: [[3]]}'.index('[3]') + 1}"
    line = "controller: {type: lqr, Q: [1], R: 2}"
    assert str(mmap.locate(("controller", "R"))) == f"base.yaml:3:{line.index('2') + 1}"
    sub, smap = parse_text("model: {states: {x: {min: 0, max: 1}}}\ncontroller: {R: 3}\n", "s.yaml")
    with pytest.raises(SpecError) as e:
        merge_submission(base, bmap, sub, smap, opened)
    assert e.value.format().splitlines() == [
        "s.yaml:1:30: model.states.x.max: fixed by the assignment (hint: a submission may set only controller.Q; "
        "leave the rest out or as the assignment has it)",
        "s.yaml:2:14: controller.R: fixed by the assignment (hint: a submission may set only controller.Q; leave the "
        "rest out or as the assignment has it)"]


def test_the_rubric_is_checked_key_by_key(tmp_path):
    from hilo_cli.classroom.assignment import load_assignment
    from hilo_cli.errors import SpecError

    head = f"assignment:\n  name: x\n  spec: {PROBLEMS / 'bike_setpoint.yaml'}\n  open: [controller.horizon]\n" \
        "  rubric:\n"
    rows = ["    - {criterion: tracking_error, var: v, by: 2, below: 1, points: 1}",
            "    - {criterion: quadratic_cost, weights: {speed: 1}, below: 1, points: 1}",
            "    - {criterion: max_abs, var: v, at_most: 3, points: 1, colour: red}"]
    a = tmp_path / "a.yaml"
    a.write_text(head + "\n".join(rows[:2]) + "\n")
    with pytest.raises(SpecError) as e:
        load_assignment(a)
    assert e.value.format().splitlines() == [
        f"{a}:6:{rows[0].index('by') + 1}: assignment.rubric[0].by: tracking_error takes no 'by' (hint: it takes "
        "metric, ref, state, var)",
        f"{a}:7:{rows[1].index('speed') + 1}: assignment.rubric[1].weights.speed: 'speed' is not a state, input, "
        "algebraic variable or output of the spec (hint: one of px, py, v, phi, a, delta)"]
    a.write_text(head + rows[2] + "\n")
    with pytest.raises(SpecError) as e:
        load_assignment(a)
    assert e.value.format() == f"{a}:6:{rows[2].index('colour') + 1}: assignment.rubric[0].colour: unknown key 'colour'"


def test_the_sandbox_environment_is_fresh_and_keeps_auto_from_compiling(tmp_path, monkeypatch):
    """Nothing of the grader's environment but its toolchain; HILO_COMPILE=0 even where the grader's has none:
    each submission has its own compile cache, so auto's first compile (30 s on the bike) would come with every
    submission, against its CPU limit."""
    from hilo_cli.classroom.sandbox import _environment

    monkeypatch.delenv("HILO_COMPILE", raising=False)
    monkeypatch.setenv("HILO_GRADER_SECRET", "do-not-pass")
    monkeypatch.setenv("CC", "gcc")
    env = _environment(tmp_path)
    assert env["HILO_COMPILE"] == "0" and env["HILO_CACHE_DIR"] == str(tmp_path / "cache")
    assert "HILO_GRADER_SECRET" not in env and env["CC"] == "gcc"
    assert env["HOME"] == str(tmp_path / "home") and env["TMPDIR"] == str(tmp_path / "tmp")
