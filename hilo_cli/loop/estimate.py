"""The loop's sensors: the plant's noise (`simulation.noise:`), the noisy measurements, and the estimator
(loop/estimators.py) updated and predicted at each step, its estimate what the controller gets."""

from __future__ import annotations

import time

import numpy as np

from hilo_cli.errors import HiloError, SpecError, dotted
from hilo_cli.estimation.consistency import step_columns
from hilo_cli.loop.estimators import build_estimator, check_names
from hilo_cli.model.matrices import weight_matrix


class EstimatorFailed(HiloError):
    """The estimate is not finite (exit 1: the run ends there, its steps kept)."""


class PlantNoise:
    """Seeded noise: w after each step (over the states), v on each measurement (over the measured outputs),
    from standard deviations by name (independent) or full covariances (drawn through a square root)."""

    def __init__(self, problem, measured: list[str]):
        noise, m = problem.spec.simulation.noise, problem.model
        self.process, self.measurement = np.zeros(m.nx), np.zeros(len(measured))
        self.process_root = self.measurement_root = None
        self.rng = np.random.default_rng(0)
        if noise is None:
            return
        self.process, self.process_root = self._group(problem, "process", list(m.states), "a state of the model")
        self.measurement, self.measurement_root = self._group(problem, "measurement", measured, "a measured output")
        self.rng = np.random.default_rng(noise.seed)

    @staticmethod
    def _group(problem, group: str, names: list[str], what: str):
        """(standard deviations, None) from the names' dict, or (zeros, a root L with L L' = the covariance)."""
        noise, smap, path = problem.spec.simulation.noise, problem.smap, ("simulation", "noise")
        by_name, cov = getattr(noise, group), getattr(noise, f"{group}_covariance")
        if cov is not None:
            where = path + (f"{group}_covariance",)
            if by_name:
                raise SpecError(f"give {group} or {group}_covariance, not both", smap.locate(where, key=True),
                                dotted(where))
            M = weight_matrix(cov, len(names), smap, where, problem.files, what="covariance")
            lam, V = np.linalg.eigh(M)
            return np.zeros(len(names)), V * np.sqrt(np.maximum(lam, 0.0))
        check_names(by_name, names, what, smap, path + (group,))
        for name, std in by_name.items():
            if not np.isfinite(std) or std < 0:
                where = path + (group, name)
                raise SpecError(f"a standard deviation is >= 0, got {std}", smap.locate(where), dotted(where))
        return np.array([by_name.get(n, 0.0) for n in names]), None

    def w(self) -> np.ndarray:
        z = self.rng.standard_normal(len(self.process))
        return self.process * z if self.process_root is None else self.process_root @ z

    def v(self) -> np.ndarray:
        z = self.rng.standard_normal(len(self.measurement))
        return self.measurement * z if self.measurement_root is None else self.measurement_root @ z


class Sensors:
    """The loop's view of the plant when it is measured: noisy measurements, the estimator's update and
    prediction, and the columns it adds to the trajectory (meas_<output>, est_<state>, std_<state>, nees,
    nis); ``times``: the estimator's update and prediction of each step, in seconds."""

    def __init__(self, problem, estimator):
        self.est, m = estimator, problem.model
        self.nx = m.nx
        self.states = estimator.sys.names if estimator is not None else list(m.states)
        self.measured = estimator.sys.measurements if estimator is not None else list(m.outputs)
        self.index = [list(m.outputs).index(n) for n in self.measured]
        self.noise = PlantNoise(problem, self.measured)
        self.times: list[float] = []
        self.failures = 0  # steps whose estimator reported a failure (an unsolved window), the estimate kept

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
            if not np.all(np.isfinite(self.est.x)):
                raise EstimatorFailed(f"the estimate is not finite at step {k} (t = {t:g})")
            if not getattr(self.est, "success", True):  # a moving horizon window that was not solved
                self.failures += 1
            std = np.sqrt(np.maximum(np.diag(self.est.P), 0.0))
            cols.update({f"est_{s}": v for s, v in zip(self.states, self.est.x)})
            cols.update({f"std_{s}": v for s, v in zip(self.states, std)})
            if hasattr(self.est, "ess"):  # a particle filter: its effective sample size, before resampling
                cols["pf_ess"] = self.est.ess
            cols.update(step_columns(self.est, x))  # nees against the true state, nis of the update
            seen = self.est.x[:self.nx].copy()  # the states; estimated parameters stay with the estimator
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
