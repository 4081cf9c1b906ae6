"""The estimator of a spec and the plant's noise: built from the `estimator:` and `simulation.noise:`
sections against the controller's model, every name and matrix checked at its place in the spec."""

from __future__ import annotations

import time

import numpy as np

from hilo_cli.errors import SpecError, dotted, suggest
from hilo_cli.model.matrices import weight_matrix


def _names(given, known: list[str], what: str, smap, path: tuple) -> None:
    for name in given:
        if name not in known:
            where = path + (name,)
            raise SpecError(f"'{name}' is not {what}", smap.locate(where, key=True), dotted(where),
                            hint=suggest(name, known) or f"{what.split(' of ')[0]}s: {', '.join(known) or 'none'}")


def _covariance(raw, n: int, name: str, problem, definite: bool) -> np.ndarray:
    path = ("estimator", name)
    M = weight_matrix(raw, n, problem.smap, path, problem.files)
    if definite and np.min(np.linalg.eigvalsh(M)) <= 0:
        raise SpecError(f"{name} must be positive definite (its smallest eigenvalue is "
                        f"{np.min(np.linalg.eigvalsh(M)):.3g})", problem.smap.locate(path), dotted(path),
                        hint="give every variance a positive value")
    return M


def build_estimator(problem):
    """The problem's estimator (KalmanFilter or UnscentedKalmanFilter), or None without an estimator section."""
    est = problem.spec.estimator
    if est is None:
        return None
    from hilo_cli.estimation.kalman import KalmanFilter
    from hilo_cli.estimation.system import EstimationSystem
    from hilo_cli.estimation.ukf import UnscentedKalmanFilter

    m, smap = problem.model, problem.smap
    if m.nz:
        raise SpecError("the Kalman filters need a model without algebraic variables", smap.locate(("estimator",)),
                        "estimator")
    if est.measurements is not None:
        _names(est.measurements, list(m.outputs), "an output of the model", smap, ("estimator", "measurements"))
    elif not m.outputs:
        raise SpecError("the model has no outputs to measure", smap.locate(("estimator",)), "estimator",
                        hint="declare model.outputs (what the sensors give)")
    _names(est.x0, list(m.states), "a state of the model", smap, ("estimator", "x0"))
    system = EstimationSystem(m, est.measurements)
    x0 = m.x0.copy()
    for name, v in est.x0.items():
        x0[m.states.index(name)] = v
    P0 = _covariance(est.P0, m.nx, "P0", problem, True)
    Q = _covariance(est.Q, m.nx, "Q", problem, est.type == "pf")  # the particles draw their noise from it
    R = _covariance(est.R, system.ny, "R", problem, True)
    if est.type == "pf":
        from hilo_cli.estimation.particle import ParticleFilter

        return ParticleFilter(system, x0, P0, Q, R, particles=est.particles, resampling=est.resampling,
                              threshold=est.threshold, roughening=est.roughening, seed=est.seed)
    if est.type == "ukf":
        try:
            return UnscentedKalmanFilter(system, x0, P0, Q, R, alpha=est.alpha, beta=est.beta, kappa=est.kappa)
        except ValueError as e:
            raise SpecError(str(e), smap.locate(("estimator", "kappa")), "estimator.kappa") from None
    at = (x0, m.u_rest) if est.type == "kf" else None
    return KalmanFilter(system, x0, P0, Q, R, linearize_at=at)


class PlantNoise:
    """Seeded noise: w after each step (per state), v on each measurement (per output)."""

    def __init__(self, problem, measured: list[str]):
        noise, m, smap = problem.spec.simulation.noise, problem.model, problem.smap
        self.process, self.measurement = np.zeros(m.nx), np.zeros(len(measured))
        self.rng = np.random.default_rng(0)
        if noise is None:
            return
        path = ("simulation", "noise")
        _names(noise.process, list(m.states), "a state of the model", smap, path + ("process",))
        _names(noise.measurement, measured, "a measured output", smap, path + ("measurement",))
        for group, values in (("process", noise.process), ("measurement", noise.measurement)):
            for name, std in values.items():
                if not np.isfinite(std) or std < 0:
                    where = path + (group, name)
                    raise SpecError(f"a standard deviation is >= 0, got {std}", smap.locate(where), dotted(where))
        self.process = np.array([noise.process.get(s, 0.0) for s in m.states])
        self.measurement = np.array([noise.measurement.get(o, 0.0) for o in measured])
        self.rng = np.random.default_rng(noise.seed)

    def w(self) -> np.ndarray:
        return self.process * self.rng.standard_normal(len(self.process))

    def v(self) -> np.ndarray:
        return self.measurement * self.rng.standard_normal(len(self.measurement))


class Sensors:
    """The loop's view of the plant when it is measured: noisy measurements, the estimator's update and
    prediction, and the columns it adds to the trajectory (meas_<output>, est_<state>, std_<state>)."""

    def __init__(self, problem, estimator):
        self.est, m = estimator, problem.model
        self.states = list(m.states)
        self.measured = estimator.sys.measurements if estimator is not None else list(m.outputs)
        self.index = [list(m.outputs).index(n) for n in self.measured]
        self.noise = PlantNoise(problem, self.measured)
        self.times: list[float] = []

    @classmethod
    def of(cls, problem):
        """None when the loop sees the true state and nothing is noisy."""
        est = build_estimator(problem)
        if est is None and problem.spec.simulation.noise is None:
            return None
        return cls(problem, est)

    def estimate(self, plant, x, u_prev, t: float, trace, k: int) -> np.ndarray:
        """What the controller gets at step k: the estimate after this step's measurement (the true state
        when there is no estimator)."""
        y = plant.output(x, u_prev, t)[self.index] + self.noise.v()
        cols = {f"meas_{n}": v for n, v in zip(self.measured, y)}
        seen = x
        if self.est is not None:
            start = time.perf_counter()
            self.est.update(y, u_prev, t)
            self.times.append(time.perf_counter() - start)
            seen = self.est.x.copy()
            std = np.sqrt(np.maximum(np.diag(self.est.P), 0.0))
            cols.update({f"est_{s}": v for s, v in zip(self.states, seen)})
            cols.update({f"std_{s}": v for s, v in zip(self.states, std)})
            if hasattr(self.est, "ess"):  # a particle filter: its effective sample size, before resampling
                cols["pf_ess"] = self.est.ess
        for key, val in cols.items():
            trace.extra.setdefault(key, [np.nan] * k).append(float(val))
        return seen

    def after_step(self, x, u, t: float) -> np.ndarray:
        """The plant's state with its process noise, and the estimator's prediction to the next sample."""
        if self.est is not None:
            start = time.perf_counter()
            self.est.predict(u, t)
            self.times[-1] += time.perf_counter() - start
        return x + self.noise.w()
