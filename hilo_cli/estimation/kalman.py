"""Kalman filters on an EstimationSystem: the linear filter (the model linearized once, about a point) and
the extended filter (linearized about each estimate, Jacobians from CasADi).

Each sample is update(y) with the measurement taken at t_k, then predict(u) to t_{k+1} with the input applied
over the interval. The covariance update is Joseph's form, (I - KH) P (I - KH)' + K R K', which stays
symmetric and positive semidefinite where P - KHP would not."""

from __future__ import annotations

import casadi as ca
import numpy as np

from hilo_cli.estimation.buffered import Buffered as _Buffered
from hilo_cli.estimation.system import EstimationSystem


def _checked_cov(M, n: int, name: str) -> np.ndarray:
    M = np.atleast_2d(np.asarray(M, dtype=float))
    if M.shape == (1, n) and n > 1 or M.shape == (n, 1) and n > 1:
        M = np.diag(M.ravel())
    if M.shape != (n, n):
        raise ValueError(f"{name} is {n} x {n}, got {M.shape[0]} x {M.shape[1]}")
    if not np.allclose(M, M.T, rtol=0, atol=1e-12 * max(1.0, np.abs(M).max())):
        raise ValueError(f"{name} is not symmetric")
    return M


class KalmanFilter:
    """The extended Kalman filter; ``linearize_at = (x, u)`` makes it the linear filter of the model linearized
    there once (exact for a linear model, whatever the point). Each of update and predict is one CasADi
    function of (x, P, ...), called through buffers."""

    def __init__(self, system: EstimationSystem, x0, P0, Q, R, p=None, linearize_at=None):
        self.sys = s = system
        self.x = np.asarray(x0, dtype=float).ravel().copy()
        self.P = _checked_cov(P0, s.nx, "P0")
        self.Q, self.R = _checked_cov(Q, s.nx, "Q"), _checked_cov(R, s.ny, "R")
        self.p = s.model.p_values if p is None else np.asarray(p, dtype=float)
        self.K = np.zeros((s.nx, s.ny))
        self.innovation, self.S = np.zeros(s.ny), self.R.copy()
        x, u = ca.SX.sym("x", s.nx), ca.SX.sym("u", s.nu)
        pp, t = ca.SX.sym("p", s.model.np_), ca.SX.sym("t")
        P, y = ca.SX.sym("P", s.nx, s.nx), ca.SX.sym("y", s.ny)
        if linearize_at is None:
            yhat, H = s.h(x, u, pp, t), s.H(x, u, pp, t)
            xn, A = s.f(x, u, pp, t), s.A(x, u, pp, t)
        else:  # constants of the linearization about (xl, ul), at the model's parameters
            xl, ul = (np.asarray(v, dtype=float).ravel() for v in linearize_at)
            at = (xl, ul, self.p, 0.0)
            H, A = ca.DM(s.H(*at)), ca.DM(s.A(*at))
            yhat = s.h(*at) + H @ (x - xl) + ca.DM(s.D(*at)) @ (u - ul)
            xn = s.f(*at) + A @ (x - xl) + ca.DM(s.B(*at)) @ (u - ul)
        R_, Q_ = ca.DM(self.R), ca.DM(self.Q)
        S = H @ P @ H.T + R_
        K = ca.solve(S, H @ P).T  # P H' S^-1, S symmetric
        e = y - yhat
        I_KH = ca.DM.eye(s.nx) - K @ H
        self._update = _Buffered(ca.Function("kf_update", [x, P, y, u, pp, t],
                                             [x + K @ e, I_KH @ P @ I_KH.T + K @ R_ @ K.T, K, S, e]))
        self._predict = _Buffered(ca.Function("kf_predict", [x, P, u, pp, t], [xn, A @ P @ A.T + Q_]))
        self._update.args[4][:] = self._predict.args[3][:] = self.p

    def update(self, y, u, t: float = 0.0) -> None:
        """The measurement y at t (u: the input held then, for outputs that depend on it)."""
        self.x, P, K, S, self.innovation = self._update(self.x, self.P, y, u, None, t)
        self.P = P.reshape(self.sys.nx, self.sys.nx)
        self.K, self.S = K.reshape(self.sys.nx, self.sys.ny), S.reshape(self.sys.ny, self.sys.ny)

    def predict(self, u, t: float = 0.0) -> None:
        """From t to t + dt with the input u held."""
        self.x, P = self._predict(self.x, self.P, u, None, t)
        self.P = P.reshape(self.sys.nx, self.sys.nx)
