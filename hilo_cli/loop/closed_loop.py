"""Runner: the closed loop of a problem's controller and its simulated plant."""

from __future__ import annotations

import signal
import threading
import time
from dataclasses import dataclass, field
from typing import Callable

import casadi as ca
import numpy as np

from hilo_cli.control.base import SolveInfo, build_controller, solver_message
from hilo_cli.errors import HiloError
from hilo_cli.loop.estimate import Sensors
from hilo_cli.loop.inputs import input_schedule
from hilo_cli.loop.problem import Problem
from hilo_cli.model.plant import Plant
from hilo_cli.ocp.constraints import DT


@dataclass
class LoopResult:
    t: np.ndarray  # completed steps + 1
    X: np.ndarray  # (steps + 1) x nx
    U: np.ndarray  # steps x nu
    Y: np.ndarray  # (steps + 1) x ny, declared outputs
    Z: np.ndarray  # (steps + 1) x nz
    refs: dict  # column name -> values at t[:-1]
    dt: np.ndarray = field(default_factory=lambda: np.zeros(0))  # the interval of each step
    extra: dict = field(default_factory=dict)  # controller values per step (path variable, slack, PID error)
    infos: list = field(default_factory=list)  # SolveInfo per step (empty without a controller)
    steps_requested: int = 0
    status: str = "completed"  # completed | interrupted | solver_failure | simulation_failure | estimator_failure
    message: str = ""
    setup_time: float = 0.0
    stop_signal: int | None = None  # the signal that interrupted the run (SIGINT, SIGTERM)
    model_error: np.ndarray | None = None  # steps x nx: plant's x_{k+1} minus the model's prediction from x_k, u_k
    estimator_times: np.ndarray | None = None  # per step: the estimator's update and prediction, seconds
    estimator_failures: int = 0  # steps whose estimator failed (an unsolved window; its estimate was used)
    diagnosis: dict | None = None  # the first failed solve: its likely cause (loop/infeasibility.py)

    @property
    def steps(self) -> int:
        return len(self.U)

    @property
    def success(self) -> bool:
        return self.status == "completed" and all(i.success for i in self.infos) and not self.estimator_failures


def _reference_fn(problem: Problem):
    """Columns ref_<var> for the NMPC's stage-cost references that depend only on time, parameters and
    the path variable (recorded as the controller saw them: held at the path's end)."""
    obj = problem.objective
    if obj is None or not obj.references:
        return [], None
    m, plant = problem.controller_model, problem.model
    theta = m.x[plant.nx:]
    names, exprs = [], []
    for name, e in obj.references.items():
        if ca.depends_on(e, ca.vertcat(m.x[:plant.nx], m.u, m.z, DT)):
            continue
        names.append(f"ref_{name}")
        exprs.append(e)
    if not names:
        return [], None
    return names, ca.Function("refs", [m.t, theta, m.p], [ca.vertcat(*exprs)])


class _ModelError:
    """Where the plant is not the controller's model: each step, the model's own prediction of the next
    state from the plant's state and the applied input, against what the plant did."""

    def __init__(self, problem: Problem):
        sim, m = problem.spec.simulation, problem.model
        self.plant = Plant(m, "auto", sim.abstol, sim.reltol) if problem.plant_differs else None
        self.errors: list[np.ndarray] = []

    def add(self, x: np.ndarray, z: np.ndarray, u: np.ndarray, t: float, dt: float, x_next: np.ndarray) -> None:
        if self.plant is None:
            return
        self.plant.z = z.copy() if len(z) == self.plant.model.nz else self.plant.z
        try:
            self.errors.append(x_next - self.plant.step(x, u, t, dt))
        except RuntimeError:  # the model cannot follow the plant there: no prediction
            self.errors.append(np.full(len(x), np.nan))

    def result(self, n: int, nx: int) -> np.ndarray | None:
        return None if self.plant is None else np.array(self.errors[:n]).reshape(n, nx)


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)  # Ctrl-C, and what CI timeouts and `kill` send


class _StopRequest:
    """Ctrl-C or SIGTERM during a run finishes the step under way and then stops the loop: a solver is never
    cut off midway (CasADi would report that as a solver failure) and no half-computed input is applied. A
    second signal stops at once (the finished steps are still kept)."""

    def __init__(self):
        self.requested = False
        self.signal: int | None = None
        self._old: dict = {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for s in STOP_SIGNALS:
                self._old[s] = signal.signal(s, self._handle)
        return self

    def _handle(self, signum, frame):
        if self.requested:  # a second signal: stop at once
            raise KeyboardInterrupt
        self.requested, self.signal = True, signum

    def __exit__(self, *exc):
        for s, old in self._old.items():
            signal.signal(s, old)
        return False


def run_closed_loop(problem: Problem, on_step: Callable[[int, SolveInfo | None], None] | None = None,
                    controller=None, checkpoint: Callable[[LoopResult], None] | None = None,
                    checkpoint_every: float = 30.0) -> LoopResult:
    """The closed loop of the problem's controller (or ``controller``) and plant. ``on_step(k, info)`` after
    each step; ``checkpoint(result so far)`` every ``checkpoint_every`` seconds of the loop (status
    'running'), so that a run that is killed keeps what it did."""
    with _StopRequest() as stop:
        return _run(problem, on_step, controller, stop, checkpoint, checkpoint_every)


class _Trace:
    """What the loop records, step by step, and the LoopResult made of it."""

    def __init__(self, x: np.ndarray, z: np.ndarray):
        self.X, self.U, self.Y, self.Z, self.R, self.DT, self.infos = [x], [], [], [z], [], [], []
        self.extra: dict[str, list] = {}

    def add(self, k: int, info, u, y, ref, x, z, dt) -> None:
        if info is not None:
            for key, val in info.extra.items():
                self.extra.setdefault(key, [np.nan] * k).append(val)
        self.Y.append(y)
        if ref is not None:
            self.R.append(ref)
        self.U.append(u)
        self.X.append(x)
        self.DT.append(dt)
        self.Z.append(z)

    def result(self, m, y_last, ref_names, **fields) -> LoopResult:
        n = len(self.U)
        X = np.array(self.X[:n + 1]).reshape(n + 1, m.nx)
        Z = np.array(self.Z[:n + 1]).reshape(n + 1, m.nz)
        Y = self.Y[:n] + [y_last]
        refs = {}
        if ref_names and self.R:
            Rm = np.array(self.R[:n])
            refs = {name: Rm[:, i] for i, name in enumerate(ref_names)}
        fixed = all(d == m.dt for d in self.DT[:n])
        times = np.arange(n + 1) * m.dt if fixed else np.concatenate([[0.0], np.cumsum(self.DT[:n])])
        return LoopResult(t=times, X=X, U=np.array(self.U).reshape(n, m.nu),
                          Y=np.array(Y).reshape(n + 1, len(m.outputs)), Z=Z, refs=refs, dt=np.array(self.DT[:n]),
                          extra={k: np.array(v[:n]) for k, v in self.extra.items()}, infos=self.infos, **fields)


def _run(problem: Problem, on_step, controller, stop: _StopRequest, checkpoint=None,
         checkpoint_every: float = 30.0) -> LoopResult:  # long: the loop's steps read best in one place
    spec, m = problem.spec, problem.model
    sim = spec.simulation
    t_setup = time.perf_counter()
    truth = problem.plant_model if problem.plant_model is not None else m
    plant = Plant(truth, sim.integrator, sim.abstol, sim.reltol, problem.plant_p,
                  outputs_of=m if truth is not m else None)
    meter = _ModelError(problem)
    if controller is None:
        controller = build_controller(problem)
    sensors = Sensors.of(problem)
    schedule = input_schedule(problem)
    setup = time.perf_counter() - t_setup
    ref_names, ref_fn = _reference_fn(problem)
    x = m.x0.copy()
    u_idle = m.u_rest
    status, message, diagnosis = "completed", "", None
    try:
        z = plant.consistent_z(x, u_idle, 0.0) if m.nz else np.zeros(0)
    except RuntimeError as e:  # CasADi's rootfinder: no algebraic state consistent with x0
        z, status = m.z0.copy(), "simulation_failure"
        message = f"no algebraic variables consistent with the initial state: {solver_message(e)}"
    trace = _Trace(x, z)
    t, last_checkpoint = 0.0, time.monotonic()
    u_prev = u_idle
    try:
        for k in range(sim.steps if status == "completed" else 0):
            info = None
            try:
                x_seen = x if sensors is None else sensors.estimate(plant, x, u_prev, t, trace, k)
            except HiloError as e:  # a non-finite estimate, the particles lost
                status, message = "estimator_failure", str(e)
                break
            if controller is not None:
                u, info = controller.solve(x_seen, t, z)
                trace.infos.append(info)
                if diagnosis is None and not info.success:
                    diagnosis = _diagnose(problem, controller, k, t, x_seen)
                if not info.success and sim.on_solver_failure == "stop":
                    status = "solver_failure"
                    message = f"the solver failed at step {k} (t = {t:g}): {info.status}"
                    break
                if not info.success:  # a failed iterate can lie anywhere: the actuators saturate at the bounds
                    u = np.clip(u, *m.bounds["u"])
            else:
                u = u_idle if schedule is None else schedule(t)
            dt = m.dt if info is None or info.dt is None else info.dt
            y = plant.output(x, u, t)
            ref = None
            if ref_fn is not None:
                theta = [info.extra[n] for n in problem.controller_model.states[m.nx:]] if info else []
                ref = np.array(ref_fn(t, theta, m.p_values)).ravel()
            x_before, z_before = x, plant.z.copy()
            try:
                x = plant.step(x, u, t, dt)
            except RuntimeError as e:  # CasADi's integrators raise when they fail (a blow-up, a singular DAE)
                status = "simulation_failure"
                message = f"the plant's simulation failed in step {k}: {solver_message(e)}"
                break
            if sensors is not None:
                x = sensors.after_step(x, u, t)
            u_prev = u
            meter.add(x_before, z_before, u, t, dt, x)
            trace.add(k, info, u, y, ref, x, plant.z.copy() if m.nz else np.zeros(0), dt)
            t = t + dt if info is not None and info.dt is not None else (k + 1) * m.dt
            if not np.all(np.isfinite(x)):
                status, message = "simulation_failure", f"the plant state is not finite after step {k}"
                break
            if on_step is not None:
                on_step(k, info)
            if checkpoint is not None and time.monotonic() - last_checkpoint >= checkpoint_every:
                y_now = plant.output(x, u, t)
                checkpoint(trace.result(m, y_now, ref_names, steps_requested=sim.steps, status="running",
                                        message=f"running: {k + 1} of {sim.steps} steps done", setup_time=setup))
                last_checkpoint = time.monotonic()
            if stop.requested:
                raise KeyboardInterrupt
    except KeyboardInterrupt:
        by = "SIGTERM" if stop.signal == signal.SIGTERM else "the user"
        status, message = "interrupted", f"stopped by {by} after {len(trace.U)} of {sim.steps} steps"
    n = len(trace.U)
    y_last = plant.output(np.array(trace.X[n]), trace.U[-1] if n else u_idle, t)
    stopped_by = stop.signal or (signal.SIGINT if status == "interrupted" else None)
    times = np.array(sensors.times[:n]) if sensors is not None and sensors.est is not None else None
    failures = sensors.failures if sensors is not None else 0
    if failures and status == "completed":
        message = f"the estimator failed at {failures} of {n} steps (a moving horizon window not solved)"
    return trace.result(m, y_last, ref_names, steps_requested=sim.steps, status=status, message=message,
                        setup_time=setup, stop_signal=stopped_by, model_error=meter.result(n, m.nx),
                        estimator_times=times, estimator_failures=failures, diagnosis=diagnosis)


def _diagnose(problem: Problem, controller, k: int, t: float, x: np.ndarray) -> dict | None:
    """Why the run's first failed solve (step k) failed, where the controller has an NLP to ask (NMPC)."""
    from hilo_cli.loop.infeasibility import diagnose_step

    try:
        return diagnose_step(problem, controller, k, t, x)
    except Exception as e:  # noqa: BLE001 - an explanation must never cost the run its results
        return {"step": k, "t": float(t), "feasible": None, "causes": [], "outside": [],
                "words": f"the feasibility check failed ({type(e).__name__}: {str(e).strip()[:120]})"}
