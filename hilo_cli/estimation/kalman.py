"""Kalman filters on an EstimationSystem: the linear filter (the model linearized once, about a point) and
the extended filter (linearized about each estimate, Jacobians from CasADi).

Each sample is update(y) with the measurement taken at t_k, then predict(u) to t_{k+1} with the input applied
over the interval. The covariance update is Joseph's form, (I - KH) P (I - KH)' + K R K', which stays
symmetric and positive semidefinite where P - KHP would not."""

from __future__ import annotations

import numpy as np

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
    there once (exact for a linear model, whatever the point)."""

    def __init__(self, system: EstimationSystem, x0, P0, Q, R, p=None, linearize_at=None):
        self.sys = s = system
        self.x = np.asarray(x0, dtype=float).ravel().copy()
        self.P = _checked_cov(P0, s.nx, "P0")
        self.Q, self.R = _checked_cov(Q, s.nx, "Q"), _checked_cov(R, s.ny, "R")
        self.p = s.model.p_values if p is None else np.asarray(p, dtype=float)
        self.K = np.zeros((s.nx, s.ny))
        self.innovation, self.S = np.zeros(s.ny), self.R.copy()
        self._lin = None
        if linearize_at is not None:
            xl, ul = (np.asarray(v, dtype=float).ravel() for v in linearize_at)
            args = (xl, ul, self.p, 0.0)
            self._lin = {"x": xl, "u": ul, "f": np.array(s.f(*args)).ravel(), "A": np.array(s.A(*args)),
                         "B": np.array(s.B(*args)), "h": np.array(s.h(*args)).ravel(), "H": np.array(s.H(*args)),
                         "D": np.array(s.D(*args))}

    def _h(self, x, u, t):
        if self._lin is None:
            args = (x, u, self.p, t)
            return np.array(self.sys.h(*args)).ravel(), np.array(self.sys.H(*args))
        L = self._lin
        return L["h"] + L["H"] @ (x - L["x"]) + L["D"] @ (u - L["u"]), L["H"]

    def _f(self, x, u, t):
        if self._lin is None:
            args = (x, u, self.p, t)
            return np.array(self.sys.f(*args)).ravel(), np.array(self.sys.A(*args))
        L = self._lin
        return L["f"] + L["A"] @ (x - L["x"]) + L["B"] @ (u - L["u"]), L["A"]

    def update(self, y, u, t: float = 0.0) -> None:
        """The measurement y at t (u: the input held then, for outputs that depend on it)."""
        yhat, H = self._h(self.x, np.asarray(u, dtype=float), t)
        PHt = self.P @ H.T
        self.S = H @ PHt + self.R
        self.K = PHt @ np.linalg.inv(self.S)
        self.innovation = np.asarray(y, dtype=float).ravel() - yhat
        self.x = self.x + self.K @ self.innovation
        I_KH = np.eye(self.sys.nx) - self.K @ H
        self.P = I_KH @ self.P @ I_KH.T + self.K @ self.R @ self.K.T

    def predict(self, u, t: float = 0.0) -> None:
        """From t to t + dt with the input u held."""
        self.x, A = self._f(self.x, np.asarray(u, dtype=float), t)
        self.P = A @ self.P @ A.T + self.Q
