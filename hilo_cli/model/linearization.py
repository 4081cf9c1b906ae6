"""Linearization of a model about a point or a computed equilibrium, to continuous and discrete (A, B, C, D)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import scipy.linalg

from hilo_cli.model.dynamic_model import DynamicModel


def _dense(fn, *args) -> list[np.ndarray]:
    return [np.array(v, dtype=float).reshape(v.shape) for v in fn(*args)]


def linearize(model: DynamicModel, x, u, z=None, p=None, t: float = 0.0) -> dict:
    """Jacobians at (t, x, z, u, p). For a DAE the algebraic variables are eliminated through the implicit
    function theorem (index 1: dg/dz is invertible). For a discrete model A and B are those of x(k+1).
    Without declared outputs, C = I and D = 0 (all states measured)."""
    m = model
    z = m.z0 if z is None else np.asarray(z, float)
    p = m.p_values if p is None else np.asarray(p, float)
    h = m.h if m.outputs else m.x
    jac = ca.Function("linearization", [m.t, m.x, m.z, m.u, m.p], [
        ca.jacobian(m.f, m.x), ca.jacobian(m.f, m.u), ca.jacobian(h, m.x), ca.jacobian(h, m.u),
        ca.jacobian(m.f, m.z), ca.jacobian(m.g, m.x), ca.jacobian(m.g, m.u), ca.jacobian(m.g, m.z),
        ca.jacobian(h, m.z)])
    A, B, C, D, fz, gx, gu, gz, hz = _dense(jac, t, np.asarray(x, float), z, np.asarray(u, float), p)
    if m.nz:
        dz_dx = -np.linalg.solve(gz, gx)
        dz_du = -np.linalg.solve(gz, gu)
        A, B = A + fz @ dz_dx, B + fz @ dz_du
        C, D = C + hz @ dz_dx, D + hz @ dz_du
    return {"A": A, "B": B, "C": C, "D": D, "time": m.time, "dt": m.dt}


def zero_order_hold(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact discretization of x' = Ax + Bu with u held over dt."""
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = scipy.linalg.expm(M * dt)
    return E[:n, :n], E[:n, n:]


def equilibrium(model: DynamicModel, u, x_guess=None, z_guess=None, p=None, t: float = 0.0) -> np.ndarray:
    """A state with f(x, u) = 0 (continuous) or x = f(x, u) (discrete) for the given input, by Newton's method
    from x_guess. Raises ValueError when Newton does not converge."""
    m = model
    p = m.p_values if p is None else np.asarray(p, float)
    xg = m.x0 if x_guess is None else np.asarray(x_guess, float)
    zg = m.z0 if z_guess is None else np.asarray(z_guess, float)
    res = m.f if m.time == "continuous" else m.f - m.x
    w = ca.vertcat(m.x, m.z)
    fn = ca.Function("eq", [w, ca.vertcat(m.t, m.u, m.p)], [ca.vertcat(res, m.g)])
    try:
        rf = ca.rootfinder("equilibrium", "newton", fn, {"abstol": 1e-12, "max_iter": 100, "error_on_fail": False})
    except RuntimeError as e:
        if "singular" not in str(e):
            raise
        raise ValueError("no equilibrium can be computed: the Jacobian is structurally singular (some states "
                         "do not settle, e.g. positions that grow with a speed); give the full point with --at "
                         "instead") from None
    sol = np.array(rf(np.concatenate([xg, zg]), np.concatenate([[t], np.asarray(u, float), p]))).ravel()
    r = np.array(fn(sol, np.concatenate([[t], np.asarray(u, float), p]))).ravel()
    if not np.all(np.isfinite(sol)) or np.max(np.abs(r), initial=0.0) > 1e-8:
        raise ValueError(f"no equilibrium found from the given guess (residual {np.max(np.abs(r)):.3g}); the "
                         "system may have none for this input, or a singular Jacobian there")
    return sol[:m.nx]
