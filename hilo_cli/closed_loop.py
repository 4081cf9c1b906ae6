"""Runner: the closed loop of a problem's controller and its simulated plant."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import casadi as ca
import numpy as np

from hilo_cli.nmpc import NMPC, SolveInfo
from hilo_cli.problem import Problem
from hilo_cli.simulator import Plant


@dataclass
class LoopResult:
    t: np.ndarray  # completed steps + 1
    X: np.ndarray  # (steps + 1) x nx
    U: np.ndarray  # steps x nu
    Y: np.ndarray  # (steps + 1) x ny, declared outputs
    Z: np.ndarray  # (steps + 1) x nz
    refs: dict  # column name -> values at t[:-1]
    infos: list = field(default_factory=list)  # SolveInfo per step (empty without a controller)
    steps_requested: int = 0
    status: str = "completed"  # completed | interrupted | solver_failure
    message: str = ""
    setup_time: float = 0.0

    @property
    def steps(self) -> int:
        return len(self.U)

    @property
    def success(self) -> bool:
        return self.status == "completed" and all(i.success for i in self.infos)


def _reference_fn(problem: Problem):
    """Columns ref_<var> for cost terms whose references depend only on time and parameters."""
    m = problem.model
    ctrl = problem.spec.controller
    if ctrl is None:
        return [], None
    from hilo_cli.dynamics import parse_at
    from hilo_cli.symbolic import to_casadi

    env = m.env()
    names, exprs = [], []
    for i, term in enumerate(ctrl.stage_cost):
        if term.expr is not None:
            continue
        vars_ = [term.var] if term.var is not None else term.vars
        refs = term.ref if isinstance(term.ref, list) else [term.ref] * len(vars_)
        for j, (v, r) in enumerate(zip(vars_, refs)):
            if f"ref_{v}" in names:
                continue
            if isinstance(r, str):
                e = to_casadi(parse_at(r, problem.smap, ("controller", "stage_cost", i, "ref")), env)
                if ca.depends_on(ca.SX(e), ca.vertcat(m.x, m.u, m.z)):
                    continue
            else:
                e = r
            names.append(f"ref_{v}")
            exprs.append(e)
    if not names:
        return [], None
    return names, ca.Function("refs", [m.t, m.p], [ca.vertcat(*exprs)])


class _StopRequest:
    """Ctrl-C during a run finishes the step under way and then stops the loop: a solver is never cut off
    midway (CasADi would report that as a solver failure) and no half-computed input is applied."""

    def __init__(self):
        self.requested = False
        self._old = None

    def __enter__(self):
        import signal
        import threading

        if threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGINT, self._handle)
        return self

    def _handle(self, signum, frame):
        if self.requested:  # a second Ctrl-C: stop at once
            raise KeyboardInterrupt
        self.requested = True

    def __exit__(self, *exc):
        import signal

        if self._old is not None:
            signal.signal(signal.SIGINT, self._old)
        return False


def run_closed_loop(problem: Problem, on_step: Callable[[int, SolveInfo | None], None] | None = None,
                    controller: NMPC | None = None) -> LoopResult:
    with _StopRequest() as stop:
        return _run(problem, on_step, controller, stop)


def _run(problem: Problem, on_step, controller, stop: _StopRequest) -> LoopResult:
    import time

    spec, m = problem.spec, problem.model
    sim = spec.simulation
    p_plant = m.p_values.copy()
    for name, val in sim.parameters.items():
        p_plant[m.parameters.index(name)] = val
    t_setup = time.perf_counter()
    plant = Plant(m, sim.integrator, sim.abstol, sim.reltol, p_plant)
    if controller is None and problem.objective is not None:
        controller = NMPC(m, problem.objective, spec.controller)
    setup = time.perf_counter() - t_setup
    ref_names, ref_fn = _reference_fn(problem)
    x = m.x0.copy()
    u_idle = np.clip(np.zeros(m.nu), *m.bounds["u"])
    z = plant.consistent_z(x, u_idle, 0.0) if m.nz else np.zeros(0)
    X, U, Y, Z, R, infos = [x], [], [], [z], [], []
    status, message = "completed", ""
    try:
        for k in range(sim.steps):
            t = k * m.dt
            info = None
            if controller is not None:
                u, info = controller.solve(x, t, z)
                infos.append(info)
                if not info.success and sim.on_solver_failure == "stop":
                    status = "solver_failure"
                    message = f"the solver failed at step {k} (t = {t:g}): {info.status}"
                    break
            else:
                u = u_idle
            Y.append(plant.output(x, u, t))
            if ref_fn is not None:
                R.append(np.array(ref_fn(t, m.p_values)).ravel())
            x = plant.step(x, u, t)
            if not np.all(np.isfinite(x)):
                status, message = "simulation_failure", f"the plant state is not finite after step {k}"
                U.append(u)
                X.append(x)
                Z.append(plant.z.copy())
                break
            U.append(u)
            X.append(x)
            Z.append(plant.z.copy() if m.nz else np.zeros(0))
            if on_step is not None:
                on_step(k, info)
            if stop.requested:
                raise KeyboardInterrupt
    except KeyboardInterrupt:
        status, message = "interrupted", f"stopped by the user after {len(U)} of {sim.steps} steps"
    n = len(U)
    X = np.array(X[:n + 1]).reshape(n + 1, m.nx)
    Z = np.array(Z[:n + 1]).reshape(n + 1, m.nz)
    u_last = U[-1] if U else u_idle
    Y = Y[:n] + [plant.output(X[-1], u_last, n * m.dt)]
    refs = {}
    if ref_names and R:
        Rm = np.array(R[:n])
        refs = {name: Rm[:, i] for i, name in enumerate(ref_names)}
    return LoopResult(t=np.arange(n + 1) * m.dt, X=X, U=np.array(U).reshape(n, m.nu),
                      Y=np.array(Y).reshape(n + 1, len(m.outputs)), Z=Z, refs=refs, infos=infos,
                      steps_requested=sim.steps, status=status, message=message, setup_time=setup)


def closed_loop_cost(problem: Problem, res: LoopResult) -> float:
    """Sum of the stage cost along the closed loop, k = 0..steps-1."""
    if problem.objective is None or res.steps == 0:
        return 0.0
    m = problem.model
    l = problem.objective.stage.map(res.steps)
    vals = l(res.t[:-1].reshape(1, -1), res.X[:-1].T, res.Z[:-1].T, res.U.T, np.tile(m.p_values, (res.steps, 1)).T)
    return float(np.sum(np.array(vals)))


def constraint_violation(problem: Problem, res: LoopResult) -> float:
    """The largest amount by which the closed loop violates a bound or a path constraint (0 if none)."""
    m = problem.model
    worst = 0.0

    def over(vals, lb, ub):
        if vals.size == 0:
            return 0.0
        return float(np.max(np.maximum(np.maximum(lb - vals, vals - ub), 0.0), initial=0.0))

    if res.steps:
        worst = max(worst, over(res.U, *m.bounds["u"]), over(res.X[1:], *m.bounds["x"]))
        if m.nz:
            worst = max(worst, over(res.Z[1:], *m.bounds["z"]))
        obj = problem.objective
        if obj is not None and obj.path.n:
            for k in range(res.steps):
                g = np.array(obj.path.fn(res.t[k], res.X[k], res.Z[k], res.U[k], m.p_values)).ravel()
                rows = obj.path.uses_input if k == 0 else np.ones(obj.path.n, dtype=bool)
                worst = max(worst, over(g[rows], obj.path.lb[rows], obj.path.ub[rows]))
    return worst
