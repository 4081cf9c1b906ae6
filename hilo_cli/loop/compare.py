"""A learned controller against its teacher: the teacher's own closed loop on the same plant from the same
start, and the teacher asked along the learned loop at the states the learned law was given; both loops scored
by the teacher's stage cost and constraints.

Under an estimator (the spec's ``estimator:``) an inline teacher's loop runs under the same estimator, its
measurements drawn from the same seeded noise, and it is asked at the learned loop's estimates: the inputs then
differ by the law's error alone, not by the estimation error too. A teacher in a file of its own runs as that
file says (its own estimator section, or none); ``teacher_estimator`` says which ran."""

from __future__ import annotations

import numpy as np

from hilo_cli.control.base import kind_of
from hilo_cli.loop.closed_loop import LoopResult, run_closed_loop
from hilo_cli.loop.metrics import closed_loop_cost, constraint_violation
from hilo_cli.loop.problem import teacher_problem


def _num(v) -> float | None:
    return float(v) if v is not None and np.isfinite(v) else None


def compare_with_teacher(problem, res: LoopResult) -> dict | None:
    """summary.json's "comparison" of a learned controller with compare: true, else None."""
    c = problem.spec.controller
    if c is None or c.type != "learned" or not c.compare or c.law not in problem.teachers:
        return None
    tp = problem.teachers[c.law]
    teacher = problem.spec.learned[c.law].teacher
    if problem.spec.estimator is not None and teacher.file is None:
        tp = teacher_problem(problem, c.law, teacher, estimator=True)
    teacher_res = run_closed_loop(tp)
    ctrl = kind_of(tp.spec.controller).from_problem(tp)
    seen = res.X
    if problem.spec.estimator is not None:  # what the learned law was given: the estimates
        est = [res.extra.get(f"est_{n}") for n in problem.model.states]
        seen = np.column_stack(est) if all(e is not None for e in est) else res.X
    diffs, failed = [], 0
    for k in range(res.steps):  # the teacher where the learned law was asked, in order (warm started as in a run)
        u, info = ctrl.solve(seen[k], float(res.t[k]))
        failed += 0 if info.success else 1
        diffs.append(np.max(np.abs(u - res.U[k])) if info.success else np.nan)
    learned_cost, teacher_cost = closed_loop_cost(problem, res), closed_loop_cost(tp, teacher_res)
    d = np.array(diffs)
    return {
        "teacher": tp.spec.controller.type,
        "teacher_status": teacher_res.status,
        "teacher_estimator": None if tp.spec.estimator is None else tp.spec.estimator.type,
        "teacher_closed_loop_cost": _num(teacher_cost),
        "learned_closed_loop_cost": _num(learned_cost),
        "cost_ratio": _num(learned_cost / teacher_cost) if teacher_cost else None,
        "max_input_difference": _num(np.nanmax(d)) if np.isfinite(d).any() else None,
        "teacher_failures_along_learned_loop": failed,
        "teacher_max_constraint_violation": _num(constraint_violation(tp, teacher_res)),
        "learned_max_constraint_violation": _num(constraint_violation(problem, res)),
        "teacher_final_state": {n: _num(v) for n, v in zip(tp.model.states, teacher_res.X[-1])},
        "teacher_solve_time_median_s": _num(np.median([i.solve_time for i in teacher_res.infos]))
        if teacher_res.infos else None,
    }
