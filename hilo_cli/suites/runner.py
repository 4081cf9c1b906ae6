"""One suite item: a spec run as `hilo run` runs it (learned components trained or reused in its work folder,
the closed loop, the results written), its trajectory and summary read back for the golden comparison. Every
failure is the item's outcome, never an exception: a spec error (file:line:column), a failed run, an internal
error."""

from __future__ import annotations

import json
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

from hilo_cli.errors import HiloError, SpecError


@dataclass
class Item:
    """What to run: the spec, its overrides, where its golden lies and where it may write."""

    name: str
    spec: Path
    overrides: list[str]
    golden: Path
    work: Path
    tolerance: object = None  # the entry's Tolerances (spec/suite.py), None: the suite's


@dataclass
class Outcome:
    name: str
    kind: str  # ran | spec_error | run_error | internal_error
    message: str = ""
    table: dict = field(default_factory=dict)
    summary: dict = field(default_factory=dict)
    seconds: float = 0.0
    loop_seconds: float = 0.0  # the closed loop itself (its steps), of seconds
    wall: float = 0.0  # from the start of its process to its outcome back in the engine (run_local)


def run_item(item: Item) -> Outcome:
    """Runs one item in this process."""
    from hilo_cli.suites.golden import read_table

    start = time.perf_counter()
    try:
        loop_s = _run(item)
        table = read_table((item.work / "trajectory.csv").read_text(encoding="utf-8"))
        summary = json.loads((item.work / "summary.json").read_text(encoding="utf-8"))
        out = Outcome(item.name, "ran", table=table, summary=summary, loop_seconds=loop_s)
    except SpecError as e:
        out = Outcome(item.name, "spec_error", e.format())
    except HiloError as e:
        out = Outcome(item.name, "run_error", str(e))
    except Exception as e:  # noqa: BLE001 - one item's bug is its outcome, not the suite's end
        last = traceback.extract_tb(e.__traceback__)[-1]
        out = Outcome(item.name, "internal_error", f"{type(e).__name__}: {e} ({Path(last.filename).name}:"
                                                   f"{last.lineno})")
    out.seconds = time.perf_counter() - start
    return out


def _run(item: Item) -> float:
    from hilo_cli.loop.closed_loop import run_closed_loop
    from hilo_cli.loop.compare import compare_with_teacher
    from hilo_cli.loop.learned import prepare
    from hilo_cli.loop.problem import load_problem, with_trained
    from hilo_cli.output.folder import MARKER, check_target
    from hilo_cli.output.learning import write_learning
    from hilo_cli.output.results import write_results

    problem = load_problem(item.spec, item.overrides)
    check_target(item.work)
    if problem.spec.learned:  # trained, or reused from the work folder of the item's previous run
        problem = with_trained(problem, prepare(problem, item.work if (item.work / MARKER).is_file() else None))
    begun = time.perf_counter()
    res = run_closed_loop(problem)
    loop_s = time.perf_counter() - begun
    comparison = compare_with_teacher(problem, res) if res.steps else None

    def more(folder, summ):
        if problem.trained:
            summ["learned"] = write_learning(folder, problem, problem.trained, False)
        if comparison is not None:
            summ["comparison"] = comparison
    write_results(problem, res, item.work, plots=False, more=more)
    return loop_s
