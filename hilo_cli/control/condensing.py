"""Condensing of linear MPC: the states are eliminated, leaving a parametric QP in the inputs alone,

    min_U  1/2 U'H U + U'(F x0 + G p + f0)    s.t.  u_lb <= U <= u_ub,   lb0 + L x0 + M p <= E U <= ub0 + L x0 + M p,

for U = (u_0, ..., u_{N-1}) and the predicted states x_k = A^k x0 + sum_{j<k} A^(k-1-j) (B u_j + c) of the
deviation model x+ = A x + B u + c (c = 0 at an equilibrium), the cost sum_{k<N} x_k'Q x_k + u_k'R u_k +
(u_k - u_{k-1})'S(u_k - u_{k-1}) + x_N'P x_N (its part without U dropped, kept for cost comparisons), the state
bounds on x_1..x_N (only the finite rows) and the rate bounds |u_k - u_{k-1}| <= max. p = u_{-1} is the input
applied at the previous sample (in deviations; G and M are zero without rate terms). The rows of E come stage by
stage: those of x_{k+1}, then the rate rows of u_k. This is the data the embedded solvers are generated from;
(x0, p) are their parameters.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hilo_cli.control.lmpc import linear_mpc_data
from hilo_cli.errors import SpecError


@dataclass
class CondensedQP:
    H: np.ndarray  # (N nu) x (N nu), symmetric positive definite when R is
    F: np.ndarray  # (N nu) x nx: the linear term is F x0 + G p + f0
    f0: np.ndarray  # N nu: the linear term of the affine part c (zero at an equilibrium)
    u_lb: np.ndarray  # N nu
    u_ub: np.ndarray
    E: np.ndarray  # m x (N nu): the state-bound and rate-bound rows
    lb0: np.ndarray  # m: lb(x0, p) = lb0 + L x0 + M p
    ub0: np.ndarray
    L: np.ndarray  # m x nx
    Phi: np.ndarray  # (N+1) nx x nx: stacked A^k
    Gamma: np.ndarray  # (N+1) nx x (N nu): the input-to-state map
    w: np.ndarray  # (N+1) nx: the states' affine part, sum_{j<k} A^(k-1-j) c
    const: np.ndarray  # nx x nx: the dropped part of the cost is x0'const x0 + c1'x0 + c0 (+ p'S p)
    c1: np.ndarray
    c0: float
    G: np.ndarray | None = None  # (N nu) x nu: the linear term's part in the previous input p
    M: np.ndarray | None = None  # m x nu: the bounds' part in p
    S: np.ndarray | None = None  # nu x nu: the rate weight
    p0: np.ndarray | None = None  # nu: p at the first sample (model.u0 - u_ref)
    rate_rows: int = 0  # rate rows per stage (each stage: the state rows, then these)
    _nu: int = field(default=0, repr=False)

    def __post_init__(self):
        nv = self.H.shape[0]
        nu = self._nu or (nv // max(self.Phi.shape[0] // self.F.shape[1] - 1, 1))
        self._nu = nu
        self.G = np.zeros((nv, nu)) if self.G is None else self.G
        self.M = np.zeros((self.E.shape[0], nu)) if self.M is None else self.M
        self.S = np.zeros((nu, nu)) if self.S is None else self.S
        self.p0 = np.zeros(nu) if self.p0 is None else self.p0

    @property
    def affine(self) -> bool:
        return bool(np.any(self.w))

    @property
    def rate(self) -> bool:
        """Whether the previous input is a parameter (a rate cost or rate bounds)."""
        return bool(np.any(self.G) or np.any(self.M))

    def _p(self, p) -> np.ndarray:
        return np.zeros(self._nu) if p is None else np.asarray(p, float)

    def gradient(self, x0: np.ndarray, p: np.ndarray | None = None) -> np.ndarray:
        return self.F @ x0 + self.G @ self._p(p) + self.f0

    def bounds(self, x0: np.ndarray, p: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        shift = self.L @ x0 + self.M @ self._p(p)
        return self.lb0 + shift, self.ub0 + shift

    def cost(self, U: np.ndarray, x0: np.ndarray, p: np.ndarray | None = None) -> float:
        """The original (uncondensed) cost of the input sequence U from x0 (and the previous input p)."""
        q = self._p(p)
        return float(0.5 * U @ self.H @ U + U @ self.gradient(x0, q) + x0 @ self.const @ x0 + self.c1 @ x0 + self.c0
                     + q @ self.S @ q)

    def states(self, U: np.ndarray, x0: np.ndarray) -> np.ndarray:
        return (self.Phi @ x0 + self.Gamma @ U + self.w).reshape(-1, len(x0))

    def parametric(self) -> tuple[np.ndarray, np.ndarray]:
        """(F, L) over the parameters of the generated solvers: x0, then p where there are rate terms."""
        return (np.hstack([self.F, self.G]), np.hstack([self.L, self.M])) if self.rate else (self.F, self.L)


def condense(A, B, Q, R, P, N: int, u_lb, u_ub, x_lb, x_ub, c=None, S=None, rate_rows=(), rate_max=(),
             p0=None) -> CondensedQP:  # long: the prediction, the cost, then the rows stage by stage
    A, B, Q, R, P = (np.atleast_2d(np.asarray(M, float)) for M in (A, B, Q, R, P))
    nx, nu = B.shape
    c = np.zeros(nx) if c is None else np.asarray(c, float).ravel()
    Phi = np.zeros(((N + 1) * nx, nx))
    Gamma = np.zeros(((N + 1) * nx, N * nu))
    w = np.zeros((N + 1) * nx)
    Ak = np.eye(nx)
    for k in range(N + 1):
        Phi[k * nx:(k + 1) * nx] = Ak
        Ak = A @ Ak
    for k in range(1, N + 1):
        # x_k = A x_{k-1} + B u_{k-1} + c
        Gamma[k * nx:(k + 1) * nx] = A @ Gamma[(k - 1) * nx:k * nx]
        Gamma[k * nx:(k + 1) * nx, (k - 1) * nu:k * nu] += B
        w[k * nx:(k + 1) * nx] = A @ w[(k - 1) * nx:k * nx] + c
    # Qbar = blkdiag(Q, ..., Q, P) is applied stage by stage (a dense Qbar is ((N+1) nx)^2 numbers: 215 MB at
    # 64 states and N = 80)
    QG, Qw = np.empty_like(Gamma), np.empty_like(w)
    QPhi = np.empty_like(Phi)
    for k in range(N + 1):
        s, W = slice(k * nx, (k + 1) * nx), (P if k == N else Q)
        QG[s], Qw[s], QPhi[s] = W @ Gamma[s], W @ w[s], W @ Phi[s]
    H = 2.0 * (Gamma.T @ QG + np.kron(np.eye(N), R))
    # the increments D U - (p, 0, ..., 0): D is block bidiagonal (I, -I)
    D = np.eye(N * nu) - np.eye(N * nu, k=-nu)
    S = np.zeros((nu, nu)) if S is None else np.atleast_2d(np.asarray(S, float))
    if np.any(S):
        H = H + 2.0 * D.T @ np.kron(np.eye(N), S) @ D
    H = 0.5 * (H + H.T)
    F = 2.0 * QG.T @ Phi
    G = np.zeros((N * nu, nu))
    G[:nu] = -2.0 * S
    rows_E, lb0, ub0, rows_L, rows_M = [], [], [], [], []
    x_lb, x_ub = np.broadcast_to(np.asarray(x_lb, float), (nx,)), np.broadcast_to(np.asarray(x_ub, float), (nx,))
    finite = np.flatnonzero(np.isfinite(x_lb) | np.isfinite(x_ub))
    for k in range(1, N + 1):
        for i in finite:
            r = k * nx + i
            rows_E.append(Gamma[r])
            rows_L.append(-Phi[r])
            rows_M.append(np.zeros(nu))
            lb0.append(x_lb[i] - w[r])
            ub0.append(x_ub[i] - w[r])
        for i, top in zip(rate_rows, rate_max):  # u_{k-1} - u_{k-2} (u_0 - p at the first stage)
            rows_E.append(D[(k - 1) * nu + i])
            rows_L.append(np.zeros(nx))
            rows_M.append(np.eye(nu)[i] if k == 1 else np.zeros(nu))
            lb0.append(-float(top))
            ub0.append(float(top))
    m = len(rows_E)
    return CondensedQP(
        H=H, F=F, f0=2.0 * QG.T @ w, u_lb=np.tile(np.broadcast_to(np.asarray(u_lb, float), (nu,)), N),
        u_ub=np.tile(np.broadcast_to(np.asarray(u_ub, float), (nu,)), N),
        E=np.array(rows_E).reshape(m, N * nu), lb0=np.array(lb0), ub0=np.array(ub0),
        L=np.array(rows_L).reshape(m, nx), Phi=Phi, Gamma=Gamma, w=w, const=Phi.T @ QPhi,
        c1=2.0 * QPhi.T @ w, c0=float(w @ Qw), G=G, M=np.array(rows_M).reshape(m, nu), S=S,
        p0=np.zeros(nu) if p0 is None else np.asarray(p0, float), rate_rows=len(rate_rows), _nu=nu)


def condense_linear_mpc(d) -> CondensedQP:
    """The condensed QP of a linear MPC problem (control.lmpc.LinearMPCData), in its deviation variables; soft
    rate bounds have no place in it (refuse_soft_rates says so at the spec)."""
    if np.any(d.soft_rates):
        raise ValueError("the condensed QP has no slacks: soft rate bounds cannot be condensed")
    return condense(d.A, d.B, d.Q, d.R, d.P, d.N, d.du_lb, d.du_ub, d.dx_lb, d.dx_ub, d.c, S=d.S,
                    rate_rows=d.rate_rows, rate_max=d.rate_max, p0=d.first_previous())


def refuse_soft_rates(problem) -> None:
    """A SpecError at the first soft rate bound: the condensed QP and the generated solvers have no slacks."""
    for i, b in enumerate(problem.spec.controller.rate_bounds):
        if b.soft is not None:
            raise SpecError("the generated solver has no slack variables: a soft rate bound cannot be condensed",
                            problem.smap.locate(("controller", "rate_bounds", i, "soft")),
                            f"controller.rate_bounds[{i}].soft",
                            hint="make the bound hard (drop 'soft'), or use a sparse QP solver (daqp, osqp, "
                                 "qpoases, qrqp)")


def condense_controller(problem) -> CondensedQP:
    """The condensed QP of a spec's lmpc controller (its model linearized and sampled as linear MPC does)."""
    refuse_soft_rates(problem)
    return condense_linear_mpc(linear_mpc_data(problem))
