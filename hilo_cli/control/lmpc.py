"""Linear MPC: a sparse QP over the horizon, built once and solved each sample by a CasADi conic solver.

In deviation variables dx = x - x_ref, du = u - u_ref of the (linearized, sampled) model dx+ = A dx + B du + c:
minimize sum_{k<N} dx_k'Q dx_k + du_k'R du_k + (du_k - du_{k-1})'S(du_k - du_{k-1}) + dx_N'P dx_N subject to the
dynamics, dx_0 = x_hat - x_ref, the input bounds on u_0..u_{N-1}, the state bounds on x_1..x_N and the rate
bounds |du_k - du_{k-1}| <= max (soft ones with a slack each, weight s^2 + linear_weight s). du_{-1} is the
controller's own last output (before the first sample model.u0) less u_ref. The affine term c is zero at an
equilibrium; a discrete model may have a set point that is none.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import scipy.sparse as sp

from hilo_cli.control.base import ControllerKind, Problem, Size, SolveInfo, solver_message
from hilo_cli.control.linear_design import (
    linear_about,
    quadratic_stage_costs,
    rate_stage_costs,
    riccati_gain,
    set_point,
    weights,
)
from hilo_cli.control.qp_options import qp_options
from hilo_cli.errors import SpecError
from hilo_cli.model.matrices import weight_matrix
from hilo_cli.ocp.rates import build_rates

# variables of the QP without --allow-large (loop/limits.py): the dense active-set solvers grow with their cube
# (DAQP took 0.07 s a step at 400 variables, 9 s at 2,000), the sparse ones far less
MAX_QP_VARIABLES = {"daqp": 1_000, "qpoases": 1_000, "qrqp": 1_000, "osqp": 100_000, "hpipm": 100_000}


@dataclass
class LinearMPCData:
    """The problem in deviation variables: dynamics (A, B, c), weights, horizon, bounds of dx and du, and the
    input-rate terms: the weight S and the bound rows (the input of each, its max and its soft weights
    w2, w1, max; NaN for a hard row), from du_prev0 = u0 - u_ref at the first sample."""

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
    S: np.ndarray | None = None  # nu x nu; None: no rate cost
    rate_rows: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    rate_max: np.ndarray = field(default_factory=lambda: np.zeros(0))
    rate_soft: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    du_prev0: np.ndarray | None = None  # None: zero

    @property
    def nx(self) -> int:
        return self.B.shape[0]

    @property
    def nu(self) -> int:
        return self.B.shape[1]

    @property
    def has_rates(self) -> bool:
        return self.S is not None or len(self.rate_rows) > 0

    @property
    def soft_rates(self) -> np.ndarray:
        """Which rate bound rows are soft."""
        return ~np.isnan(self.rate_soft[:, 0])

    def first_previous(self) -> np.ndarray:
        """du_{-1} at the first sample: model.u0 - u_ref."""
        return np.zeros(self.nu) if self.du_prev0 is None else np.asarray(self.du_prev0, float)


def linear_mpc_data(problem: Problem) -> LinearMPCData:
    """The lmpc controller of a problem: its model linearized and sampled at the set point, its weights."""
    ctrl, model, smap, files = problem.spec.controller, problem.model, problem.smap, problem.files
    xr, ur = set_point(ctrl, model, smap)
    A, B, c = linear_about(model, xr, ur, smap, "discrete")
    Q, R = weights(ctrl, model, smap, files)
    if isinstance(ctrl.P, str):
        if np.min(np.linalg.eigvalsh(R)) <= 0:  # semidefinite beside a rate cost (linear_design.weights)
            raise SpecError("P: dare needs R positive definite; with this R the Riccati equation has no solution",
                            smap.locate(("controller", "R")), "controller.P",
                            hint="give the terminal weight P as weights (for example P: the diagonal of Q)")
        _, P = riccati_gain(A, B, Q, R, "discrete", smap)
    else:
        P = weight_matrix(ctrl.P, model.nx, smap, ("controller", "P"), files)
    (xlb, xub), (ulb, uub) = model.bounds["x"], model.bounds["u"]
    rates = build_rates(ctrl, model, smap, files)
    b = rates.bounds
    soft = np.column_stack([b.soft_w2, b.soft_w1, b.soft_max]).reshape(-1, 3)
    return LinearMPCData(xr, ur, A, B, c, Q, R, P, ctrl.horizon, xlb - xr, xub - xr, ulb - ur, uub - ur,
                         S=rates.S if np.any(rates.S) else None, rate_rows=np.asarray(rates.rows, dtype=int),
                         rate_max=np.asarray(b.ub, float), rate_soft=soft, du_prev0=model.u_before - ur)


@dataclass
class RateBlock:
    """The rate terms in the sparse QP's variables w (and the slacks appended to them): H and g = g_p p of
    the cost (p = du_{-1}), its constant p'S p, and the rows lb0 + M p <= A w <= ub0 + M p."""

    H: sp.csc_matrix
    g_p: np.ndarray  # nw x nu
    S: np.ndarray
    rows: sp.csc_matrix
    lb0: np.ndarray
    ub0: np.ndarray
    M: np.ndarray
    slack_w2: np.ndarray  # per slack
    slack_w1: np.ndarray
    slack_max: np.ndarray


def rate_block(d: LinearMPCData, u_cols: list[int], nw: int) -> RateBlock:  # long: the cost, then the rows
    """(D w)_k = du_k - du_{k-1} (du_0 at k = 0, du_{-1} entering by the linear term and the bounds)."""
    N, nu = d.N, d.nu
    soft = d.soft_rates
    ns = N * int(soft.sum())
    D = sp.lil_matrix((N * nu, nw + ns))
    for k in range(N):
        for i in range(nu):
            D[k * nu + i, u_cols[k] + i] = 1.0
            if k:
                D[k * nu + i, u_cols[k - 1] + i] = -1.0
    D = sp.csr_matrix(D)
    S = np.zeros((nu, nu)) if d.S is None else d.S
    H = sp.csc_matrix(2.0 * (D.T @ sp.kron(sp.eye(N), sp.csr_matrix(S)) @ D))
    g_p = np.zeros((nw + ns, nu))
    g_p[u_cols[0]:u_cols[0] + nu] = -2.0 * S
    rows, lb0, ub0, M = [], [], [], []
    w2, w1, smax = [], [], []
    for k in range(N):
        for j, (i, top) in enumerate(zip(d.rate_rows, d.rate_max)):
            e = np.zeros(nu)
            e[i] = 1.0 if k == 0 else 0.0
            row = D[k * nu + i]
            if not soft[j]:
                rows.append(row)
                lb0.append(-top)
                ub0.append(top)
                M.append(e)
                continue
            s = sp.csr_matrix(([1.0], ([0], [nw + len(w2)])), shape=(1, nw + ns))
            rows += [row - s, row + s]  # du_k - du_{k-1} - s <= max and -max <= du_k - du_{k-1} + s
            lb0 += [-np.inf, -top]
            ub0 += [top, np.inf]
            M += [e, e]
            w2.append(d.rate_soft[j, 0])
            w1.append(d.rate_soft[j, 1])
            smax.append(d.rate_soft[j, 2])
    A = sp.csc_matrix(sp.vstack(rows)) if rows else sp.csc_matrix((0, nw + ns))
    return RateBlock(H, g_p, S, A, np.array(lb0, float), np.array(ub0, float), np.array(M, float).reshape(-1, nu),
                     np.array(w2, float), np.array(w1, float), np.array(smax, float))


def _csc(M) -> sp.csc_matrix:
    """M in compressed columns as CasADi takes them: duplicates summed, row indices sorted."""
    M = sp.csc_matrix(M)
    M.sum_duplicates()
    M.sort_indices()
    return M


class LinearMPC(ControllerKind):
    def __init__(self, d: LinearMPCData, solver: str = "daqp", options: dict | None = None):
        self.data = d
        self.xr, self.ur = d.xr, d.ur
        N, nx, nu = d.N, d.nx, d.nu
        self.N, self.nx, self.nu = N, nx, nu
        # variables w = [dx_0, du_0, dx_1, du_1, ..., dx_N] (and the slacks of soft rate bounds)
        nw = N * (nx + nu) + nx
        self._u_cols = [k * (nx + nu) + nx for k in range(N)]
        self._x_cols = [k * (nx + nu) for k in range(N + 1)]
        self.rate = rate_block(d, self._u_cols, nw) if d.has_rates else None
        ns = 0 if self.rate is None else len(self.rate.slack_w2)
        blocks = []
        for _ in range(N):
            blocks += [d.Q, d.R]
        blocks.append(d.P)
        H = 2.0 * sp.block_diag(blocks, format="csc")
        rows, self.beq = self._dynamics(d, nw)
        lbw, ubw = [], []
        for k in range(N):
            lbw += [np.full(nx, -np.inf) if k == 0 else d.dx_lb, d.du_lb]
            ubw += [np.full(nx, np.inf) if k == 0 else d.dx_ub, d.du_ub]
        lbw.append(d.dx_lb)
        ubw.append(d.dx_ub)
        self.lbw, self.ubw = np.concatenate(lbw), np.concatenate(ubw)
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
        self._g = np.zeros(nw + ns)
        if self.rate is not None:
            H, rows = self._with_rates(H, rows, nw, ns)
        self._H, self._A = ca.DM(_csc(H)), ca.DM(_csc(rows))
        self.solver = ca.conic("lmpc", solver, {"h": self._H.sparsity(), "a": self._A.sparsity()}, opts)
        self.reset()

    def _dynamics(self, d: LinearMPCData, nw: int) -> tuple[sp.csc_matrix, np.ndarray]:
        """The equality rows: dx_0 = x - x_ref, then the dynamics."""
        N, nx, nu = d.N, d.nx, d.nu
        Ieq = sp.lil_matrix(((N + 1) * nx, nw))
        Ieq[:nx, :nx] = np.eye(nx)
        for k in range(N):
            r = (k + 1) * nx
            col = k * (nx + nu)
            Ieq[r:r + nx, col:col + nx] = -d.A
            Ieq[r:r + nx, col + nx:col + nx + nu] = -d.B
            Ieq[r:r + nx, col + nx + nu:col + 2 * nx + nu] = np.eye(nx)
        return sp.csc_matrix(Ieq), np.concatenate([np.zeros(nx)] + [d.c] * N)

    def _with_rates(self, H, rows, nw: int, ns: int):
        """H and the rows with the rate block: its cost, the slacks' weights and bounds, the rate rows below
        the equalities."""
        rb = self.rate
        H = sp.block_diag([H, sp.diags(2.0 * rb.slack_w2, shape=(ns, ns))], format="csc") + rb.H
        self._Aeq = sp.hstack([self._Aeq, sp.csc_matrix((self._Aeq.shape[0], ns))], format="csc")
        rows = sp.vstack([sp.hstack([rows, sp.csc_matrix((rows.shape[0], ns))]), rb.rows], format="csc")
        self._g[nw:] = rb.slack_w1
        self.lbw = np.concatenate([self.lbw, np.zeros(ns)])
        self.ubw = np.concatenate([self.ubw, rb.slack_max])
        return H, rows

    def reset(self) -> None:
        """Forget the previous solution (the next solve starts cold) and the last input: the rate terms
        start again at model.u0."""
        self.last = None
        self.u_prev = self.ur + self.data.first_previous()

    @classmethod
    def from_problem(cls, problem: Problem) -> "LinearMPC":
        """The sparse QP of the spec's solver (DAQP where it says auto: solver.name auto's own routes are
        control/lmpc_auto.py's)."""
        s = problem.spec.controller.solver
        if s.name == "auto":
            s = s.model_copy(update={"name": "daqp"})
        d = linear_mpc_data(problem)
        if d.has_rates and s.name == "hpipm":
            what = "rate_cost" if d.S is not None else "rate_bounds"
            raise SpecError("the QP solver hpipm takes stage-wise problems only; input-rate costs and bounds "
                            "couple consecutive inputs", problem.smap.locate(("controller", "solver", "name")),
                            "controller.solver.name", hint=f"use daqp, osqp, qpoases or qrqp with {what}")
        zero = np.flatnonzero(d.soft_rates & (np.nan_to_num(d.rate_soft[:, 0], nan=1.0) == 0.0))
        if len(zero) and s.name == "daqp":  # a slack without a quadratic weight leaves H singular
            i = int(zero[0])
            raise SpecError("the QP solver daqp needs a positive quadratic weight on a soft rate bound's slack",
                            problem.smap.locate(("controller", "rate_bounds", i, "soft")),
                            f"controller.rate_bounds[{i}].soft", hint="give it a weight > 0, or use qpoases, osqp "
                                                                     "or qrqp")
        try:
            return cls(d, s.name, s.options)
        except RuntimeError as e:  # CasADi refuses an option it does not know, or one of the wrong type
            raise SpecError(f"the QP solver {s.name} refused its options: {solver_message(e)}",
                            problem.smap.locate(("controller", "solver", "options")), "controller.solver.options",
                            hint=f"see the options of CasADi's '{s.name}' conic plugin") from None

    @classmethod
    def stage_costs(cls, problem: Problem, res) -> np.ndarray:
        return quadratic_stage_costs(problem, res) + rate_stage_costs(problem, res)

    @classmethod
    def sizes(cls, problem: Problem) -> list[Size]:
        c, m = problem.spec.controller, problem.model
        slacks = c.horizon * sum(1 for b in c.rate_bounds if b.soft is not None)
        name = "daqp" if c.solver.name == "auto" else c.solver.name
        return [Size(f"the QP's variables ({name})", c.horizon * (m.nx + m.nu) + m.nx + slacks,
                     MAX_QP_VARIABLES[name], ("controller", "horizon"))]

    def _arguments(self, x: np.ndarray) -> tuple[dict, float]:
        """The QP's arguments at the state x (and the last input), and the constant its cost lacks."""
        beq, lbw, ubw = self.beq, self.lbw, self.ubw
        if self.fix_by_bounds:
            lbw, ubw = lbw.copy(), ubw.copy()
            lbw[:self.nx] = ubw[:self.nx] = x - self.xr
        else:
            beq = beq.copy()
            beq[:self.nx] = x - self.xr
        g, shift = self._g, 0.0
        if self.rho:
            g, shift = g - 2.0 * self.rho * (self._Aeq.T @ beq), self.rho * float(beq @ beq)
        lba, uba = beq, beq
        if self.rate is not None:
            rb, p = self.rate, self.u_prev - self.ur
            g = g + rb.g_p @ p
            shift += float(p @ rb.S @ p)
            lba, uba = np.concatenate([beq, rb.lb0 + rb.M @ p]), np.concatenate([beq, rb.ub0 + rb.M @ p])
        return dict(h=self._H, g=g, a=self._A, lba=lba, uba=uba, lbx=lbw, ubx=ubw), shift

    def solve(self, x: np.ndarray, t: float = 0.0, z0=None) -> tuple[np.ndarray, SolveInfo]:
        args, shift = self._arguments(np.asarray(x, float))
        start = time.perf_counter()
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
        # the loop applies a failed solve's input clipped to the bounds: that is the input the next rates start at
        self.u_prev = u.copy() if ok else np.clip(u, self.data.du_lb + self.ur, self.data.du_ub + self.ur)
        extra = {}
        if self.rate is not None and len(self.rate.slack_w2):
            extra["max_slack"] = float(np.max(w[self._A.shape[1] - len(self.rate.slack_w2):], initial=0.0))
        return u, SolveInfo(ok, status, int(stats.get("iter_count", -1)), elapsed, float(sol["cost"]) + shift,
                            extra=extra)

    def predicted_inputs(self) -> np.ndarray:
        return np.array([self.last[c:c + self.nu] for c in self._u_cols]) + self.ur

    def predicted_states(self) -> np.ndarray:
        return np.array([self.last[c:c + self.nx] for c in self._x_cols]) + self.xr
