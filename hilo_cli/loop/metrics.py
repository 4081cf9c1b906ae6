"""What a closed loop scored: the controller's own stage cost summed over it, and the worst violation of a
bound or a hard constraint."""

from __future__ import annotations

import numpy as np

from hilo_cli.control.base import path_constraint_violation, stage_costs
from hilo_cli.loop.closed_loop import LoopResult
from hilo_cli.loop.problem import Problem


def closed_loop_cost(problem: Problem, res: LoopResult) -> float:
    """Sum of the controller's stage cost along the closed loop, k = 0..steps-1: NMPC's stage cost l as the spec
    writes it (without the slack penalties of soft constraints), the quadratic form about the set point of
    linear MPC and LQR, the squared error of PID."""
    return float(np.sum(stage_costs(problem, res)))


def constraint_violation(problem: Problem, res: LoopResult) -> float:
    """The largest amount by which the closed loop violates a bound (states at t_1..t_n, inputs, algebraic
    variables) or a hard constraint of its controller (0 if none)."""
    m = problem.model
    worst = 0.0

    def over(vals, lb, ub):
        if vals.size == 0:
            return 0.0
        return float(np.max(np.maximum(np.maximum(lb - vals, vals - ub), 0.0), initial=0.0))

    if not res.steps:
        return worst
    worst = max(worst, over(res.U, *m.bounds["u"]), over(res.X[1:], *m.bounds["x"]))
    if m.nz:
        worst = max(worst, over(res.Z[1:], *m.bounds["z"]))
    return max(worst, path_constraint_violation(problem, res))
