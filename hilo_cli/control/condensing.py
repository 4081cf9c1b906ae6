"""Condensing of linear MPC: the states are eliminated, leaving a parametric QP in the inputs alone,

    min_U  1/2 U'H U + U'(F x0 + f0)    s.t.  u_lb <= U <= u_ub,   lb0 + L x0 <= E U <= ub0 + L x0,

for U = (u_0, ..., u_{N-1}) and the predicted states x_k = A^k x0 + sum_{j<k} A^(k-1-j) (B u_j + c) of the
deviation model x+ = A x + B u + c (c = 0 at an equilibrium), the cost sum_{k<N} x_k'Q x_k + u_k'R u_k +
x_N'P x_N (its part without U dropped, kept for cost comparisons) and the state bounds on x_1..x_N (only
the finite rows). This is the data the embedded solvers are generated from.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hilo_cli.control.lmpc import linear_mpc_data


@dataclass
class CondensedQP:
    H: np.ndarray  # (N nu) x (N nu), symmetric positive definite when R is
    F: np.ndarray  # (N nu) x nx: the linear term is F x0 + f0
    f0: np.ndarray  # N nu: the linear term of the affine part c (zero at an equilibrium)
    u_lb: np.ndarray  # N nu
    u_ub: np.ndarray
    E: np.ndarray  # m x (N nu): the state-bound rows
    lb0: np.ndarray  # m: lb(x0) = lb0 + L x0
    ub0: np.ndarray
    L: np.ndarray  # m x nx
    Phi: np.ndarray  # (N+1) nx x nx: stacked A^k
    Gamma: np.ndarray  # (N+1) nx x (N nu): the input-to-state map
    w: np.ndarray  # (N+1) nx: the states' affine part, sum_{j<k} A^(k-1-j) c
    const: np.ndarray  # nx x nx: the dropped part of the cost is x0'const x0 + c1'x0 + c0
    c1: np.ndarray
    c0: float

    @property
    def affine(self) -> bool:
        return bool(np.any(self.w))

    def gradient(self, x0: np.ndarray) -> np.ndarray:
        return self.F @ x0 + self.f0

    def bounds(self, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        shift = self.L @ x0
        return self.lb0 + shift, self.ub0 + shift

    def cost(self, U: np.ndarray, x0: np.ndarray) -> float:
        """The original (uncondensed) cost of the input sequence U from x0."""
        return float(0.5 * U @ self.H @ U + U @ self.gradient(x0) + x0 @ self.const @ x0 + self.c1 @ x0 + self.c0)

    def states(self, U: np.ndarray, x0: np.ndarray) -> np.ndarray:
        return (self.Phi @ x0 + self.Gamma @ U + self.w).reshape(-1, len(x0))


def condense(A, B, Q, R, P, N: int, u_lb, u_ub, x_lb, x_ub, c=None) -> CondensedQP:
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
    Qbar = np.zeros(((N + 1) * nx, (N + 1) * nx))
    for k in range(N + 1):
        Qbar[k * nx:(k + 1) * nx, k * nx:(k + 1) * nx] = P if k == N else Q
    Rbar = np.kron(np.eye(N), R)
    H = 2.0 * (Gamma.T @ Qbar @ Gamma + Rbar)
    H = 0.5 * (H + H.T)
    F = 2.0 * Gamma.T @ Qbar @ Phi
    rows_E, lb0, ub0, rows_L = [], [], [], []
    x_lb, x_ub = np.broadcast_to(np.asarray(x_lb, float), (nx,)), np.broadcast_to(np.asarray(x_ub, float), (nx,))
    finite = np.flatnonzero(np.isfinite(x_lb) | np.isfinite(x_ub))
    for k in range(1, N + 1):
        for i in finite:
            r = k * nx + i
            rows_E.append(Gamma[r])
            rows_L.append(-Phi[r])
            lb0.append(x_lb[i] - w[r])
            ub0.append(x_ub[i] - w[r])
    m = len(rows_E)
    return CondensedQP(
        H=H, F=F, f0=2.0 * Gamma.T @ Qbar @ w, u_lb=np.tile(np.broadcast_to(np.asarray(u_lb, float), (nu,)), N),
        u_ub=np.tile(np.broadcast_to(np.asarray(u_ub, float), (nu,)), N),
        E=np.array(rows_E).reshape(m, N * nu), lb0=np.array(lb0), ub0=np.array(ub0),
        L=np.array(rows_L).reshape(m, nx), Phi=Phi, Gamma=Gamma, w=w, const=Phi.T @ Qbar @ Phi,
        c1=2.0 * Phi.T @ Qbar @ w, c0=float(w @ Qbar @ w))


def condense_linear_mpc(d) -> CondensedQP:
    """The condensed QP of a linear MPC problem (control.lmpc.LinearMPCData), in its deviation variables."""
    return condense(d.A, d.B, d.Q, d.R, d.P, d.N, d.du_lb, d.du_ub, d.dx_lb, d.dx_ub, d.c)


def condense_controller(problem) -> CondensedQP:
    """The condensed QP of a spec's lmpc controller (its model linearized and sampled as linear MPC does)."""
    return condense_linear_mpc(linear_mpc_data(problem))
