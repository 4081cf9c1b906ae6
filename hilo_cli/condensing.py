"""Condensing of linear MPC: the states are eliminated, leaving a parametric QP in the inputs alone,

    min_U  1/2 U'H U + U'(F x0)    s.t.  u_lb <= U <= u_ub,   lb0 + L x0 <= E U <= ub0 + L x0,

for U = (u_0, ..., u_{N-1}), the predicted states x_k = A^k x0 + sum_{j<k} A^(k-1-j) B u_j, the cost
sum_{k<N} x_k'Q x_k + u_k'R u_k + x_N'P x_N (the constant x0'Q x0 dropped), the state bounds on x_1..x_N
(only the finite rows) and optional general linear constraints d_lb <= D x_k + G u_k <= d_ub for k = 0..N-1.
This is the data the embedded solvers are generated from.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class CondensedQP:
    H: np.ndarray  # (N nu) x (N nu), symmetric positive definite when R is
    F: np.ndarray  # (N nu) x nx: the linear term is F x0
    u_lb: np.ndarray  # N nu
    u_ub: np.ndarray
    E: np.ndarray  # m x (N nu): state-bound and general-constraint rows
    lb0: np.ndarray  # m: lb(x0) = lb0 + L x0
    ub0: np.ndarray
    L: np.ndarray  # m x nx
    Phi: np.ndarray  # (N+1) nx x nx: stacked A^k
    Gamma: np.ndarray  # (N+1) nx x (N nu): the input-to-state map
    const: np.ndarray  # nx x nx: the dropped constant x0'C x0, for cost comparisons

    def gradient(self, x0: np.ndarray) -> np.ndarray:
        return self.F @ x0

    def bounds(self, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        shift = self.L @ x0
        return self.lb0 + shift, self.ub0 + shift

    def cost(self, U: np.ndarray, x0: np.ndarray) -> float:
        """The original (uncondensed) cost of the input sequence U from x0."""
        return float(0.5 * U @ self.H @ U + U @ self.F @ x0 + x0 @ self.const @ x0)

    def states(self, U: np.ndarray, x0: np.ndarray) -> np.ndarray:
        return (self.Phi @ x0 + self.Gamma @ U).reshape(-1, len(x0))


def condense(A, B, Q, R, P, N: int, u_lb, u_ub, x_lb, x_ub, D=None, G=None, d_lb=None, d_ub=None) -> CondensedQP:
    A, B, Q, R, P = (np.atleast_2d(np.asarray(M, float)) for M in (A, B, Q, R, P))
    nx, nu = B.shape
    Phi = np.zeros(((N + 1) * nx, nx))
    Gamma = np.zeros(((N + 1) * nx, N * nu))
    Ak = np.eye(nx)
    for k in range(N + 1):
        Phi[k * nx:(k + 1) * nx] = Ak
        Ak = A @ Ak
    for k in range(1, N + 1):
        # x_k = A x_{k-1} + B u_{k-1}
        Gamma[k * nx:(k + 1) * nx] = A @ Gamma[(k - 1) * nx:k * nx]
        Gamma[k * nx:(k + 1) * nx, (k - 1) * nu:k * nu] += B
    Qbar = np.zeros(((N + 1) * nx, (N + 1) * nx))
    for k in range(N + 1):
        Qbar[k * nx:(k + 1) * nx, k * nx:(k + 1) * nx] = P if k == N else Q
    Rbar = np.kron(np.eye(N), R)
    H = 2.0 * (Gamma.T @ Qbar @ Gamma + Rbar)
    H = 0.5 * (H + H.T)
    F = 2.0 * Gamma.T @ Qbar @ Phi
    const = Phi.T @ Qbar @ Phi
    rows_E, lb0, ub0, rows_L = [], [], [], []
    x_lb, x_ub = np.broadcast_to(np.asarray(x_lb, float), (nx,)), np.broadcast_to(np.asarray(x_ub, float), (nx,))
    finite = np.flatnonzero(np.isfinite(x_lb) | np.isfinite(x_ub))
    for k in range(1, N + 1):
        for i in finite:
            r = k * nx + i
            rows_E.append(Gamma[r])
            rows_L.append(-Phi[r])
            lb0.append(x_lb[i])
            ub0.append(x_ub[i])
    if D is not None or G is not None:
        D = np.zeros((0, nx)) if D is None else np.atleast_2d(np.asarray(D, float))
        G = np.zeros((D.shape[0], nu)) if G is None else np.atleast_2d(np.asarray(G, float))
        for k in range(N):
            Ek = D @ Gamma[k * nx:(k + 1) * nx]
            Ek[:, k * nu:(k + 1) * nu] += G
            for j in range(D.shape[0]):
                rows_E.append(Ek[j])
                rows_L.append(-(D @ Phi[k * nx:(k + 1) * nx])[j])
                lb0.append(np.asarray(d_lb, float).ravel()[j])
                ub0.append(np.asarray(d_ub, float).ravel()[j])
    m = len(rows_E)
    return CondensedQP(
        H=H, F=F, u_lb=np.tile(np.broadcast_to(np.asarray(u_lb, float), (nu,)), N),
        u_ub=np.tile(np.broadcast_to(np.asarray(u_ub, float), (nu,)), N),
        E=np.array(rows_E).reshape(m, N * nu), lb0=np.array(lb0), ub0=np.array(ub0),
        L=np.array(rows_L).reshape(m, nx), Phi=Phi, Gamma=Gamma, const=const)


def condense_controller(problem) -> CondensedQP:
    """The condensed QP of a spec's lmpc controller (its model linearized and sampled as linear MPC does)."""
    from hilo_cli.lmpc import LinearMPC

    c = problem.spec.controller
    return condense_linear_mpc(LinearMPC(c, problem.model, problem.smap, problem.base_dir), problem.model)


def condense_linear_mpc(mpc, model) -> CondensedQP:
    """The condensed QP of a built LinearMPC, in its deviation variables, with the model's bounds."""
    xlb, xub = model.bounds["x"]
    ulb, uub = model.bounds["u"]
    return condense(mpc.A, mpc.B, mpc.Q, mpc.R, mpc.P, mpc.N, ulb - mpc.ur, uub - mpc.ur, xlb - mpc.xr,
                    xub - mpc.xr)
