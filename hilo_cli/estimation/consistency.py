"""Whether an estimator's covariances fit its errors (Bar-Shalom, Li and Kirubarajan, "Estimation with
Applications to Tracking and Navigation", 5.4): the normalized estimation error squared e' P^-1 e (NEES, e the
estimate minus the truth) and the normalized innovation squared v' S^-1 v (NIS, v the innovation, S its
covariance). For a consistent filter each is chi-square distributed with n (or ny) degrees of freedom, so the
average of K of them lies, with probability 0.95, between chi2.ppf(0.025, K n) / K and chi2.ppf(0.975, K n) / K
(the K values taken as independent)."""

from __future__ import annotations

import numpy as np


def normalized_square(e, C) -> float:
    """e' C^-1 e; NaN where C is singular or anything is not finite."""
    e, C = np.asarray(e, dtype=float).ravel(), np.atleast_2d(np.asarray(C, dtype=float))
    if not (np.all(np.isfinite(e)) and np.all(np.isfinite(C))):
        return float("nan")
    try:
        return float(e @ np.linalg.solve(C, e))
    except np.linalg.LinAlgError:
        return float("nan")


def nees(estimator, truth) -> float:
    """The NEES of the estimator's estimate x and covariance P against the true state."""
    return normalized_square(np.asarray(estimator.x, dtype=float) - np.asarray(truth, dtype=float), estimator.P)


def nis(estimator) -> float | None:
    """The NIS of the estimator's last update, or None for an estimator without innovation and S (the particle
    filter)."""
    v, S = getattr(estimator, "innovation", None), getattr(estimator, "S", None)
    if v is None or S is None:
        return None
    return normalized_square(v, S)


def chi2_band(values, dof: int) -> dict:
    """The average of ``values`` (each chi-square with ``dof`` degrees of freedom for a consistent estimator)
    over the steps that have one, and its two-sided 95% bounds; ``not_finite`` counts the steps whose value is
    infinite or missing (a singular or unknown covariance, a diverged estimate): with any, the estimator is not
    called consistent (inside_95 false)."""
    from scipy.special import gammaincinv  # chi2.ppf(q, k) = 2 gammaincinv(k / 2, q), without scipy.stats' import

    v = np.asarray(values, dtype=float)
    bad = int(np.sum(~np.isfinite(v)))
    v = v[np.isfinite(v)]
    K = len(v)
    if K == 0:
        return {"average": None, "lower_95": None, "upper_95": None, "inside_95": None if not bad else False,
                "steps": 0, "not_finite": bad, "dof": dof}
    avg = float(v.mean())
    lo, hi = float(2 * gammaincinv(K * dof / 2, 0.025) / K), float(2 * gammaincinv(K * dof / 2, 0.975) / K)
    return {"average": avg, "lower_95": lo, "upper_95": hi, "inside_95": bool(lo <= avg <= hi) and not bad,
            "steps": K, "not_finite": bad, "dof": dof}


def step_columns(estimator, truth) -> dict:
    """The trajectory's columns of one step: nees (over the states, the first len(truth) entries of the estimate;
    estimated parameters left out) and nis (for the Kalman filters and MHE)."""
    n = len(truth)
    out = {"nees": normalized_square(np.asarray(estimator.x, dtype=float)[:n] - np.asarray(truth, dtype=float),
                                     np.atleast_2d(estimator.P)[:n, :n])}
    v = nis(estimator)
    if v is not None:
        out["nis"] = v
    return out
