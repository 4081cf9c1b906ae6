"""Linear MPC on the condensed QP (control/condensing.py) solved by a CasADi conic solver: the states
eliminated, a dense QP in the N n_u inputs alone. For a small N n_u it is the fastest route that needs no C
compiler (DAQP factors a matrix of N n_u rows instead of the sparse QP's N (n_x + n_u)); `solver.name: auto`
takes it there (control/lmpc_auto.py). Rate terms enter through the previous input p (the QP's G p and M p);
soft rate bounds have no slacks here (refuse_soft_rates)."""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from hilo_cli.control.base import SolveInfo
from hilo_cli.control.condensing import condense_linear_mpc
from hilo_cli.control.qp_options import qp_options


class CondensedMPC:
    """The controller: ``solve(x)`` gives u_0 of the condensed QP at x (and the last input)."""

    def __init__(self, d, solver: str = "daqp", options: dict | None = None):
        self.data, self.solver_name = d, solver
        self.xr, self.ur, self.N, self.nx, self.nu = d.xr, d.ur, d.N, d.nx, d.nu
        self.qp = condense_linear_mpc(d)
        self._H, self._E = ca.DM(self.qp.H), ca.DM(self.qp.E)
        self.solver = ca.conic("lmpc_condensed", solver, {"h": self._H.sparsity(), "a": self._E.sparsity()},
                               qp_options(solver, user=dict(options or {})))
        self.reset()

    def reset(self) -> None:
        """Cold start again; the rate terms start at model.u0."""
        self.last = None
        self.p = self.qp.p0.copy()
        self.dx0 = np.zeros(self.nx)

    def solve(self, x: np.ndarray, t: float = 0.0, z0=None) -> tuple[np.ndarray, SolveInfo]:
        dx = np.asarray(x, float) - self.xr
        lb, ub = self.qp.bounds(dx, self.p)
        args = dict(h=self._H, g=self.qp.gradient(dx, self.p), a=self._E, lba=lb, uba=ub, lbx=self.qp.u_lb,
                    ubx=self.qp.u_ub)
        if self.last is not None:
            args["x0"] = self.last
        start = time.perf_counter()
        sol = self.solver(**args)
        elapsed = time.perf_counter() - start
        stats = self.solver.stats()
        U = np.array(sol["x"]).ravel()
        self.last, self.dx0 = U, dx
        ok = bool(stats.get("success", False))
        status = str(stats.get("return_status", "ok" if ok else "failed"))
        cost = self.qp.cost(U, dx, self.p)
        u0 = U[:self.nu]
        # the loop applies a failed solve's input clipped to the bounds: the next rate terms start there
        self.p = u0.copy() if ok else np.clip(u0, self.data.du_lb, self.data.du_ub)
        return u0 + self.ur, SolveInfo(ok, status, int(stats.get("iter_count", -1)), elapsed, cost)

    def predicted_inputs(self) -> np.ndarray:
        return self.last.reshape(self.N, self.nu) + self.ur

    def predicted_states(self) -> np.ndarray:
        return self.qp.states(self.last, self.dx0) + self.xr
