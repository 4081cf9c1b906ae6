"""The unscented Kalman filter with van der Merwe's scaled sigma points (alpha, beta, kappa; Julier's
unscaled points are alpha = 1, beta = 0). The points pass through the model's step and outputs in one mapped
CasADi call each. After the prediction the points are drawn again from the predicted mean and covariance, and
those pass through the outputs."""

from __future__ import annotations

import numpy as np
from scipy.linalg import cholesky

from hilo_cli.estimation.kalman import _checked_cov
from hilo_cli.estimation.system import EstimationSystem


class SigmaPoints:
    def __init__(self, n: int, alpha: float = 1.0, beta: float = 0.0, kappa: float = 0.0):
        self.n, self.alpha, self.beta, self.kappa = n, alpha, beta, kappa
        self.lam = alpha ** 2 * (n + kappa) - n
        if n + self.lam <= 0:
            raise ValueError(f"alpha^2 (n + kappa) must be positive (n = {n}), got {alpha ** 2 * (n + kappa):g}")
        c = 0.5 / (n + self.lam)
        self.Wm, self.Wc = np.full(2 * n + 1, c), np.full(2 * n + 1, c)
        self.Wm[0] = self.lam / (n + self.lam)
        self.Wc[0] = self.lam / (n + self.lam) + (1 - alpha ** 2 + beta)

    def points(self, x: np.ndarray, P: np.ndarray) -> np.ndarray:
        """(2n + 1) x n: x, then x plus and minus each row of the upper Cholesky factor of (n + lambda) P."""
        U = cholesky((self.lam + self.n) * P)  # upper: U'U = (n + lambda) P
        return np.vstack([x, x + U, x - U])


def unscented_transform(Y: np.ndarray, Wm: np.ndarray, Wc: np.ndarray, noise: np.ndarray):
    mean = Wm @ Y
    d = Y - mean
    return mean, (d.T * Wc) @ d + noise


class UnscentedKalmanFilter:
    def __init__(self, system: EstimationSystem, x0, P0, Q, R, p=None, alpha: float = 1.0, beta: float = 0.0,
                 kappa: float = 0.0):
        self.sys = s = system
        self.x = np.asarray(x0, dtype=float).ravel().copy()
        self.P = _checked_cov(P0, s.nx, "P0")
        self.Q, self.R = _checked_cov(Q, s.nx, "Q"), _checked_cov(R, s.ny, "R")
        self.p = s.model.p_values if p is None else np.asarray(p, dtype=float)
        self.sp = SigmaPoints(s.nx, alpha, beta, kappa)
        self.sigmas = self.sp.points(self.x, self.P)
        self.K = np.zeros((s.nx, s.ny))
        self.innovation, self.S = np.zeros(s.ny), self.R.copy()

    def update(self, y, u, t: float = 0.0) -> None:
        """The measurement y at t, through the current sigma points (drawn at the last prediction)."""
        Wm, Wc = self.sp.Wm, self.sp.Wc
        Yh = self.sys.h_many(self.sigmas, np.asarray(u, dtype=float), self.p, t)
        yhat, self.S = unscented_transform(Yh, Wm, Wc, self.R)
        Pxy = ((self.sigmas - self.x).T * Wc) @ (Yh - yhat)
        self.K = Pxy @ np.linalg.inv(self.S)
        self.innovation = np.asarray(y, dtype=float).ravel() - yhat
        self.x = self.x + self.K @ self.innovation
        self.P = self.P - self.K @ self.S @ self.K.T

    def predict(self, u, t: float = 0.0) -> None:
        X = self.sys.f_many(self.sp.points(self.x, self.P), np.asarray(u, dtype=float), self.p, t)
        self.x, self.P = unscented_transform(X, self.sp.Wm, self.sp.Wc, self.Q)
        self.sigmas = self.sp.points(self.x, self.P)
