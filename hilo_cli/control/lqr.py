"""LQR: infinite horizon (discrete or continuous Riccati equation) and finite horizon (backward recursion),
about a set point where a nonlinear model is linearized."""

from __future__ import annotations

import time

import numpy as np

from hilo_cli.control.base import ControllerKind, Problem, SolveInfo
from hilo_cli.control.linear_design import (
    finite_horizon_gains,
    linear_about,
    quadratic_stage_costs,
    riccati_gain,
    set_point,
    weights,
)
from hilo_cli.errors import SpecError
from hilo_cli.load.data_files import DataFiles
from hilo_cli.load.source_map import SourceMap
from hilo_cli.model.dynamic_model import DynamicModel
from hilo_cli.model.matrices import weight_matrix


class LQRController(ControllerKind):
    def __init__(self, ctrl, model: DynamicModel, smap: SourceMap, files: DataFiles, steps: int):
        self.xr, self.ur = set_point(ctrl, model, smap)
        Q, R = weights(ctrl, model, smap, files)
        if ctrl.horizon is None:
            A, B, _ = linear_about(model, self.xr, self.ur, smap, ctrl.riccati)
            self.K, self.P = riccati_gain(A, B, Q, R, ctrl.riccati, smap)
            self.gains = None
        else:
            if ctrl.riccati == "continuous":
                raise SpecError("a finite-horizon LQR is computed on the sampled model", smap.locate(
                    ("controller", "riccati")), "controller.riccati", hint="use riccati: discrete")
            if steps > ctrl.horizon:
                raise SpecError(f"a finite-horizon LQR has gains for {ctrl.horizon} steps, the run asks for {steps}",
                                smap.locate(("controller", "horizon")), "controller.horizon",
                                hint="set simulation.steps <= horizon, or drop horizon for the infinite one")
            A, B, _ = linear_about(model, self.xr, self.ur, smap, "discrete")
            P = Q if ctrl.P is None else weight_matrix(ctrl.P, model.nx, smap, ("controller", "P"), files)
            self.gains = finite_horizon_gains(A, B, Q, R, P, ctrl.horizon)
            self.K = self.gains[0]
        self.k = 0

    @classmethod
    def from_problem(cls, problem: Problem) -> "LQRController":
        return cls(problem.spec.controller, problem.model, problem.smap, problem.files, problem.spec.simulation.steps)

    @classmethod
    def stage_costs(cls, problem: Problem, res) -> np.ndarray:
        return quadratic_stage_costs(problem, res)

    def solve(self, x: np.ndarray, t: float = 0.0, z0=None) -> tuple[np.ndarray, SolveInfo]:
        start = time.perf_counter()
        K = self.K if self.gains is None else self.gains[min(self.k, len(self.gains) - 1)]
        u = self.ur - K @ (x - self.xr)
        self.k += 1
        return u, SolveInfo(True, "ok", 0, time.perf_counter() - start, float("nan"))
