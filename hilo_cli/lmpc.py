"""Linear MPC: a sparse QP over the horizon, built once and solved each sample by a CasADi conic solver.

In deviation variables dx = x - x_ref, du = u - u_ref of the (linearized, sampled) model dx+ = A dx + B du + c:
minimize sum_{k<N} dx_k'Q dx_k + du_k'R du_k + dx_N'P dx_N subject to the dynamics, dx_0 = x_hat - x_ref,
the input bounds on u_0..u_{N-1} and the state bounds on x_1..x_N.
"""

from __future__ import annotations

import time
from pathlib import Path

import casadi as ca
import numpy as np
import scipy.sparse as sp

from hilo_cli.dynamics import DynamicModel
from hilo_cli.loader import SourceMap
from hilo_cli.lqr import discrete_linear, riccati_gain, set_point, weights
from hilo_cli.matrices import weight_matrix
from hilo_cli.nmpc import SolveInfo


def _qp_options(name: str, user: dict) -> dict:
    base = {
        "qpoases": {"printLevel": "none", "error_on_fail": False},
        "osqp": {"osqp": {"verbose": False, "eps_abs": 1e-9, "eps_rel": 1e-9, "polish": True,
                          "max_iter": 20000}, "error_on_fail": False},
        "daqp": {"error_on_fail": False},
        "hpipm": {"hpipm": {"print_level": 0}, "error_on_fail": False},
        "qrqp": {"print_iter": False, "print_header": False, "print_info": False, "error_on_fail": False},
    }[name]
    base.update(user)
    return base


class LinearMPC:
    def __init__(self, ctrl, model: DynamicModel, smap: SourceMap, base_dir: Path):
        self.xr, self.ur = set_point(ctrl, model, smap)
        A, B, c = discrete_linear(model, self.xr, self.ur, smap, "discrete")
        Q, R = weights(ctrl, model, smap, base_dir)
        if isinstance(ctrl.P, str):
            _, P = riccati_gain(A, B, Q, R, "discrete", smap)
        else:
            P = weight_matrix(ctrl.P, model.nx, smap, ("controller", "P"), base_dir)
        self.A, self.B, self.Q, self.R, self.P = A, B, Q, R, P
        N, nx, nu = ctrl.horizon, model.nx, model.nu
        self.N, self.nx, self.nu = N, nx, nu
        # variables w = [dx_0, du_0, dx_1, du_1, ..., dx_N]
        nw = N * (nx + nu) + nx
        blocks = []
        for _ in range(N):
            blocks += [Q, R]
        blocks.append(P)
        H = 2.0 * sp.block_diag(blocks, format="csc")
        rows = []
        Ieq = sp.lil_matrix(((N + 1) * nx, nw))
        Ieq[:nx, :nx] = np.eye(nx)
        for k in range(N):
            r = (k + 1) * nx
            col = k * (nx + nu)
            Ieq[r:r + nx, col:col + nx] = -A
            Ieq[r:r + nx, col + nx:col + nx + nu] = -B
            Ieq[r:r + nx, col + nx + nu:col + 2 * nx + nu] = np.eye(nx)
        rows = sp.csc_matrix(Ieq)
        self.H, self.Aeq = H, rows
        self.c = c
        xlb, xub = model.bounds["x"]
        ulb, uub = model.bounds["u"]
        lbw, ubw = [], []
        for k in range(N):
            lbw += [np.full(nx, -np.inf) if k == 0 else xlb - self.xr, ulb - self.ur]
            ubw += [np.full(nx, np.inf) if k == 0 else xub - self.xr, uub - self.ur]
        lbw.append(xlb - self.xr)
        ubw.append(xub - self.xr)
        self.lbw, self.ubw = np.concatenate(lbw), np.concatenate(ubw)
        self.beq = np.concatenate([np.zeros(nx)] + [c] * N)
        Hs = ca.DM(H)
        As = ca.DM(rows)
        # 'generated' (the C solver, see binding.py) builds on these matrices; its sparse twin uses daqp
        name = "daqp" if ctrl.solver.name == "generated" else ctrl.solver.name
        self.solver = ca.conic("lmpc", name, {"h": Hs.sparsity(), "a": As.sparsity()},
                               _qp_options(name, dict(ctrl.solver.options)))
        self._H, self._A = Hs, As
        self._g = np.zeros(nw)
        self.last = None
        self._u_cols = [k * (nx + nu) + nx for k in range(N)]
        self._x_cols = [k * (nx + nu) for k in range(N + 1)]

    def solve(self, x: np.ndarray, t: float = 0.0, z0=None) -> tuple[np.ndarray, SolveInfo]:
        beq = self.beq.copy()
        beq[:self.nx] = x - self.xr
        start = time.perf_counter()
        args = dict(h=self._H, g=self._g, a=self._A, lba=beq, uba=beq, lbx=self.lbw, ubx=self.ubw)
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
        return u, SolveInfo(ok, status, int(stats.get("iter_count", -1)), elapsed, float(sol["cost"]))

    def predicted_inputs(self) -> np.ndarray:
        return np.array([self.last[c:c + self.nu] for c in self._u_cols]) + self.ur

    def predicted_states(self) -> np.ndarray:
        return np.array([self.last[c:c + self.nx] for c in self._x_cols]) + self.xr
