"""The unscented Kalman filter with van der Merwe's scaled sigma points (alpha, beta, kappa; Julier's
unscaled points are alpha = 1, beta = 0). The update and the prediction are each one CasADi function (the
Cholesky factor, the points, their images through the outputs or the step, the unscented transform), called
through buffers: about 13 microseconds a step on the CSTR. After the prediction the points are drawn again
from the predicted mean and covariance, as filterpy 2 does, and those pass through the outputs."""

from __future__ import annotations

import casadi as ca
import numpy as np
from scipy.linalg import cholesky

from hilo_cli.estimation.buffered import Buffered as _Buffered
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


class UnscentedKalmanFilter:
    """Each of update and predict is one CasADi function (the sigma points, their images, the transform),
    called through buffers."""

    def __init__(self, system: EstimationSystem, x0, P0, Q, R, p=None, alpha: float = 1.0, beta: float = 0.0,
                 kappa: float = 0.0):
        self.sys = s = system
        self.x = np.asarray(x0, dtype=float).ravel().copy()
        self.P = _checked_cov(P0, s.nx, "P0")
        self.Q, self.R = _checked_cov(Q, s.nx, "Q"), _checked_cov(R, s.ny, "R")
        self.p = s.model.p_values if p is None else np.asarray(p, dtype=float)
        self.sp = sp = SigmaPoints(s.nx, alpha, beta, kappa)
        self.sigmas = sp.points(self.x, self.P)
        self.K = np.zeros((s.nx, s.ny))
        self.innovation, self.S = np.zeros(s.ny), self.R.copy()
        n, m = s.nx, s.ny
        x, u = ca.SX.sym("x", n), ca.SX.sym("u", s.nu)
        pp, t = ca.SX.sym("p", s.model.np_), ca.SX.sym("t")
        P, y = ca.SX.sym("P", n, n), ca.SX.sym("y", m)
        Sg = ca.SX.sym("sigmas", 2 * n + 1, n)
        Wm, Wc = ca.DM(sp.Wm).T, ca.DM(sp.Wc)

        def points(xm, Pm):
            U = ca.chol((sp.lam + n) * Pm)  # upper: U'U = (n + lambda) P, as scipy's cholesky
            return ca.vertcat(xm.T, ca.repmat(xm.T, n, 1) + U, ca.repmat(xm.T, n, 1) - U)

        def transform(Y, noise):
            mean = (Wm @ Y).T
            d = Y - ca.repmat(mean.T, Y.shape[0], 1)
            return mean, d.T @ (d * ca.repmat(Wc, 1, Y.shape[1])) + noise

        Yh = ca.vertcat(*[s.h(Sg[i, :].T, u, pp, t).T for i in range(2 * n + 1)])
        yhat, S = transform(Yh, ca.DM(self.R))
        dX = Sg - ca.repmat(x.T, 2 * n + 1, 1)
        Pxy = dX.T @ ((Yh - ca.repmat(yhat.T, 2 * n + 1, 1)) * ca.repmat(Wc, 1, m))
        K = ca.solve(S, Pxy.T).T
        e = y - yhat
        self._update = _Buffered(ca.Function("ukf_update", [x, P, Sg, y, u, pp, t],
                                             [x + K @ e, P - K @ S @ K.T, K, S, e]))
        Sx = points(x, P)
        Xf = ca.vertcat(*[s.f(Sx[i, :].T, u, pp, t).T for i in range(2 * n + 1)])
        xp, Pp = transform(Xf, ca.DM(self.Q))
        self._predict = _Buffered(ca.Function("ukf_predict", [x, P, u, pp, t], [xp, Pp, points(xp, Pp)]))
        self._update.args[5][:] = self._predict.args[3][:] = self.p

    def update(self, y, u, t: float = 0.0) -> None:
        """The measurement y at t, through the current sigma points (drawn at the last prediction)."""
        self.x, P, K, S, self.innovation = self._update(self.x, self.P, self.sigmas, y, u, None, t)
        self.P = P.reshape(self.sys.nx, self.sys.nx)
        self.K, self.S = K.reshape(self.sys.nx, self.sys.ny), S.reshape(self.sys.ny, self.sys.ny)

    def predict(self, u, t: float = 0.0) -> None:
        self.x, P, sigmas = self._predict(self.x, self.P, u, None, t)
        self.P, self.sigmas = P.reshape(self.sys.nx, self.sys.nx), sigmas.reshape(self.sigmas.shape)
