"""Moving horizon estimation: at each sample, the state trajectory over the last N intervals that best explains
the window's measurements, as a weighted nonlinear least-squares problem with bounds.

The window at sample k holds the states x_{k-N} .. x_k (the decision variables, estimated parameters among them)
and the measurements y_{k-N} .. y_k, the newest included; its cost is

    |x_{k-N} - xbar|^2_W  +  sum_i |y_i - h(x_i)|^2_{R^-1}  +  sum_i |x_{i+1} - f(x_i, u_i)|^2_{Q^-1}

with the arrival cost on the window's first state. The process noise is the gap between a state and the
prediction from the one before (no equality constraints: multiple shooting with penalized defects), so bounds
on states are bounds on variables. The arrival cost is one of
- ``smoothed`` (default): xbar is the previous window's estimate of the new first state and W the inverse of a
  covariance carried by the EKF's recursion (update with the leaving measurement, prediction), linearized at
  the window's estimates: robust where an EKF is not (Rawlings and Mayne's reaction), not the Kalman filter
  exactly in the linear case (the window's measurements count in xbar and again in the window);
- ``ekf``: a Kalman filter that runs N samples behind, on the measurements that leave the window, gives xbar
  (its prediction, projected onto the bounds) and W (the inverse of its covariance). On a linear-Gaussian model
  without active bounds the estimate then equals the Kalman filter's exactly;
- ``fixed``: xbar is the previous window's estimate of the new first state, W = P0^-1 throughout;
- ``none``: no arrival cost (the window's data alone; only well posed once the window observes the state).

Until N + 1 measurements have arrived the window grows: the stages before the first measurement are inactive
(held at xbar, apart from the problem) and the arrival cost sits on the first active one, with the initial
guess and P0. One NLP serves every sample; its data enter as parameters. The reported covariance of x_k is the
Gauss-Newton one, the last block of the inverse of J'J (J: the whitened residuals' Jacobian): the Kalman
filter's P_{k|k} in the linear case."""

from __future__ import annotations

import casadi as ca
import numpy as np

from hilo_cli.control.qp_options import qp_options
from hilo_cli.estimation.gauss_newton import GaussNewton
from hilo_cli.estimation.kalman import KalmanFilter, _checked_cov
from hilo_cli.estimation.system import EstimationSystem
from hilo_cli.spec.solver_options import CASADI_NLP

ARRIVAL_COSTS = ("ekf", "smoothed", "fixed", "none")


def _root_inverse(M: np.ndarray) -> np.ndarray:
    """L with L'L = M^-1 for a symmetric positive definite M (whitens a residual of covariance M), through the
    eigen-decomposition, which holds where an explicit inverse would overflow or a Cholesky factor fail."""
    lam, V = np.linalg.eigh(0.5 * (M + M.T))
    lam = np.maximum(lam, np.max(lam) * 1e-300 if np.max(lam) > 0 else 1e-300)
    return (V / np.sqrt(lam)).T


def _last_block_inverse(JtJ: np.ndarray, n: int) -> np.ndarray:
    """The last n x n block of (J'J)^-1; NaN where J'J is singular to working precision (the window does not
    observe some variable: its covariance is unknown, not zero)."""
    try:
        L = np.linalg.cholesky(JtJ)
    except np.linalg.LinAlgError:
        return np.full((n, n), np.nan)
    d = np.diag(L)
    if d.min() <= 1e-7 * d.max():  # condition number of J'J above about 1e14
        return np.full((n, n), np.nan)
    E = np.zeros((len(JtJ), n))
    E[-n:] = np.eye(n)
    Z = np.linalg.solve(L, E)  # (J'J)^-1 = L^-T L^-1: its last block is Z'Z
    return Z.T @ Z


def _ekf_step(s: EstimationSystem, P, x, y, um, ua, p, t, Q, R) -> np.ndarray:
    """P after the EKF's update with y and prediction over one step, both linearized at x."""
    H = s.hH(x, um, p, t)[1].reshape(s.ny, s.nx)
    K = np.linalg.solve(H @ P @ H.T + R, H @ P).T
    I_KH = np.eye(s.nx) - K @ H
    P = I_KH @ P @ I_KH.T + K @ R @ K.T
    A = s.fA(x, ua, p, t)[1].reshape(s.nx, s.nx)
    return A @ P @ A.T + Q


class _Window:
    """The window's data (measurements, inputs, times, which stages are active), shifted by one per sample."""

    def __init__(self, sys: EstimationSystem, N: int):
        self.Y, self.Um = np.zeros((sys.ny, N + 1)), np.zeros((sys.nu, N + 1))
        self.Ua, self.T, self.active = np.zeros((sys.nu, N)), np.zeros(N + 1), np.zeros(N + 1)
        self.pending = np.zeros(sys.nu)  # the input applied since the newest measurement

    def oldest(self):
        return self.Y[:, 0].copy(), self.Um[:, 0].copy(), self.Ua[:, 0].copy(), float(self.T[0])

    def push(self, y, u, t: float) -> None:
        for A in (self.Y, self.Um, self.Ua, self.T, self.active):
            A[..., :-1] = A[..., 1:]
        self.Y[:, -1], self.Um[:, -1], self.T[-1], self.active[-1] = y, u, t, 1.0
        self.Ua[:, -1] = self.pending

    @property
    def full(self) -> bool:
        return bool(self.active[0])


class MovingHorizonEstimator:
    """update(y, u, t) solves the window ending at the measurement y; predict(u, t) records the input applied
    until the next one. ``x`` and ``P``: the estimate of the newest state and its covariance (after predict:
    the prediction and A P A' + Q); ``innovation`` and ``S``: the newest measurement's residual against the
    prediction and its covariance H P H' + R (for NIS)."""

    def __init__(self, system: EstimationSystem, x0, P0, Q, R, horizon: int, arrival: str = "smoothed",
                 lb=None, ub=None, p=None, solver=None):
        if horizon < 1:
            raise ValueError(f"the horizon is at least 1 interval, got {horizon}")
        if arrival not in ARRIVAL_COSTS:
            raise ValueError(f"arrival is one of {', '.join(ARRIVAL_COSTS)}, got {arrival!r}")
        self.sys = s = system
        self.N = N = horizon
        self.arrival, n = arrival, s.nx
        self.x0 = np.asarray(x0, dtype=float).ravel().copy()
        self.P0 = _checked_cov(P0, n, "P0")
        self.Q, self.R = _checked_cov(Q, n, "Q"), _checked_cov(R, s.ny, "R")
        self.p = s.model.p_values.copy() if p is None else np.asarray(p, dtype=float)
        self.lb = np.full(n, -np.inf) if lb is None else np.asarray(lb, dtype=float)
        self.ub = np.full(n, np.inf) if ub is None else np.asarray(ub, dtype=float)
        self.x, self.P = self._project(self.x0), self.P0.copy()
        self.innovation, self.S = np.zeros(s.ny), self.R.copy()
        self.window = _Window(s, N)
        self.xbar, self.Lw = self._project(self.x0), self._arrival_weight(self.P0)
        self.iterations = 0
        self.lagged = KalmanFilter(s, self.x0, self.P0, self.Q, self.R, p=self.p) if arrival == "ekf" else None
        self._Pa = self.P0.copy()  # the arrival covariance of `smoothed`
        self.X = np.tile(self._project(self.x0)[:, None], (1, N + 1))
        self.failures, self.iterations, self.success = 0, 0, True
        self._build(solver)

    def _project(self, x: np.ndarray) -> np.ndarray:
        return np.clip(x, self.lb, self.ub)

    def _arrival_weight(self, P: np.ndarray) -> np.ndarray:
        return np.zeros_like(P) if self.arrival == "none" else _root_inverse(P)

    def _residuals(self):
        """The whitened residuals r(X; data) as an SX expression, the decision variables and the parameters."""
        s, N, n = self.sys, self.N, self.sys.nx
        X = ca.SX.sym("X", n, N + 1)
        xbar, Lw = ca.SX.sym("xbar", n), ca.SX.sym("Lw", n, n)
        Y, Um = ca.SX.sym("Y", s.ny, N + 1), ca.SX.sym("Um", s.nu, N + 1)
        Ua, T, act = ca.SX.sym("Ua", s.nu, N), ca.SX.sym("T", 1, N + 1), ca.SX.sym("act", 1, N + 1)
        p = ca.SX.sym("p", s.model.np_)
        Lr, Lq = ca.DM(_root_inverse(self.R)), ca.DM(_root_inverse(self.Q))
        pred = s.f.map(N)(X[:, :N], Ua, p, T[:N])
        meas = s.h.map(N + 1)(X, Um, p, T)
        res = []
        for i in range(N + 1):
            first = act[i] - (act[i - 1] if i else 0)  # 1 at the first active stage, else 0
            res += [first * (Lw @ (X[:, i] - xbar)), (1 - act[i]) * (X[:, i] - xbar),
                    act[i] * (Lr @ (Y[:, i] - meas[:, i]))]
            if i < N:
                res.append(act[i] * (Lq @ (X[:, i + 1] - pred[:, i])))
        params = [xbar, ca.vec(Lw), ca.vec(Y), ca.vec(Um), ca.vec(Ua), T.T, act.T, p]
        return ca.vertcat(*res), ca.vec(X), ca.vertcat(*params)

    def _build(self, solver) -> None:
        r, w, par = self._residuals()
        self._lbw, self._ubw = np.tile(self.lb, self.N + 1), np.tile(self.ub, self.N + 1)
        name = "gauss_newton" if solver is None else solver.name
        self._gn = self._solver = None
        if name == "gauss_newton":
            tol, max_iter = (None, 50) if solver is None else (solver.tol, solver.max_iter)
            self._gn = GaussNewton(r, w, par, self._lbw, self._ubw, tol or 1e-10, max_iter)
            return
        self._jtj = ca.Function("mhe_jtj", [w, par], [ca.mtimes((J := ca.jacobian(r, w)).T, J)])
        cost = ca.Function("mhe_cost", [w, par], [ca.sumsqr(r)])
        wm, pm = ca.MX.sym("w", w.shape[0]), ca.MX.sym("par", par.shape[0])
        name, opts = _solver_options(solver)
        self._solver = ca.nlpsol("mhe", name, {"x": wm, "p": pm, "f": cost(wm, pm)}, opts)

    def _parameters(self) -> np.ndarray:
        d = self.window
        return np.concatenate([self.xbar, self.Lw.ravel(order="F"), d.Y.ravel(order="F"), d.Um.ravel(order="F"),
                               d.Ua.ravel(order="F"), d.T, d.active, self.p])

    def update(self, y, u, t: float = 0.0) -> None:
        """The measurement y at t (u: the input held then): the window moves on by one and is solved."""
        d, s = self.window, self.sys
        # the innovation of the prediction and its covariance (the Kalman filter's in the linear case): for NIS
        yhat, H = s.hH(self.x, u, self.p, t)
        H = H.reshape(s.ny, s.nx)
        self.innovation = np.asarray(y, dtype=float).ravel() - yhat
        self.S = H @ self.P @ H.T + self.R
        if d.full:  # the oldest stage leaves the window: its data go into the arrival cost of the next one
            self._slide(*d.oldest())
        d.push(np.asarray(y, dtype=float).ravel(), np.asarray(u, dtype=float).ravel(), t)
        X = self.X
        X[:, :-1] = X[:, 1:]  # the previous solution shifted, the newest state its prediction
        X[:, -1] = self._project(s.fA(X[:, -2], d.pending, self.p, d.T[-2])[0])
        if not d.full:
            X[:, ~d.active.astype(bool)] = self.xbar[:, None]
        w, JtJ = self._solve(X.ravel(order="F"), self._parameters())
        self.X = w.reshape((s.nx, self.N + 1), order="F")
        self.x = self.X[:, -1].copy()
        self.P = np.full((s.nx, s.nx), np.nan)
        if JtJ is not None:
            self.P = _last_block_inverse(JtJ, s.nx)

    def _slide(self, y, um, ua, t: float) -> None:
        if self.arrival in ("fixed", "smoothed"):
            self.xbar = self._project(self.X[:, 1])
        if self.arrival == "smoothed":  # the covariance by the EKF's recursion, linearized at the estimate
            self._Pa = _ekf_step(self.sys, self._Pa, self.X[:, 0], y, um, ua, self.p, t, self.Q, self.R)
            self.Lw = _root_inverse(self._Pa)
        elif self.arrival == "ekf":
            self.lagged.update(y, um, t)
            self.lagged.predict(ua, t)
            self.xbar, self.Lw = self._project(self.lagged.x), _root_inverse(self.lagged.P)

    def _solve(self, w0: np.ndarray, par: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The window's solution from w0, and J'J there."""
        if self._gn is not None:
            w = self._gn.solve(w0, par)
            ok, self.iterations, JtJ = self._gn.success, self._gn.iterations, self._gn.hessian
        else:
            sol = self._solver(x0=w0, p=par, lbx=self._lbw, ubx=self._ubw)
            stats = self._solver.stats()
            w, ok = np.asarray(sol["x"]).ravel(), bool(stats.get("success", False))
            self.iterations = int(stats.get("iter_count", -1))
            JtJ = np.asarray(self._jtj(w, par)) if np.all(np.isfinite(w)) else None
        self.success = ok and bool(np.all(np.isfinite(w)))
        if not self.success:
            self.failures += 1
        return (w, JtJ) if np.all(np.isfinite(w)) else (w0, None)

    def predict(self, u, t: float = 0.0) -> None:
        """Records the input applied from the newest measurement on, and predicts x to the next sample."""
        self.window.pending = np.asarray(u, dtype=float).ravel().copy()
        self.x, A = self.sys.fA(self.x, self.window.pending, self.p, t)
        A = A.reshape(self.sys.nx, self.sys.nx)
        self.P = A @ self.P @ A.T + self.Q  # the prediction's covariance (NaN stays NaN)


def _solver_options(solver) -> tuple[str, dict]:
    """nlpsol's plugin and options for the spec's solver section (ipopt or sqpmethod)."""
    name, tol, max_iter = solver.name, solver.tol or 1e-8, solver.max_iter
    opts: dict = {"print_time": False, "error_on_fail": False, "expand": True}
    if name == "ipopt":
        opts["ipopt"] = {"print_level": 0, "sb": "yes", "tol": tol, "max_iter": max_iter, "bound_relax_factor": 0.0}
    elif name == "sqpmethod":
        opts.update({"qpsol": "qrqp", "qpsol_options": qp_options("qrqp", min(tol, 1e-10), sparse=True),
                     "print_header": False, "print_iteration": False, "print_status": False, "tol_pr": tol,
                     "tol_du": tol, "max_iter": max_iter, "convexify_strategy": "eigen-clip"})
    else:
        raise ValueError(f"moving horizon estimation solves with ipopt or sqpmethod, not {name}")
    for key, val in solver.options.items():  # checked against the allow-lists
        if key in CASADI_NLP or name == "sqpmethod":
            opts[key] = val
        else:
            opts.setdefault(name, {})[key.removeprefix(name + ".")] = val
    return name, opts
