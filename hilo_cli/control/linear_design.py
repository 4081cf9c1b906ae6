"""Design helpers of the linear controllers (linear MPC, LQR): the set point, the model linearized and sampled
there, the weights, Riccati solutions, and the quadratic stage cost about the set point."""

from __future__ import annotations

import casadi as ca
import numpy as np

from hilo_cli.errors import SpecError, suggest
from hilo_cli.load.data_files import DataFiles
from hilo_cli.load.source_map import SourceMap
from hilo_cli.model.dynamic_model import DynamicModel
from hilo_cli.model.linearization import linearize, zero_order_hold
from hilo_cli.model.matrices import weight_matrix
from hilo_cli.ocp.rates import build_rates


def set_point(ctrl, model: DynamicModel, smap: SourceMap) -> tuple[np.ndarray, np.ndarray]:
    """(x_ref, u_ref) of a linear controller (zero where the spec names none)."""
    if not model.nu:
        raise SpecError(f"a {ctrl.type} controller needs a model with at least one input",
                        smap.locate(("model", "inputs")), "model.inputs", hint="declare the inputs it acts on")
    xr, ur = np.zeros(model.nx), np.zeros(model.nu)
    for key, names, arr in (("x_ref", model.states, xr), ("u_ref", model.inputs, ur)):
        for name, v in getattr(ctrl, key).items():
            if name not in names:
                raise SpecError(f"'{name}' is not one of the model's {'states' if key == 'x_ref' else 'inputs'}",
                                smap.locate(("controller", key, name), key=True), f"controller.{key}.{name}",
                                hint=suggest(name, names))
            arr[names.index(name)] = v
    return xr, ur


def linear_about(model: DynamicModel, xr, ur, smap: SourceMap, kind: str = "discrete"):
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


def weights(ctrl, model: DynamicModel, smap: SourceMap, files: DataFiles):
    """(Q, R). R must be positive definite, or, for linear MPC with a rate cost whose weight is positive
    definite over all inputs, positive semidefinite (R: 0 is move suppression alone, as in DMC or do-mpc's rterm
    without an input cost): the QP's Hessian in the inputs is positive definite either way."""
    Q = weight_matrix(ctrl.Q, model.nx, smap, ("controller", "Q"), files)
    R = weight_matrix(ctrl.R, model.nu, smap, ("controller", "R"), files)
    low = np.min(np.linalg.eigvalsh(R))
    if low > 0 or (low >= -1e-12 * max(1.0, np.abs(R).max()) and rates_definite(ctrl, model, smap, files)):
        return Q, R
    rated = hasattr(ctrl, "rate_cost")
    raise SpecError("R must be positive definite" + (", or positive semidefinite with a rate_cost whose weight is "
                                                     "positive definite over all inputs" if rated else ""),
                    smap.locate(("controller", "R")), "controller.R",
                    hint="add a rate_cost on every input, or a positive weight on each input in R" if rated else None)


def rates_definite(ctrl, model: DynamicModel, smap: SourceMap, files: DataFiles) -> bool:
    """Whether the controller's rate cost weighs every input change: its matrix S positive definite."""
    if not getattr(ctrl, "rate_cost", None):
        return False
    return bool(np.min(np.linalg.eigvalsh(build_rates(ctrl, model, smap, files).S)) > 0)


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


def quadratic_stage_costs(problem, res) -> np.ndarray:
    """(x - x_ref)'Q(x - x_ref) + (u - u_ref)'R(u - u_ref) per step of a closed loop."""
    c, m = problem.spec.controller, problem.model
    xr, ur = set_point(c, m, problem.smap)
    Q, R = weights(c, m, problem.smap, problem.files)
    dx, du = res.X[:-1] - xr, res.U - ur
    return np.einsum("ki,ij,kj->k", dx, Q, dx) + np.einsum("ki,ij,kj->k", du, R, du)


def rate_stage_costs(problem, res) -> np.ndarray:
    """(u_k - u_{k-1})'S(u_k - u_{k-1}) per step of a closed loop, u_{-1} = model.u0 (zeros without rate_cost)."""
    c, m = problem.spec.controller, problem.model
    if not getattr(c, "rate_cost", None):
        return np.zeros(res.steps)
    S = build_rates(c, m, problem.smap, problem.files).S
    dU = np.diff(np.vstack([m.u_before, res.U[:res.steps]]), axis=0)
    return np.einsum("ki,ij,kj->k", dU, S, dU)
