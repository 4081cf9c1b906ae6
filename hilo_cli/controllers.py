"""Builders of the controller objects from the spec, and the stage cost each reports for a closed loop.

Every controller has solve(x, t, z) -> (u, SolveInfo): NMPC, linear MPC, LQR, PID.
"""

from __future__ import annotations

import numpy as np

from hilo_cli.problem import Problem


def make_controller(problem: Problem):
    c = problem.spec.controller
    if c is None:
        return None
    m, smap, base = problem.model, problem.smap, problem.base_dir
    if c.type == "nmpc":
        from hilo_cli.nmpc import NMPC

        return NMPC(problem.controller_model, problem.objective, c, plant_nx=m.nx, plant_nu=m.nu)
    if c.type == "lmpc" and c.solver.name == "generated":
        from hilo_cli.binding import GeneratedMPC

        return GeneratedMPC(problem)
    if c.type == "lmpc":
        from hilo_cli.lmpc import LinearMPC

        return LinearMPC(c, m, smap, base)
    if c.type == "lqr":
        from hilo_cli.lqr import LQRController

        return LQRController(c, m, smap, base, problem.spec.simulation.steps)
    from hilo_cli.pid import PIDController

    return PIDController(c, m, smap)


def check_controller(problem: Problem) -> None:
    """What `hilo validate` checks of a controller beyond the objective: names, weights, set points."""
    c = problem.spec.controller
    if c is not None and c.type in ("lqr", "lmpc", "pid"):
        make_controller(problem)


def stage_costs(problem: Problem, res) -> np.ndarray:
    """The controller's own stage cost along the closed loop, per step: NMPC's l, the quadratic form of
    linear MPC and LQR about their set point, the squared error of PID."""
    c = problem.spec.controller
    n = res.steps
    if c is None or n == 0:
        return np.zeros(n)
    m = problem.model
    if c.type == "nmpc":
        cm = problem.controller_model
        X = res.X[:-1]
        U = res.U
        if cm.nx > m.nx:  # path following: the path variable and its speed are the controller's own
            X = np.column_stack([X] + [res.extra[name][:n] for name in cm.states[m.nx:]])
            U = np.column_stack([U] + [res.extra[name][:n] for name in cm.inputs[m.nu:]])
        l = problem.objective.stage
        return np.array([float(l(res.t[k], X[k], res.Z[k], U[k], cm.p_values, res.dt[k])) for k in range(n)])
    if c.type == "pid":
        return np.asarray(res.extra["pid_error"][:n]) ** 2
    from hilo_cli.lqr import set_point, weights

    xr, ur = set_point(c, m, problem.smap)
    Q, R = weights(c, m, problem.smap, problem.base_dir)
    dx, du = res.X[:-1] - xr, res.U - ur
    return np.einsum("ki,ij,kj->k", dx, Q, dx) + np.einsum("ki,ij,kj->k", du, R, du)
