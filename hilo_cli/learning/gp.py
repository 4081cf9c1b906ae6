"""Gaussian-process components: fitted with scikit-learn (one independent GP per output, after an explicit
least-squares mean function), kept as plain numpy arrays (no pickle), and rebuilt as CasADi expressions from
those arrays alone, so that the controller and ``hilo validate`` never import scikit-learn.

The rebuild follows scikit-learn's GaussianProcessRegressor.predict: with K* = k(x, X), alpha = (K + noise I)^-1 y
and L the Cholesky factor of K + noise I (both of the normalized target when normalize_y),

    mean(x) = m(x) + y_std * K* . alpha + y_mean,    var(x) = y_std^2 * max(k(x, x) - |L^-1 K*|^2, 0).
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
from scipy.linalg import solve_triangular

from hilo_cli.errors import ParseError
from hilo_cli.learning.kernels import (
    casadi_kernel,
    casadi_kernel_diag,
    fitted_values,
    numpy_kernel,
    numpy_kernel_diag,
    parse_kernel,
    to_sklearn,
    value_count,
)

MEANS = ("zero", "constant", "linear")
_FLOOR = 1e-300  # variances are clipped here, not at 0: sqrt keeps a finite (zero) derivative where clipped
_FIELDS = ("kernel", "values", "X", "alpha", "L", "y_mean", "y_std", "mean_coef", "log_marginal_likelihood")


@dataclass
class GpOutput:
    """One output of a GP component (the outputs are independent GPs)."""

    kernel: str  # the kernel expression
    values: np.ndarray  # fitted hyperparameters, in the order of kernels.fitted_values
    X: np.ndarray  # training inputs (n x d)
    alpha: np.ndarray  # (n,) scikit-learn's alpha_, of the normalized residual when normalizing
    L: np.ndarray  # (n x n) scikit-learn's L_, the lower Cholesky factor of K + noise I
    y_mean: float = 0.0  # normalize_y's shift (0 without normalizing)
    y_std: float = 1.0  # normalize_y's scale (1 without normalizing)
    mean_coef: np.ndarray = field(default_factory=lambda: np.zeros(0))  # [] zero, [c] constant, [c, w..] linear
    log_marginal_likelihood: float = 0.0


def _design(X: np.ndarray, mean: str) -> np.ndarray:
    """The regressors of the mean function: no column ('zero'), a column of ones, or ones and X ('linear')."""
    ones = np.ones((len(X), 0 if mean == "zero" else 1))
    return np.hstack([ones, X]) if mean == "linear" else ones


def from_sklearn(kernel: str, gpr, mean_coef=()) -> GpOutput:
    """The arrays of a fitted GaussianProcessRegressor (read from its attributes; scikit-learn is not imported)."""
    X = np.array(gpr.X_train_, dtype=float)
    return GpOutput(kernel=kernel, values=fitted_values(parse_kernel(kernel), gpr.kernel_, X.shape[1]), X=X,
                    alpha=np.array(gpr.alpha_, dtype=float).ravel(), L=np.array(gpr.L_, dtype=float),
                    y_mean=float(np.ravel(gpr._y_train_mean)[0]), y_std=float(np.ravel(gpr._y_train_std)[0]),
                    mean_coef=np.array(mean_coef, dtype=float).ravel(),
                    log_marginal_likelihood=float(gpr.log_marginal_likelihood_value_))


def _check_fit(X, Y, kernels, mean: str, noise: float, restarts: int):
    X, Y = np.asarray(X, dtype=float), np.asarray(Y, dtype=float)
    X = X[:, None] if X.ndim == 1 else X
    Y = Y[:, None] if Y.ndim == 1 else Y
    if X.ndim != 2 or Y.ndim != 2 or len(X) != len(Y) or X.size == 0 or Y.size == 0:
        raise ValueError(f"the inputs have shape {X.shape} and the targets {Y.shape}; expected (n, d) and "
                         "(n, outputs) with the same n")
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(Y))):
        raise ValueError("the training data holds values that are not finite (nan or inf)")
    kernels = [kernels] * Y.shape[1] if isinstance(kernels, str) else list(kernels)
    if len(kernels) != Y.shape[1]:
        raise ValueError(f"{Y.shape[1]} outputs but {len(kernels)} kernels; give one kernel per output")
    if mean not in MEANS:
        raise ValueError(f"unknown mean function '{mean}'; expected one of {', '.join(MEANS)}")
    if not (np.isfinite(noise) and noise >= 0):
        raise ValueError(f"the noise must be a finite number >= 0, not {noise}")
    if int(restarts) != restarts or restarts < 0:
        raise ValueError(f"restarts must be a whole number >= 0, not {restarts}")
    return X, Y, kernels


def fit_gp(X: np.ndarray, Y: np.ndarray, kernels: list[str], mean: str = "zero", noise: float = 1e-10,
           normalize: bool = True, restarts: int = 3, seed: int = 0) -> list[GpOutput]:
    """One GP per column of Y (kernels[i] for output i) on the residual of a least-squares mean function.

    Deterministic for a given seed: every output's optimizer restarts draw from random_state=seed."""
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.gaussian_process import GaussianProcessRegressor

    X, Y, kernels = _check_fit(X, Y, kernels, mean, noise, restarts)
    nodes = [parse_kernel(k) for k in kernels]
    Phi = _design(X, mean)
    outputs = []
    for i, (text, node) in enumerate(zip(kernels, nodes)):
        coef = np.linalg.lstsq(Phi, Y[:, i], rcond=None)[0] if Phi.shape[1] else np.zeros(0)
        gpr = GaussianProcessRegressor(kernel=to_sklearn(node, X.shape[1]), alpha=noise, normalize_y=normalize,
                                       n_restarts_optimizer=int(restarts), random_state=seed)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ConvergenceWarning)
                gpr.fit(X, Y[:, i] - Phi @ coef)
        except np.linalg.LinAlgError as e:
            raise ValueError(f"output {i}: the kernel matrix of '{text}' is not positive definite ({e}); raise the "
                             f"noise (now {noise:g}) or add a white kernel") from None
        outputs.append(from_sklearn(text, gpr, coef))
    return outputs


# ------------------------------------------------------------------------------------------ storage

def to_arrays(outputs: list[GpOutput]) -> dict[str, np.ndarray]:
    """A flat dict of plain arrays for np.savez ("o0.X", "o0.kernel" as a unicode array, ...); no objects."""
    out = {"n_outputs": np.array(len(outputs), dtype=np.int64)}
    for i, o in enumerate(outputs):
        out[f"o{i}.kernel"] = np.array(str(o.kernel), dtype=np.str_)
        for name in _FIELDS[1:]:
            out[f"o{i}.{name}"] = np.array(getattr(o, name), dtype=float)
    return out


def _get(arrays: Mapping, key: str, ndim: int, text: bool = False) -> np.ndarray:
    if key not in arrays:
        raise ValueError(f"the GP data has no '{key}'")
    a = np.asarray(arrays[key])
    kinds = "U" if text else "fiu"
    if a.dtype.kind not in kinds or a.ndim != ndim:
        what = "text" if text else "numbers"
        raise ValueError(f"'{key}' is a {a.ndim}-d {a.dtype} array; expected {ndim}-d {what}")
    if not text:
        a = a.astype(float)
        if not np.all(np.isfinite(a)):
            raise ValueError(f"'{key}' holds values that are not finite")
    return a


def _shape(key: str, a: np.ndarray, shape: tuple) -> None:
    if a.shape != shape:
        raise ValueError(f"'{key}' has shape {a.shape}; expected {shape}")


def _output(arrays: Mapping, i: int) -> GpOutput:
    p = f"o{i}."
    kernel = str(_get(arrays, p + "kernel", 0, text=True)[()])
    try:
        node = parse_kernel(kernel)
    except ParseError as e:
        raise ValueError(f"'{p}kernel' is not a kernel expression: {e.message} (at offset {e.offset})") from None
    X = _get(arrays, p + "X", 2)
    n, d = X.shape
    if n == 0 or d == 0:
        raise ValueError(f"'{p}X' has shape {X.shape}; expected at least one point and one input")
    o = GpOutput(kernel, _get(arrays, p + "values", 1), X, _get(arrays, p + "alpha", 1), _get(arrays, p + "L", 2),
                 float(_get(arrays, p + "y_mean", 0)), float(_get(arrays, p + "y_std", 0)),
                 _get(arrays, p + "mean_coef", 1), float(_get(arrays, p + "log_marginal_likelihood", 0)))
    _shape(p + "values", o.values, (value_count(node, d),))
    _shape(p + "alpha", o.alpha, (n,))
    _shape(p + "L", o.L, (n, n))
    if o.mean_coef.size not in (0, 1, d + 1):
        raise ValueError(f"'{p}mean_coef' has {o.mean_coef.size} entries; expected 0, 1 or {d + 1}")
    if np.any(np.triu(o.L, 1) != 0) or np.any(np.diag(o.L) <= 0):
        raise ValueError(f"'{p}L' is not a lower triangular factor with a positive diagonal")
    if np.any(o.values <= 0) or o.y_std <= 0:
        raise ValueError(f"'{p}values' and '{p}y_std' must be positive")
    return o


def from_arrays(arrays: Mapping[str, np.ndarray]) -> list[GpOutput]:
    """The outputs saved by to_arrays, every array checked first: a ValueError names what is missing or wrong."""
    count = _get(arrays, "n_outputs", 0)
    if count != int(count) or count < 1:
        raise ValueError(f"'n_outputs' is {count}; expected a whole number >= 1")
    outputs = [_output(arrays, i) for i in range(int(count))]
    _dimension(outputs)
    return outputs


def _dimension(outputs: list[GpOutput]) -> int:
    dims = {o.X.shape[1] for o in outputs}
    if len(dims) != 1:
        raise ValueError(f"the outputs of a GP component take inputs of one dimension, not {sorted(dims)}")
    return dims.pop()


# ------------------------------------------------------------------------------------------ prediction

def _mean_function(o: GpOutput, x):
    """m(x): 0, c or c + w.x; ``x`` a CasADi column or a numpy (m x d) array."""
    if o.mean_coef.size == 0:
        return 0.0
    if o.mean_coef.size == 1:
        return float(o.mean_coef[0])
    w = o.mean_coef[1:]
    return o.mean_coef[0] + (ca.dot(ca.DM(w), x) if isinstance(x, ca.SX) else x @ w)


def casadi_gp(outputs: list[GpOutput], x) -> tuple[ca.SX, ca.SX, ca.SX]:
    """(mean, std, latent_std) at the SX column ``x`` (d x 1), each an SX column with one entry per output.

    std is scikit-learn's predict(return_std=True) (white terms included: a measurement's spread); latent_std
    leaves the white terms out of k(x, x) (the spread of the function itself)."""
    d = _dimension(outputs)
    if x.shape != (d, 1):
        raise ValueError(f"the GP's input has shape {x.shape}; expected ({d}, 1)")
    means, stds, latents = [], [], []
    for o in outputs:
        node = parse_kernel(o.kernel)
        k = casadi_kernel(node, o.values, x, o.X, d)
        Linv = ca.sparsify(ca.DM(solve_triangular(o.L, np.eye(len(o.X)), lower=True)))  # lower triangular
        explained = ca.sumsqr(ca.mtimes(Linv, k))
        means.append(_mean_function(o, x) + o.y_std * ca.dot(ca.DM(o.alpha), k) + o.y_mean)
        for out, latent in ((stds, False), (latents, True)):
            prior = casadi_kernel_diag(node, o.values, x, d, latent=latent)
            out.append(o.y_std * ca.sqrt(ca.fmax(prior - explained, _FLOOR)))
    return ca.vertcat(*means), ca.vertcat(*stds), ca.vertcat(*latents)


def predict_numpy(outputs: list[GpOutput], Xq: np.ndarray, latent: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(mean, std) at the rows of Xq, each (m x outputs), with the formulas of casadi_gp in numpy (clipped at 0)."""
    d = _dimension(outputs)
    Xq = np.asarray(Xq, dtype=float)
    means, stds = [], []
    for o in outputs:
        node = parse_kernel(o.kernel)
        K = numpy_kernel(node, o.values, Xq, o.X, d)
        V = solve_triangular(o.L, K.T, lower=True, check_finite=False)
        var = numpy_kernel_diag(node, o.values, Xq, d, latent=latent) - np.einsum("ij,ij->j", V, V)
        means.append(_mean_function(o, Xq) + o.y_std * (K @ o.alpha) + o.y_mean)
        stds.append(o.y_std * np.sqrt(np.maximum(var, 0.0)))
    return np.column_stack(means), np.column_stack(stds)
