"""The particle filter (sequential importance resampling): particles moved through the model's step in one
mapped CasADi call, process noise drawn from Q, weights from the measurement's Gaussian likelihood under R
(in logarithms, so that far-off particles do not underflow the rest), and resampling (systematic, stratified
or multinomial) when the effective sample size falls below a share of the particles, with optional
roughening (Gordon, Salmond and Smith's jitter against sample impoverishment)."""

from __future__ import annotations

import numpy as np

from hilo_cli.errors import HiloError
from hilo_cli.estimation.kalman import _checked_cov
from hilo_cli.estimation.system import EstimationSystem

RESAMPLING = ("systematic", "stratified", "multinomial")


class ParticlesLost(HiloError):
    """Every particle left the region where the model is finite, or has zero likelihood (exit 1)."""


def resample(weights: np.ndarray, how: str, rng: np.random.Generator) -> np.ndarray:
    """Indices of the particles kept: each drawn with its weight's probability."""
    n = len(weights)
    cdf = np.cumsum(weights)
    cdf[-1] = 1.0  # against rounding: every draw finds a particle
    if how == "systematic":
        u = (rng.random() + np.arange(n)) / n
    elif how == "stratified":
        u = (rng.random(n) + np.arange(n)) / n
    elif how == "multinomial":
        u = np.sort(rng.random(n))
    else:
        raise ValueError(f"unknown resampling '{how}'; one of {', '.join(RESAMPLING)}")
    return np.searchsorted(cdf, u, side="right").clip(0, n - 1)


class ParticleFilter:
    def __init__(self, system: EstimationSystem, x0, P0, Q, R, p=None, particles: int = 1000,
                 resampling: str = "systematic", threshold: float = 0.5, roughening: float = 0.0, seed: int = 0):
        if resampling not in RESAMPLING:
            raise ValueError(f"unknown resampling '{resampling}'; one of {', '.join(RESAMPLING)}")
        self.sys = s = system
        self.n, self.how, self.threshold, self.roughening = int(particles), resampling, threshold, roughening
        P0 = _checked_cov(P0, s.nx, "P0")
        self.Q, self.R = _checked_cov(Q, s.nx, "Q"), _checked_cov(R, s.ny, "R")
        self.R_inv = np.linalg.inv(self.R)
        self.p = s.model.p_values if p is None else np.asarray(p, dtype=float)
        self.rng = np.random.default_rng(seed)
        self.X = self.rng.multivariate_normal(np.asarray(x0, dtype=float).ravel(), P0, size=self.n)
        self.w = np.full(self.n, 1.0 / self.n)
        self.ess, self.resampled = float(self.n), False
        self._moments()

    def _moments(self) -> None:
        ok = np.all(np.isfinite(self.X), axis=1)  # after a prediction that blew some particles up
        w = np.where(ok, self.w, 0.0)
        w = w / w.sum() if w.sum() > 0 else w
        X = np.where(ok[:, None], self.X, 0.0)
        self.x = w @ X
        d = X - self.x
        self.P = (d.T * w) @ d

    def update(self, y, u, t: float = 0.0) -> None:
        """Weights from the measurement y at t; resampled when the effective sample size falls below
        threshold * particles (reported as ``ess``, before resampling)."""
        r = np.asarray(y, dtype=float).ravel() - self.sys.h_many(self.X, np.asarray(u, dtype=float), self.p, t)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            logw = np.log(self.w) - 0.5 * np.einsum("ij,jk,ik->i", r, self.R_inv, r)
        alive = np.isfinite(logw) & np.all(np.isfinite(self.X), axis=1)  # a particle the model blew up is dead
        if not alive.any():
            raise ParticlesLost(f"every particle of the particle filter has zero likelihood or left the region "
                                f"where the model is finite at t = {t:g}: widen P0 or Q, or use more particles")
        w = np.zeros(self.n)
        w[alive] = np.exp(logw[alive] - logw[alive].max())
        self.w = w / w.sum()
        if not alive.all():  # dead ones (weight 0) parked at the mean of the others, so no NaN spreads
            self.X = np.where(alive[:, None], self.X, self.w[alive] @ self.X[alive])
        self._moments()
        self.ess = float(1.0 / np.sum(self.w ** 2))
        self.resampled = self.ess < self.threshold * self.n
        if self.resampled:
            self.X = self.X[resample(self.w, self.how, self.rng)]
            self.w = np.full(self.n, 1.0 / self.n)
            if self.roughening > 0:
                spread = self.X.max(axis=0) - self.X.min(axis=0)
                sigma = self.roughening * spread * self.n ** (-1.0 / self.sys.nx)
                self.X = self.X + sigma * self.rng.standard_normal(self.X.shape)

    def predict(self, u, t: float = 0.0) -> None:
        X = self.sys.f_many(self.X, np.asarray(u, dtype=float), self.p, t)
        self.X = X + self.rng.multivariate_normal(np.zeros(self.sys.nx), self.Q, size=self.n)
        self._moments()
