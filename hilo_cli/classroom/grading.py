"""Grading a class: the submissions named on the command line (files, or folders of them), each read with the
loader's limits, run in its own sandbox (classroom/sandbox.py) and scored by the rubric (classroom/rubric.py).
With several jobs the submissions are graded by a pool of worker processes; each result depends on its
submission alone, so the scores are the same for any number of jobs. One submission that is broken or hostile
costs its own points and nothing else."""

from __future__ import annotations

import os
import re
import shutil
import stat
import tempfile
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path

from hilo_cli.classroom.assignment import Assignment
from hilo_cli.classroom.rubric import Scored, incomplete, score, zero
from hilo_cli.classroom.sandbox import run_sandboxed
from hilo_cli.errors import Location, SpecError
from hilo_cli.load.yaml_reader import MAX_FILE_BYTES

SUFFIXES = (".yaml", ".yml", ".json")
STATUS_WORDS = {
    "graded": "graded", "unreadable": "the file could not be read as a submission",
    "refused": "it changes what the assignment fixes", "spec_error": "the spec does not validate",
    "run_failed": "the run failed", "timeout": "over the wall-clock limit", "cpu_limit": "over the CPU-time limit",
    "memory_limit": "over the memory limit", "crashed": "the run crashed", "internal_error": "hilo failed"}


@dataclass(frozen=True)
class Submission:
    student: str
    path: Path


@dataclass
class StudentResult:
    student: str
    file: str
    status: str  # graded, or why not: a key of STATUS_WORDS
    messages: list[str] = field(default_factory=list)
    scored: list[Scored] = field(default_factory=list)

    @property
    def total(self) -> float:
        return sum(s.points for s in self.scored)


def _student(path: Path, taken: set[str]) -> str:
    base = re.sub(r"[^A-Za-z0-9_.\-]", "_", path.stem)[:80].lstrip(".") or "submission"
    name, n = base, 1
    while name in taken:
        n += 1
        name = f"{base}-{n}"
    taken.add(name)
    return name


def find_submissions(args: list[Path]) -> tuple[list[Submission], list[Path]]:
    """The submissions (a file, or every .yaml, .yml and .json file of a folder, hidden ones left out), each
    with a student name from its file name, sorted by it; and the files of the folders that were left out."""
    files, skipped = [], []
    for arg in args:
        arg = Path(arg)
        if arg.is_dir() and not arg.is_symlink():
            for p in sorted(arg.iterdir()):
                if p.name.startswith("."):
                    continue
                (files if p.suffix.lower() in SUFFIXES else skipped).append(p)
        else:
            files.append(arg)
    taken: set[str] = set()
    subs = [Submission(_student(p, taken), p) for p in files]
    return sorted(subs, key=lambda s: s.student), skipped


def read_submission(path: Path) -> bytes:
    """The submission's bytes: a regular file (or a link to one in its own folder) of at most the loader's
    5 MB; a located SpecError otherwise. A FIFO, a device, a folder or a link out of the folder is never
    opened."""
    shown = Location(str(path))
    try:
        st = os.lstat(path)
        if stat.S_ISLNK(st.st_mode):
            if not path.resolve().is_relative_to(path.parent.resolve()):
                raise SpecError("the submission is a link to a file outside its folder; it is not read", shown,
                                hint="submit the file itself")
            st = os.stat(path)
        if not stat.S_ISREG(st.st_mode):
            raise SpecError("not a regular file", shown, hint="a submission is one YAML file")
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_NOCTTY", 0))  # never blocks, if swapped
        with os.fdopen(fd, "rb") as fh:
            st = os.fstat(fh.fileno())
            if not stat.S_ISREG(st.st_mode):
                raise SpecError("not a regular file", shown, hint="a submission is one YAML file")
            if st.st_size > MAX_FILE_BYTES:
                raise SpecError(f"the file is {st.st_size} bytes; a spec may be at most {MAX_FILE_BYTES}", shown)
            return fh.read(MAX_FILE_BYTES + 1)
    except FileNotFoundError:
        raise SpecError("no such file", shown) from None
    except (OSError, RuntimeError) as e:
        raise SpecError(f"cannot read the file: {getattr(e, 'strerror', None) or e}", shown) from None


def grade_one(assignment: Assignment, sub: Submission, folder: Path) -> StudentResult:
    """One submission, graded in a sandbox in ``folder`` (removed afterwards)."""
    try:
        raw = read_submission(sub.path)
    except SpecError as e:
        return StudentResult(sub.student, str(sub.path), "unreadable", [e.format()],
                             zero(assignment.rubric, "the submission could not be read"))
    got = run_sandboxed(folder, assignment, raw, str(sub.path))
    if got.status != "ran":
        why = {"refused": "the submission changes what the assignment fixes",
               "spec_error": "the spec does not validate"}.get(got.status, got.messages[0] if got.messages else
                                                                    got.status)
        return StudentResult(sub.student, str(sub.path), got.status, got.messages, zero(assignment.rubric, why))
    status = "graded" if incomplete(got.summary, got.trajectory) is None else "run_failed"
    return StudentResult(sub.student, str(sub.path), status, got.messages,
                         score(assignment.rubric, got.summary, got.trajectory))


def _graded(job: tuple) -> StudentResult:
    return grade_one(*job)


def grade_all(assignment: Assignment, subs: list[Submission], jobs: int = 1) -> list[StudentResult]:
    """Every submission, in the order given; ``jobs`` > 1 grades that many at once, in worker processes."""
    root = Path(tempfile.mkdtemp(prefix="hilo-grade-"))
    try:
        work = [(assignment, s, root / f"{i:05d}") for i, s in enumerate(subs)]
        if jobs <= 1 or len(work) <= 1:
            return [_graded(w) for w in work]
        with ProcessPoolExecutor(max_workers=min(jobs, len(work)), mp_context=get_context("forkserver")) as pool:
            return list(pool.map(_graded, work))
    finally:
        shutil.rmtree(root, ignore_errors=True)
