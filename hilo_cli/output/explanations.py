"""summary.json's words for a newcomer: the model's unit of time, what each solver status of the run means
for this spec and what to try (loop/status_words.py), and the likely cause of the run's first failed solve
(loop/infeasibility.py). Kept apart from the other summary keys."""

from __future__ import annotations

from hilo_cli.loop.closed_loop import LoopResult
from hilo_cli.loop.problem import Problem
from hilo_cli.loop.status_words import explain


def solver_statuses(problem: Problem, res: LoopResult) -> dict | None:
    """Per status text of the run: how many steps ended with it, the first of them, and its words."""
    if not res.infos:
        return None
    out: dict = {}
    for k, info in enumerate(res.infos):
        entry = out.get(info.status)
        if entry is None:
            words = explain(info.status, problem.spec)
            entry = out[info.status] = {"steps": 0, "first_step": k, "success": bool(info.success),
                                        "meaning": words["meaning"], "try": None if info.success else words["try"]}
        entry["steps"] += 1
    return out


def explanations(problem: Problem, res: LoopResult) -> dict:
    diag = res.diagnosis
    return {"time_unit": problem.model.time_unit,
            "solver_statuses": solver_statuses(problem, res),
            "failed_step_diagnosis": diag,
            "first_step_diagnosis": diag if diag is not None and diag.get("step") == 0 else None}


def failure_lines(summary: dict) -> list[str]:
    """What the terminal says after a failed run: each failed status in words, then the first failed step's
    likely cause."""
    lines = []
    for status, e in (summary.get("solver_statuses") or {}).items():
        if e["success"]:
            continue
        steps = f"{e['steps']} step{'s' if e['steps'] != 1 else ''}, the first k = {e['first_step']}"
        lines.append(f"  {status} ({steps}): {e['meaning']}" + (f". Try: {e['try']}" if e.get("try") else ""))
    diag = summary.get("failed_step_diagnosis")
    if diag:
        step = diag.get("step", 0)
        where = "first step" if step == 0 else f"step {step} (t = {diag.get('t', 0.0):g})"
        lines.append(f"  {where}: {diag['words']}")
    return lines
