"""The results folder: only folders hilo wrote are replaced, the swap leaves the old or the new results whole,
leftovers of killed runs are cleaned up, SIGTERM is a Ctrl-C, and a long run keeps checkpoints when killed."""

import json
import os
import re
import select
import signal
import subprocess
import sys
import time

import pytest
from typer.testing import CliRunner

from hilo_cli.cli.app import app
from hilo_cli.output.folder import MARKER, publish, staging

from helpers import PROBLEMS

SPEC = str(PROBLEMS / "double_integrator_discrete.yaml")
BIKE = str(PROBLEMS / "bike_setpoint.yaml")


def run(*args):
    return CliRunner().invoke(app, ["run", SPEC, "--no-plots", "--quiet", *args])


def test_a_folder_hilo_did_not_write_is_never_replaced(tmp_path, monkeypatch):
    keep = tmp_path / "keep"
    keep.mkdir()
    (keep / "thesis.tex").write_text("years of work")
    (tmp_path / "afile").write_text("x")
    monkeypatch.chdir(tmp_path)
    cases = [(str(keep), "holds files that hilo did not write"), (str(tmp_path / "afile"), "there is a file"),
             (".", "may not be the current folder"), (str(tmp_path / "afile" / "sub"), "is a file, not a folder"),
             ("..", "may not be the current folder or one above it")]
    for out, message in cases:
        r = run("--out", out)
        assert r.exit_code == 2 and message in r.output, (out, r.output)
    assert (keep / "thesis.tex").read_text() == "years of work" and sorted(os.listdir(keep)) == ["thesis.tex"]
    assert (tmp_path / "afile").read_text() == "x"


def test_its_own_folders_are_replaced_and_earlier_results_too(tmp_path):
    out = tmp_path / "r"
    assert run("--out", str(out)).exit_code == 0
    assert (out / MARKER).is_file() and (out / "summary.json").is_file()
    (out / "stale.txt").write_text("from before")  # hilo's folder: replaced whole, with what it held
    assert run("--out", str(out), "--set", "simulation.steps=3").exit_code == 0
    assert not (out / "stale.txt").exists() and json.loads((out / "summary.json").read_text())["steps_completed"] == 3
    old = tmp_path / "old"  # a results folder of a hilo from before the marker
    old.mkdir()
    (old / "trajectory.csv").write_text("t\n0\n")
    (old / "summary.json").write_text('{"spec_sha256": "ab"}')
    assert run("--out", str(old)).exit_code == 0 and (old / MARKER).is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old", "r"]  # no hidden folder left behind


def test_codegen_writes_only_into_a_folder_of_its_own(tmp_path):
    """`hilo codegen --out` wrote its Makefile and sources into any folder, over a project's own files."""
    lmpc = str(PROBLEMS / "lateral_car_hil.yaml")
    project = tmp_path / "project"
    project.mkdir()
    (project / "Makefile").write_text("all:\n\techo mine\n")
    r = CliRunner().invoke(app, ["codegen", lmpc, "--out", str(project)])
    assert r.exit_code == 2 and "holds files that hilo did not write" in r.output, r.output
    assert sorted(os.listdir(project)) == ["Makefile"] and "mine" in (project / "Makefile").read_text()
    out = tmp_path / "gen"
    assert CliRunner().invoke(app, ["codegen", lmpc, "--out", str(out)]).exit_code == 0
    first = sorted(p.relative_to(out).as_posix() for p in out.rglob("*"))
    assert MARKER in first and "Makefile" in first
    os.remove(out / MARKER)  # what an earlier hilo wrote: only files codegen writes, so it may be replaced
    assert CliRunner().invoke(app, ["codegen", lmpc, "--out", str(out)]).exit_code == 0
    assert sorted(p.relative_to(out).as_posix() for p in out.rglob("*")) == first
    assert sorted(os.listdir(tmp_path)) == ["gen", "project"]


def test_the_swap_and_the_leftovers_of_killed_runs(tmp_path):
    out = tmp_path / "r"
    assert run("--out", str(out)).exit_code == 0
    first = (out / "summary.json").read_text()
    tmp = staging(out)
    (tmp / "summary.json").write_text("new")
    publish(tmp, out)  # one exchange: the old folder or the new one is there at every moment
    assert (out / "summary.json").read_text() == "new" and not tmp.exists()
    dead = 2 ** 22 + 12345  # no such process
    for name in (f".r.tmp-{dead}-abc", f".r.old-{dead}-def"):
        (tmp_path / name).mkdir()
        (tmp_path / name / MARKER).write_text("")
    assert run("--out", str(out)).exit_code == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]
    # killed between the two renames of the fallback swap: the old results are restored by the next run
    before = (out / "summary.json").read_text()
    os.replace(out, tmp_path / f".r.old-{dead}-ghi")
    assert run("--out", str(tmp_path / "other")).exit_code == 0  # another place: this one is not touched
    assert not out.exists()
    for p in staging(out).iterdir():  # what the next run into r does first
        p.unlink()
    assert (out / "summary.json").read_text() == before and (out / MARKER).is_file()
    assert first != before


def _progress(master, proc, at_least, timeout=120):
    seen, deadline = b"", time.monotonic() + timeout
    while time.monotonic() < deadline:
        if select.select([master], [], [], 1.0)[0]:
            seen += os.read(master, 4096)
        if any(int(n) >= at_least for n in re.findall(rb"(\d+)/1000000", seen)):
            return
    proc.kill()
    raise AssertionError(f"no progress within {timeout} s: {seen[-300:]!r}")


def _start(out, *extra):
    import pty

    master, slave = pty.openpty()
    proc = subprocess.Popen([sys.executable, "-m", "hilo_cli", "run", BIKE, "--out", str(out), "--no-plots",
                             "--set", "simulation.steps=1000000", *extra], stdout=subprocess.PIPE, stderr=slave)
    os.close(slave)
    return master, proc


def _drain(master):
    err = b""
    while select.select([master], [], [], 0.5)[0]:
        try:
            chunk = os.read(master, 4096)
        except OSError:
            break
        if not chunk:
            break
        err += chunk
    os.close(master)
    return err.decode(errors="replace")


def test_sigterm_finishes_the_step_and_writes_the_results(tmp_path):
    out = tmp_path / "long"
    master, proc = _start(out)
    _progress(master, proc, 3)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=60) == 143
    err = _drain(master)
    assert "interrupted: stopped by SIGTERM after" in err and "Traceback" not in err
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "interrupted" and s["steps_completed"] >= 3
    assert len((out / "trajectory.csv").read_text().splitlines()) == s["steps_completed"] + 2  # header + rows


@pytest.mark.parametrize("sig", [signal.SIGKILL])
def test_a_killed_long_run_keeps_its_last_checkpoint(tmp_path, sig):
    out = tmp_path / "long"
    master, proc = _start(out, "--checkpoint", "0.5")
    _progress(master, proc, 3)
    deadline = time.monotonic() + 60
    while not (out / "summary.json").exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    proc.send_signal(sig)
    proc.wait(timeout=60)
    _drain(master)
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "running" and s["success"] is False and s["steps_completed"] > 0
    assert len((out / "trajectory.csv").read_text().splitlines()) == s["steps_completed"] + 2


def test_a_plot_that_fails_costs_no_data(tmp_path, monkeypatch):
    """Issue 9, class 5: a figure matplotlib could not draw took the whole results folder with it."""
    import hilo_cli.output.plots as plots

    def broken(*a, **k):
        raise ValueError("Unknown symbol: \\frac{\nsecond line")

    monkeypatch.setattr(plots, "write_plots", broken)
    r = CliRunner().invoke(app, ["run", SPEC, "--quiet", "--out", str(tmp_path / "r"), "--set", "simulation.steps=4"])
    assert r.exit_code == 0, r.output
    s = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert s["plots"] == [] and s["plot_error"] == "ValueError: Unknown symbol: \\frac{" and s["steps_completed"] == 4
    assert len((tmp_path / "r" / "trajectory.csv").read_text().splitlines()) == 6
