"""The process that runs one submission inside its sandbox: `python -m hilo_cli.classroom.child job.json`, started
by classroom/sandbox.py in the sandbox's folder under its limits. It reads the base spec and the submission with
hilo's loader, lays the submission over the base (classroom/merge.py), validates and builds the merged spec as
`hilo run` does (the same errors, located in the submission or the assignment), runs the closed loop and writes
results/ (trajectory.csv, summary.json) with hilo's own writer. What happened goes to outcome.json:

    {"stage": "done" | "refused" | "spec" | "run" | "memory" | "start" | "internal", "errors": [...], "message": ...}

"refused" is a fixed key the submission changed, "spec" any other error in the merged spec (nothing run), "run" a
failure hilo reports while running (results are written when the loop ran), "start" hilo's libraries failing to
import (a memory limit too low for them)."""

from __future__ import annotations

import hashlib
import json
import os
import sys
import warnings
from pathlib import Path

MAX_ERROR_LINES = 50


def _outcome(stage: str, errors: list[str] | None = None, message: str = "") -> dict:
    return {"stage": stage, "errors": (errors or [])[:MAX_ERROR_LINES], "message": message}


class _Refused(Exception):
    """The submission changed what the assignment fixes (the SpecError says where)."""

    def __init__(self, err):
        super().__init__(str(err))
        self.err = err


def _load(job: dict):
    """The merged spec, built and within hilo's size limits (what `hilo run` checks before its loop)."""
    from hilo_cli.classroom.merge import PrefixedMap, check_mapping, merge_submission
    from hilo_cli.errors import Location, SpecError
    from hilo_cli.load.yaml_reader import parse_text
    from hilo_cli.loop.limits import check_sizes
    from hilo_cli.loop.problem import build_problem
    from hilo_cli.spec import parse_spec

    base, bmap = parse_text(Path(job["base"]).read_text(encoding="utf-8"), job["base_shown"], job["base_json"])
    for part in job["base_prefix"]:
        base = base[part]
    if job["base_prefix"]:
        bmap = PrefixedMap(bmap, tuple(job["base_prefix"]))
    raw = Path(job["submission"]).read_bytes()
    shown = job["submission_shown"]
    try:
        text = raw.decode("utf-8").replace("\r\n", "\n").replace("\r", "\n")
    except UnicodeDecodeError as e:
        line, column = raw.count(b"\n", 0, e.start) + 1, e.start - (raw.rfind(b"\n", 0, e.start) + 1) + 1
        raise SpecError(f"not UTF-8 text (byte {e.start}); a submission is a YAML file",
                        Location(shown, line, column)) from None
    sub, smap = parse_text(text, shown, job["submission_json"])  # too deep a nesting is its SpecError too
    check_mapping(sub, smap, [tuple(p) for p in job["open"]])
    try:
        data, mmap = merge_submission(base, bmap, sub, smap, [tuple(p) for p in job["open"]])
    except SpecError as e:
        raise _Refused(e) from None
    spec = parse_spec(data, mmap)
    problem = build_problem(spec, mmap, Path("spec") / "spec.yaml", hashlib.sha256(raw).hexdigest())
    check_sizes(problem, allow_large=False)
    return problem


def _run(problem) -> dict:
    from hilo_cli.loop.closed_loop import run_closed_loop
    from hilo_cli.output.results import write_results

    if problem.spec.learned:
        from hilo_cli.loop.learned import prepare
        from hilo_cli.loop.problem import with_trained

        problem = with_trained(problem, prepare(problem, None, lambda *_: None, False))
    res = run_closed_loop(problem)
    write_results(problem, res, Path("results"), plots=False)
    if res.status == "completed" and res.success:
        return _outcome("done")
    return _outcome("run", [], res.message or "a solver step failed")


def _start() -> dict | None:
    """hilo's libraries imported before the submission is read: an outcome if they cannot be (under a low memory
    limit NumPy's import fails with an ImportError that hides the MemoryError)."""
    try:
        import casadi  # noqa: F401
        import numpy  # noqa: F401

        import hilo_cli.loop.closed_loop  # noqa: F401
        import hilo_cli.loop.problem  # noqa: F401
        import hilo_cli.output.results  # noqa: F401
    except (ImportError, MemoryError) as e:
        first = (str(e).strip().splitlines() or [""])[0][:200]
        return _outcome("start", [], f"{type(e).__name__}: {first}")
    return None


def grade(job: dict) -> dict:
    """The outcome of one submission; never raises for anything the submission does."""
    from hilo_cli.errors import HiloError, SpecError, one_line

    try:
        return _run(_load(job))
    except _Refused as r:
        return _outcome("refused", r.err.format().splitlines())
    except SpecError as e:  # in the merged spec, or found while the controller is set up
        return _outcome("spec", e.format().splitlines())
    except HiloError as e:
        return _outcome("run", [], one_line(e.format())[:500])
    except MemoryError:
        return _outcome("memory")
    except Exception as e:  # noqa: BLE001 - a bug in hilo, reported for this submission only
        first = (str(e).strip().splitlines() or [""])[0][:200]
        return _outcome("internal", [], one_line(f"{type(e).__name__}: {first}"))


def main(argv: list[str]) -> int:
    job = json.loads(Path(argv[1]).read_text(encoding="utf-8"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        out = _start() or grade(job)
    tmp = Path("outcome.json.tmp")
    tmp.write_text(json.dumps(out), encoding="utf-8")
    os.replace(tmp, "outcome.json")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
