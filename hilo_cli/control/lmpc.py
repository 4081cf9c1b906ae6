"""Linear MPC: a sparse QP over the horizon, built once and solved each sample by a CasADi conic solver.

In deviation variables dx = x - x_ref, du = u - u_ref of the (linearized, sampled) model dx+ = A dx + B du + c:
minimize sum_{k<N} dx_k'Q dx_k + du_k'R du_k + dx_N'P dx_N subject to the dynamics, dx_0 = x_hat - x_ref,
the input bounds on u_0..u_{N-1} and the state bounds on x_1..x_N. The affine term c is zero at an
equilibrium; a discrete model may have a set point that is none.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.sparse as sp

from hilo_cli.control.base import ControllerKind, Problem, Size, SolveInfo, solver_message
from hilo_cli.control.linear_design import linear_about, quadratic_stage_costs, riccati_gain, set_point, weights
from hilo_cli.control.qp_options import qp_options
from hilo_cli.errors import SpecError
from hilo_cli.model.matrices import weight_matrix

# variables of the QP without --allow-large (loop/limits.py): the dense active-set solvers grow with their cube
# (DAQP took 0.07 s a step at 400 variables, 9 s at 2,000), the sparse ones far less
MAX_QP_VARIABLES = {"daqp": 1_000, "qpoases": 1_000, "qrqp": 1_000, "osqp": 100_000, "hpipm": 100_000}


@dataclass
class LinearMPCData:
    """The problem in deviation variables: dynamics (A, B, c), weights, horizon, bounds of dx and du."""

    xr: np.ndarray
    ur: np.ndarray
    A: np.ndarray
    B: np.ndarray
    c: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    P: np.ndarray
    N: int
    dx_lb: np.ndarray
    dx_ub: np.ndarray
    du_lb: np.ndarray
    du_ub: np.ndarray

    @property
    def nx(self) -> int:
        return self.B.shape[0]

    @property
    def nu(self) -> int:
        return self.B.shape[1]


def linear_mpc_data(problem: Problem) -> LinearMPCData:
    """The lmpc controller of a problem: its model linearized and sampled at the set point, its weights."""
    ctrl, model, smap, files = problem.spec.controller, problem.model, problem.smap, problem.files
    xr, ur = set_point(ctrl, model, smap)
    A, B, c = linear_about(model, xr, ur, smap, "discrete")
    Q, R = weights(ctrl, model, smap, files)
    if isinstance(ctrl.P, str):
        _, P = riccati_gain(A, B, Q, R, "discrete", smap)
    else:
        P = weight_matrix(ctrl.P, model.nx, smap, ("controller", "P"), files)
    (xlb, xub), (ulb, uub) = model.bounds["x"], model.bounds["u"]
    return LinearMPCData(xr, ur, A, B, c, Q, R, P, ctrl.horizon, xlb - xr, xub - xr, ulb - ur, uub - ur)


class LinearMPC(ControllerKind):
    def __init__(self, d: LinearMPCData, solver: str = "daqp", options: dict | None = None):
        self.data = d
        self.xr, self.ur = d.xr, d.ur
        N, nx, nu = d.N, d.nx, d.nu
        self.N, self.nx, self.nu = N, nx, nu
        # variables w = [dx_0, du_0, dx_1, du_1, ..., dx_N]
        nw = N * (nx + nu) + nx
        blocks = []
        for _ in range(N):
            blocks += [d.Q, d.R]
        blocks.append(d.P)
        H = 2.0 * sp.block_diag(blocks, format="csc")
        Ieq = sp.lil_matrix(((N + 1) * nx, nw))
        Ieq[:nx, :nx] = np.eye(nx)
        for k in range(N):
            r = (k + 1) * nx
            col = k * (nx + nu)
            Ieq[r:r + nx, col:col + nx] = -d.A
            Ieq[r:r + nx, col + nx:col + nx + nu] = -d.B
            Ieq[r:r + nx, col + nx + nu:col + 2 * nx + nu] = np.eye(nx)
        rows = sp.csc_matrix(Ieq)
        lbw, ubw = [], []
        for k in range(N):
            lbw += [np.full(nx, -np.inf) if k == 0 else d.dx_lb, d.du_lb]
            ubw += [np.full(nx, np.inf) if k == 0 else d.dx_ub, d.du_ub]
        lbw.append(d.dx_lb)
        ubw.append(d.dx_ub)
        self.lbw, self.ubw = np.concatenate(lbw), np.concatenate(ubw)
        self.beq = np.concatenate([np.zeros(nx)] + [d.c] * N)
        opts = qp_options(solver, user=dict(options or {}))
        # HPIPM solves the stage-structured problem, whose dx_0 is fixed by its bounds rather than by a row
        self.fix_by_bounds = solver == "hpipm"
        if self.fix_by_bounds:
            rows, self.beq = rows[nx:, :], self.beq[nx:]
            opts.update({"N": N, "nx": [nx] * (N + 1), "nu": [nu] * N + [0], "ng": [0] * (N + 1)})
        # Zero weight on some states (Q or P singular) leaves the QP convex only on the set the dynamics allow;
        # DAQP, qrqp and OSQP then fail. rho |A_eq w - b_eq|^2 is zero on that set, so adding it changes no
        # solution and makes H positive definite (R is). HPIPM works on the stages and needs none of it.
        self._Aeq, self.rho = rows, 0.0
        if not self.fix_by_bounds and min(np.linalg.eigvalsh(d.Q).min(), np.linalg.eigvalsh(d.P).min()) <= \
                1e-12 * max(np.abs(d.Q).max(), np.abs(d.P).max(), np.abs(d.R).max()):
            self.rho = float(max(np.abs(d.Q).max(), np.abs(d.R).max(), np.abs(d.P).max()))
            H = H + 2.0 * self.rho * (rows.T @ rows)
        Hs = ca.DM(sp.csc_matrix(H))
        As = ca.DM(rows)
        self.solver = ca.conic("lmpc", solver, {"h": Hs.sparsity(), "a": As.sparsity()}, opts)
        self._H, self._A = Hs, As
        self._g = np.zeros(nw)
        self.last = None
        self._u_cols = [k * (nx + nu) + nx for k in range(N)]
        self._x_cols = [k * (nx + nu) for k in range(N + 1)]

    @classmethod
    def from_problem(cls, problem: Problem) -> "LinearMPC":
        s = problem.spec.controller.solver
        try:
            return cls(linear_mpc_data(problem), s.name, s.options)
        except RuntimeError as e:  # CasADi refuses an option it does not know, or one of the wrong type
            raise SpecError(f"the QP solver {s.name} refused its options: {solver_message(e)}",
                            problem.smap.locate(("controller", "solver", "options")), "controller.solver.options",
                            hint=f"see the options of CasADi's '{s.name}' conic plugin") from None

    @classmethod
    def stage_costs(cls, problem: Problem, res) -> np.ndarray:
        return quadratic_stage_costs(problem, res)

    @classmethod
    def sizes(cls, problem: Problem) -> list[Size]:
        c, m = problem.spec.controller, problem.model
        return [Size(f"the QP's variables ({c.solver.name})", c.horizon * (m.nx + m.nu) + m.nx,
                     MAX_QP_VARIABLES[c.solver.name], ("controller", "horizon"))]

    def solve(self, x: np.ndarray, t: float = 0.0, z0=None) -> tuple[np.ndarray, SolveInfo]:
        beq, lbw, ubw = self.beq, self.lbw, self.ubw
        if self.fix_by_bounds:
            lbw, ubw = lbw.copy(), ubw.copy()
            lbw[:self.nx] = ubw[:self.nx] = x - self.xr
        else:
            beq = beq.copy()
            beq[:self.nx] = x - self.xr
        g, shift = self._g, 0.0
        if self.rho:
            g, shift = -2.0 * self.rho * (self._Aeq.T @ beq), self.rho * float(beq @ beq)
        start = time.perf_counter()
        args = dict(h=self._H, g=g, a=self._A, lba=beq, uba=beq, lbx=lbw, ubx=ubw)
        if self.last is not None:
            args["x0"] = self.last
        sol = self.solver(**args)
        elapsed = time.perf_counter() - start
        stats = self.solver.stats()
        w = np.array(sol["x"]).ravel()
        self.last = w
        ok = bool(stats.get("success", False))
        status = str(stats.get("return_status", "ok" if ok else "failed"))
        u = w[self._u_cols[0]:self._u_cols[0] + self.nu] + self.ur
        return u, SolveInfo(ok, status, int(stats.get("iter_count", -1)), elapsed, float(sol["cost"]) + shift)

    def predicted_inputs(self) -> np.ndarray:
        return np.array([self.last[c:c + self.nu] for c in self._u_cols]) + self.ur

    def predicted_states(self) -> np.ndarray:
        return np.array([self.last[c:c + self.nx] for c in self._x_cols]) + self.xr
