"""One submission run in a sandbox: a folder of its own (the base spec, the submission, the base's data files
under spec/, its results/ and temporary files), a separate process (classroom/child.py, started with the
interpreter that runs hilo) in a session of its own, with limits set before it starts (resource.setrlimit in
preexec_fn: CPU seconds, address space, the size of a file it writes, no core files, a few open files) and a
wall-clock limit after which its whole process group is killed. Nothing comes back but files: outcome.json,
results/summary.json and results/trajectory.csv, each read within a size limit. The environment is a fresh one
(its HOME, TMPDIR and compile cache inside the folder, one thread per numerical library)."""

from __future__ import annotations

import json
import math
import os
import resource
import shutil
import signal
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import hilo_cli
from hilo_cli.classroom.assignment import Assignment, Limits
from hilo_cli.errors import one_line

MB = 1 << 20
MAX_OUTCOME_BYTES = 1 * MB


@dataclass
class RunOutcome:
    """What the sandbox gave back: ``status`` is ran (results to score), refused, spec_error, run_failed, timeout,
    cpu_limit, memory_limit, crashed or internal_error; ``messages`` say why, one line each."""

    status: str
    messages: list[str] = field(default_factory=list)
    summary: dict | None = None
    trajectory: dict[str, np.ndarray] | None = None


def _limit(kind: int, value: int) -> None:
    soft, hard = resource.getrlimit(kind)
    cap = value if hard == resource.RLIM_INFINITY else min(value, hard)
    resource.setrlimit(kind, (cap, cap))


class _Limits:
    """The preexec_fn: runs in the child between fork and exec (a picklable callable, no closure)."""

    def __init__(self, limits: Limits):
        self.cpu = int(math.ceil(limits.cpu_s))
        self.memory = limits.memory_mb * MB
        self.files = limits.file_mb * MB

    def __call__(self) -> None:
        soft, hard = resource.getrlimit(resource.RLIMIT_CPU)
        cpu_hard = self.cpu + 2 if hard == resource.RLIM_INFINITY else min(self.cpu + 2, hard)
        resource.setrlimit(resource.RLIMIT_CPU, (min(self.cpu, cpu_hard), cpu_hard))  # SIGXCPU, then SIGKILL
        _limit(resource.RLIMIT_AS, self.memory)
        _limit(resource.RLIMIT_FSIZE, self.files)
        _limit(resource.RLIMIT_CORE, 0)
        _limit(resource.RLIMIT_NOFILE, 256)


def _environment(folder: Path) -> dict:
    """A fresh environment: nothing of the grader's but PATH, its libraries and C compiler, and where hilo is.
    HILO_COMPILE=0: auto runs uncompiled, as in the test suite. Each submission has a compile cache of its own,
    so a first compile (30 s of gcc on the bike set point) would come with every submission, against its CPU
    limit; uncompiled, auto takes the same iterations (0.6-0.8 ms a bike step). A spec that pins
    controller.solver.compile: true still compiles."""
    here = str(Path(hilo_cli.__file__).resolve().parent.parent)
    path = os.pathsep.join(p for p in [here, os.environ.get("PYTHONPATH", "")] if p)
    one = "1"
    return {"PATH": os.environ.get("PATH", "/usr/bin:/bin"), "PYTHONPATH": path, "HOME": str(folder / "home"),
            "TMPDIR": str(folder / "tmp"), "HILO_CACHE_DIR": str(folder / "cache"), "HILO_COMPILE": "0",
            "MPLBACKEND": "Agg",
            "MPLCONFIGDIR": str(folder / "tmp"), "LANG": "C.UTF-8", "PYTHONNOUSERSITE": "1",
            "PYTHONDONTWRITEBYTECODE": "1", "PYTHONHASHSEED": "0", "OMP_NUM_THREADS": one,
            "OPENBLAS_NUM_THREADS": one, "MKL_NUM_THREADS": one, "NUMEXPR_NUM_THREADS": one,
            **{k: os.environ[k] for k in ("LD_LIBRARY_PATH", "CC") if k in os.environ}}  # the grader's toolchain


def prepare(folder: Path, assignment: Assignment, submission: bytes, shown: str) -> None:
    """The sandbox's folder: the base spec's file, the submission's bytes, the base's data files, the job."""
    for sub in ("spec", "tmp", "home"):
        (folder / sub).mkdir(parents=True, exist_ok=True)
    (folder / "base.yaml").write_text(assignment.base_text, encoding="utf-8")
    (folder / "submission.yaml").write_bytes(submission)
    spec_dir = (folder / "spec").resolve()
    for name, source in assignment.data_files.items():
        target = (spec_dir / name).resolve()
        if target.is_relative_to(spec_dir):  # a name that leaves the folder is refused by hilo's resolver
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(source, target)
    job = {"base": "base.yaml", "base_shown": assignment.base_shown, "base_prefix": list(assignment.base_prefix),
           "base_json": assignment.base_json, "submission": "submission.yaml", "submission_shown": shown,
           "submission_json": shown.lower().endswith(".json"), "open": [list(p) for p in assignment.open_keys]}
    (folder / "job.json").write_text(json.dumps(job), encoding="utf-8")


def _kill(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)  # the child and anything it started (a compiler)
    except (ProcessLookupError, PermissionError):
        pass


def run_child(folder: Path, limits: Limits) -> tuple[int, bool]:
    """Runs the child in ``folder``; its exit code (negative: the signal that ended it) and whether the wall
    clock ran out."""
    flags = ["-P"] if sys.version_info >= (3, 11) else []  # the sandbox's folder is not on the import path
    cmd = [sys.executable, *flags, "-m", "hilo_cli.classroom.child", "job.json"]
    with open(folder / "stdout.txt", "wb") as out, open(folder / "stderr.txt", "wb") as err:
        proc = subprocess.Popen(cmd, cwd=folder, env=_environment(folder), stdin=subprocess.DEVNULL, stdout=out,
                                stderr=err, preexec_fn=_Limits(limits), start_new_session=True, close_fds=True)
        try:
            code, late = proc.wait(timeout=limits.wall_s), False
        except subprocess.TimeoutExpired:
            _kill(proc)
            code, late = proc.wait(), True
        except BaseException:  # Ctrl-C of the grader: no sandbox is left running
            _kill(proc)
            proc.wait()
            raise
        _kill(proc)
    return code, late


def _read(path: Path, limit: int) -> bytes | None:
    try:
        if not path.is_file() or path.is_symlink() or path.stat().st_size > limit:
            return None
        return path.read_bytes()
    except OSError:
        return None


def _tail(path: Path) -> str:
    """The last line the child printed (its stderr's last 4,000 bytes at most are read)."""
    try:
        with open(path, "rb") as fh:
            fh.seek(max(0, os.fstat(fh.fileno()).st_size - 4000))
            raw = fh.read(4000)
    except OSError:
        raw = b""
    lines = [ln for ln in raw.decode("utf-8", "replace").splitlines() if ln.strip()]
    return one_line(lines[-1].strip())[:300] if lines else ""


def read_trajectory(raw: bytes) -> dict[str, np.ndarray]:
    """trajectory.csv as columns (an empty cell is NaN); ValueError if it is not a table hilo wrote."""
    lines = raw.decode("utf-8").splitlines()
    if not lines:
        raise ValueError("trajectory.csv is empty")
    header = lines[0].split(",")
    if header[0] != "t" or len(set(header)) != len(header):
        raise ValueError("trajectory.csv has no column t first")
    rows = [[float(c) if c else math.nan for c in ln.split(",")] for ln in lines[1:]]
    if not rows or any(len(r) != len(header) for r in rows):
        raise ValueError("trajectory.csv has rows of another length than its header")
    values = np.array(rows, dtype=float)
    return {name: values[:, i] for i, name in enumerate(header)}


def _results(folder: Path, limits: Limits) -> RunOutcome:
    """The run's files read back; a run whose files are missing or broken is a failed run."""
    summ_raw = _read(folder / "results" / "summary.json", limits.file_mb * MB)
    traj_raw = _read(folder / "results" / "trajectory.csv", limits.file_mb * MB)
    if summ_raw is None or traj_raw is None:
        return RunOutcome("run_failed", ["the run wrote no results"])
    try:
        summary = json.loads(summ_raw)
        trajectory = read_trajectory(traj_raw)
        if not isinstance(summary, dict):
            raise ValueError("summary.json is not a mapping")
    except (ValueError, UnicodeDecodeError) as e:
        return RunOutcome("run_failed", [f"the results could not be read back: {one_line(str(e))[:200]}"])
    return RunOutcome("ran", [], summary, trajectory)


def interpret(folder: Path, limits: Limits, code: int, late: bool) -> RunOutcome:
    """What the child's exit and its files say."""
    if late:
        return RunOutcome("timeout", [f"the run took longer than the wall-clock limit of {limits.wall_s:g} s "
                                      "and was stopped"])
    if code == -signal.SIGXCPU:
        return RunOutcome("cpu_limit", [f"the run used more than its {limits.cpu_s:g} s of CPU time and was "
                                        "stopped (too big or too slow a problem for this assignment; a solver "
                                        "that runs out of memory can also loop until then)"])
    raw = _read(folder / "outcome.json", MAX_OUTCOME_BYTES)
    try:
        outcome = json.loads(raw) if raw is not None and code == 0 else None
    except ValueError:
        outcome = None
    if not isinstance(outcome, dict) or not isinstance(outcome.get("stage"), str):
        why = f"signal {-code}" if code < 0 else f"exit code {code}"
        tail = _tail(folder / "stderr.txt")
        return RunOutcome("crashed", [f"the run ended without a result ({why}{': ' + tail if tail else ''}); it may "
                                      f"have gone beyond the memory limit of {limits.memory_mb} MB"])
    errors = [one_line(str(e))[:1000] for e in outcome.get("errors", []) if isinstance(e, str)]
    message = one_line(str(outcome.get("message", "")))[:500]
    stage = outcome["stage"]
    if stage in ("refused", "spec"):
        return RunOutcome("refused" if stage == "refused" else "spec_error", errors)
    if stage == "memory":
        return RunOutcome("memory_limit", [f"the run needed more than the memory limit of {limits.memory_mb} MB"])
    if stage == "start":
        return RunOutcome("crashed", [f"the run could not load hilo's libraries ({message}); the memory limit of "
                                      f"{limits.memory_mb} MB is likely too low for them"])
    if stage == "internal":
        return RunOutcome("internal_error", [f"hilo failed on this submission (internal error: {message}); "
                                             "tell the teacher"])
    got = _results(folder, limits)
    if stage == "run":  # with results (the loop ran) they are scored; the rubric judges a run cut short
        got.messages = [f"the run failed: {message}"]
    return got


def run_sandboxed(folder: Path, assignment: Assignment, submission: bytes, shown: str) -> RunOutcome:
    """One submission, from its bytes to what its run gave back; the folder is removed afterwards."""
    try:
        prepare(folder, assignment, submission, shown)
        code, late = run_child(folder, assignment.limits)
        return interpret(folder, assignment.limits, code, late)
    finally:
        shutil.rmtree(folder, ignore_errors=True)
