"""LQR: infinite horizon (discrete or continuous Riccati equation) and finite horizon (backward recursion),
about a set point where a nonlinear model is linearized."""

from __future__ import annotations

import time
from pathlib import Path

import casadi as ca
import numpy as np

from hilo_cli.dynamics import DynamicModel
from hilo_cli.errors import SpecError, suggest
from hilo_cli.linearization import linearize, zero_order_hold
from hilo_cli.loader import SourceMap
from hilo_cli.matrices import weight_matrix
from hilo_cli.nmpc import SolveInfo


def set_point(ctrl, model: DynamicModel, smap: SourceMap) -> tuple[np.ndarray, np.ndarray]:
    xr, ur = np.zeros(model.nx), np.zeros(model.nu)
    for key, names, arr in (("x_ref", model.states, xr), ("u_ref", model.inputs, ur)):
        for name, v in getattr(ctrl, key).items():
            if name not in names:
                raise SpecError(f"'{name}' is not one of the model's {'states' if key == 'x_ref' else 'inputs'}",
                                smap.locate(("controller", key, name), key=True), f"controller.{key}.{name}",
                                hint=suggest(name, names))
            arr[names.index(name)] = v
    return xr, ur


def discrete_linear(model: DynamicModel, xr, ur, smap: SourceMap, kind: str = "discrete"):
    """(A, B, c) of the model about (xr, ur) in deviation variables: dx+ = A dx + B du + c (discrete) or
    dx' = A dx + B du + c (continuous, with kind='continuous'). c is zero at an equilibrium."""
    if model.nz:
        raise SpecError("linear controllers need a model without algebraic variables",
                        smap.locate(("model", "algebraic")), "model.algebraic",
                        hint="eliminate them by definitions, or use an nmpc controller")
    lin = linearize(model, xr, ur)
    A, B = lin["A"], lin["B"]
    f = ca.Function("f", [model.t, model.x, model.z, model.u, model.p], [model.f])
    fr = np.array(f(0.0, xr, model.z0, ur, model.p_values)).ravel()
    c = fr - xr if model.time == "discrete" else fr
    if model.time == "continuous" and kind == "discrete":
        if np.max(np.abs(c), initial=0.0) > 1e-9:
            raise SpecError(f"the set point is no equilibrium (dx/dt = {np.array2string(fr, precision=4)} there)",
                            smap.locate(("controller", "x_ref")), "controller.x_ref",
                            hint="choose x_ref and u_ref with f(x_ref, u_ref) = 0 ('hilo linearize --equilibrium' "
                                 "finds one)")
        A, B = zero_order_hold(A, B, model.dt)
        c = np.zeros(model.nx)
    if model.time == "discrete" and kind == "continuous":
        raise SpecError("a continuous Riccati equation needs a continuous-time model",
                        smap.locate(("controller", "riccati")), "controller.riccati", hint="use riccati: discrete")
    return A, B, c


def weights(ctrl, model: DynamicModel, smap: SourceMap, base_dir: Path):
    Q = weight_matrix(ctrl.Q, model.nx, smap, ("controller", "Q"), base_dir)
    R = weight_matrix(ctrl.R, model.nu, smap, ("controller", "R"), base_dir)
    if np.min(np.linalg.eigvalsh(R)) <= 0:
        raise SpecError("R must be positive definite", smap.locate(("controller", "R")), "controller.R")
    return Q, R


def riccati_gain(A, B, Q, R, kind: str, smap: SourceMap):
    import scipy.linalg as sl

    try:
        if kind == "continuous":
            P = sl.solve_continuous_are(A, B, Q, R)
            K = np.linalg.solve(R, B.T @ P)
        else:
            P = sl.solve_discrete_are(A, B, Q, R)
            K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    except (np.linalg.LinAlgError, ValueError) as e:
        raise SpecError(f"the Riccati equation has no stabilizing solution ({e})", smap.locate(("controller",)),
                        "controller", hint="check that (A, B) is stabilizable and Q detectable") from None
    return K, P


def finite_horizon_gains(A, B, Q, R, P, N: int) -> list[np.ndarray]:
    """K_0..K_{N-1} of the backward Riccati recursion for the cost sum x'Qx + u'Ru + x_N'P x_N."""
    gains = []
    S = P
    for _ in range(N):
        K = np.linalg.solve(R + B.T @ S @ B, B.T @ S @ A)
        S = Q + A.T @ S @ (A - B @ K)
        gains.append(K)
    return gains[::-1]


class LQRController:
    def __init__(self, ctrl, model: DynamicModel, smap: SourceMap, base_dir: Path, steps: int):
        self.xr, self.ur = set_point(ctrl, model, smap)
        Q, R = weights(ctrl, model, smap, base_dir)
        if ctrl.horizon is None:
            A, B, _ = discrete_linear(model, self.xr, self.ur, smap, ctrl.riccati)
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
            A, B, _ = discrete_linear(model, self.xr, self.ur, smap, "discrete")
            P = Q if ctrl.P is None else weight_matrix(ctrl.P, model.nx, smap, ("controller", "P"), base_dir)
            self.gains = finite_horizon_gains(A, B, Q, R, P, ctrl.horizon)
            self.K = self.gains[0]
        self.k = 0

    def solve(self, x: np.ndarray, t: float = 0.0, z0=None) -> tuple[np.ndarray, SolveInfo]:
        start = time.perf_counter()
        K = self.K if self.gains is None else self.gains[min(self.k, len(self.gains) - 1)]
        u = self.ur - K @ (x - self.xr)
        self.k += 1
        return u, SolveInfo(True, "ok", 0, time.perf_counter() - start, float("nan"))
