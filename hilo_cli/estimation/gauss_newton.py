"""Bound-constrained nonlinear least squares, min |r(w)|^2 subject to lb <= w <= ub, by Gauss-Newton: each
iteration solves the box-constrained QP of the linearized residuals, min |J d + r|^2 within the bounds, by a
primal active-set method (dense Cholesky of the free block; J'J is positive definite when the problem
observes every variable), then backtracks along d until the cost decreases enough (Armijo). Moving horizon
estimation's windows are such problems: no convexification is needed (J'J is the Hessian's convex part), and a
linear problem is solved exactly in one iteration."""

from __future__ import annotations

import casadi as ca
import numpy as np

from hilo_cli.estimation.buffered import Buffered as _Buffered

ARMIJO = 1e-4


def box_qp(H: np.ndarray, g: np.ndarray, lo: np.ndarray, hi: np.ndarray, max_changes: int | None = None):
    """argmin 0.5 d'Hd + g'd with lo <= d <= hi (lo <= 0 <= hi), H positive definite; None if it fails."""
    n = len(g)
    d = np.zeros(n)
    at_lo, at_hi = (lo >= 0) & (g > 0), (hi <= 0) & (g < 0)  # at a bound with the gradient pointing out
    d[at_lo], d[at_hi] = lo[at_lo], hi[at_hi]
    active = at_lo | at_hi
    for _ in range(max_changes or 4 * n + 10):
        free = ~active
        target = d.copy()
        if free.any():
            rhs = -(g[free] + H[np.ix_(free, active)] @ d[active])
            try:
                target[free] = np.linalg.solve(H[np.ix_(free, free)], rhs)
            except np.linalg.LinAlgError:
                return None
        step = target - d
        with np.errstate(divide="ignore", invalid="ignore"):
            room = np.where(step < 0, (lo - d) / step, np.where(step > 0, (hi - d) / step, np.inf))
        room[active] = np.inf
        j = int(np.argmin(room))
        if room[j] < 1.0:  # a free variable hits its bound on the way: it joins the active set
            d += room[j] * step
            d[j] = lo[j] if step[j] < 0 else hi[j]
            active[j] = True
            continue
        d = target
        lam = H @ d + g  # the bounds' multipliers: >= 0 at a lower bound, <= 0 at an upper one
        wrong = np.where(active & (d <= lo), -lam, 0.0) + np.where(active & (d >= hi) & ~(d <= lo), lam, 0.0)
        if not (wrong > 1e-12 * (1.0 + np.abs(g).max())).any():
            return d
        active[int(np.argmax(wrong))] = False
    return None


class GaussNewton:
    """Solves min |r(w, par)|^2 within [lb, ub]; ``fn(w, par) -> (cost, J'J, J'r)`` is built once."""

    def __init__(self, residuals: ca.SX, w: ca.SX, par: ca.SX, lb: np.ndarray, ub: np.ndarray, tol: float = 1e-10,
                 max_iter: int = 50):
        J = ca.jacobian(residuals, w)
        self._model = _Buffered(ca.Function("gn_model", [w, par], [ca.sumsqr(residuals), ca.densify(J.T @ J),
                                                                     J.T @ residuals]))
        self._cost = _Buffered(ca.Function("gn_cost", [w, par], [ca.sumsqr(residuals)]))
        self.lb, self.ub, self.tol, self.max_iter = lb, ub, tol, max_iter
        self.iterations, self.success, self.hessian = 0, True, None

    def solve(self, w0: np.ndarray, par: np.ndarray) -> np.ndarray:
        w = np.clip(w0, self.lb, self.ub)
        self.success = False
        for it in range(1, self.max_iter + 1):
            f, H, g = self._model(w, par)
            self.hessian = H
            d = box_qp(H, g, self.lb - w, self.ub - w)
            if d is None or not np.all(np.isfinite(d)):
                self.iterations = it
                return w
            slope = g @ d  # half the directional derivative of |r|^2 (g = J'r); < 0 for a descent step
            t = 1.0
            while t > 1e-8:
                if float(self._cost(w + t * d, par)[0][0]) <= f[0] + 2 * ARMIJO * t * slope:
                    break
                t *= 0.5
            w = np.clip(w + t * d, self.lb, self.ub)
            if np.max(np.abs(t * d)) <= self.tol * (1.0 + np.max(np.abs(w))) or -slope <= self.tol ** 2 * (1 + f[0]):
                self.iterations, self.success = it, True
                self.hessian = self._model(w, par)[1]
                return w
        self.iterations = self.max_iter
        return w
