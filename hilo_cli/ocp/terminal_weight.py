"""`weight: dare` in a terminal cost term over the states: the solution P of the discrete algebraic Riccati
equation of the model linearized at the term's reference (and the stage cost's input references), sampled
by a zero-order hold (exact for a linear model), with the stage cost's curvature there as its weights:
Q = (1/2) d2l/dx2, R = (1/2) d2l/du2, S = (1/2) d2l/dxdu. x_N'P x_N is then the cost of the infinite tail
under the LQR law, the classic terminal cost of a stabilizing MPC."""

from __future__ import annotations

import casadi as ca
import numpy as np

from hilo_cli.errors import SpecError, dotted
from hilo_cli.model.linearization import linearize, zero_order_hold
from hilo_cli.ocp.constraints import DT


def _number(e, model, what: str, smap, path) -> float:
    try:
        fn = ca.Function("ref", [model.t, model.p], [ca.SX(e)])
        return float(fn(0.0, model.p_values))
    except RuntimeError:
        raise SpecError(f"weight dare needs a reference of {what} that is a number or an expression of t and "
                        "the parameters (evaluated at t = 0)", smap.locate(path), dotted(path),
                        hint="give the terminal weight as a matrix") from None


def dare_weight(names: list[str], refs: list, stage: ca.SX, references: dict, model, smap, path: tuple) -> np.ndarray:
    """P over ``names`` (all the states, in any order) for the terminal term at ``path``."""
    import scipy.linalg as sl

    where = path + ("weight",)
    if sorted(names) != sorted(model.states) or len(names) != model.nx:
        raise SpecError(f"weight dare is for a term over all the states ({', '.join(model.states)})",
                        smap.locate(where), dotted(where), hint="list every state once in vars")
    x_ref = np.zeros(model.nx)
    for name, r in zip(names, refs):
        x_ref[model.states.index(name)] = _number(r, model, name, smap, where)
    u_ref = np.array([_number(references[u], model, u, smap, where) if u in references else 0.0
                      for u in model.inputs])
    xu = ca.vertcat(model.x, model.u)
    H = ca.Function("H", [model.t, model.x, model.z, model.u, model.p, DT], [ca.hessian(stage, xu)[0]])
    Hn = np.array(H(0.0, x_ref, model.z0, u_ref, model.p_values, model.dt)) / 2
    n = model.nx
    Q, R, S = Hn[:n, :n], Hn[n:, n:], Hn[:n, n:]
    lin = linearize(model, x_ref, u_ref)
    A, B = (lin["A"], lin["B"]) if model.time == "discrete" else zero_order_hold(lin["A"], lin["B"], model.dt)
    try:
        if model.nu == 0 or np.min(np.linalg.eigvalsh(R)) <= 0:
            raise ValueError("the stage cost has no positive definite weight on the inputs")
        P = sl.solve_discrete_are(A, B, Q, R, s=S)
    except (ValueError, np.linalg.LinAlgError) as e:
        raise SpecError(f"weight dare: the Riccati equation at the reference has no stabilizing solution ({e})",
                        smap.locate(where), dotted(where), hint="give the weight as a matrix") from None
    order = [model.states.index(nm) for nm in names]
    return P[np.ix_(order, order)]
