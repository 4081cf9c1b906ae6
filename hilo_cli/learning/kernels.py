"""Covariance functions of the Gaussian-process components: the scikit-learn counterpart of a kernel
expression (kernel_expr.py), to fit it, and its evaluation in numpy and CasADi (for the controller, without
scikit-learn). Fitted hyperparameters travel as one flat float64 vector ("values"): the leaves in the order
they are written, inside a leaf in the order of _KINDS (ARD: one entry per input)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import casadi as ca
import numpy as np
from scipy.spatial.distance import cdist

from hilo_cli.learning.kernel_expr import _KINDS, Combine, KernelNode, Leaf, kernel_names, parse_kernel

__all__ = ["Combine", "KernelNode", "Leaf", "kernel_names", "parse_kernel", "value_count", "to_sklearn",
           "fitted_values", "casadi_kernel", "casadi_kernel_diag", "numpy_kernel", "numpy_kernel_diag"]

_SQRT_EPS = 1e-30  # under sqrt(r^2): keeps the derivative finite where a query meets a training point

# ------------------------------------------------------------------------------------ hyperparameters

def _layout(node: KernelNode, n_inputs: int) -> list[tuple[Leaf, list[int]]]:
    """(leaf, the sizes of its hyperparameters) in the order the leaves are written."""
    out, stack = [], [node]
    while stack:
        n = stack.pop()
        if isinstance(n, Combine):
            stack += [n.right, n.left]
        else:
            ard = n.options.get("ard")
            out.append((n, [n_inputs if ard and key == "length_scale" else 1 for key in _KINDS[n.kind][1]]))
    return out


def value_count(node: KernelNode, n_inputs: int) -> int:
    """How many entries the values vector of ``node`` has for inputs of dimension ``n_inputs``."""
    return sum(sum(sizes) for _, sizes in _layout(node, n_inputs))


def _split(node: KernelNode, values, n_inputs: int) -> list[list]:
    """Each leaf's hyperparameters (floats; an ARD length scale an array), in the order of _layout."""
    values = np.asarray(values, dtype=float).ravel()
    if values.size != value_count(node, n_inputs):
        raise ValueError(f"the kernel takes {value_count(node, n_inputs)} hyperparameter values for "
                         f"{n_inputs} inputs, got {values.size}")
    out, i = [], 0
    for _, sizes in _layout(node, n_inputs):
        out.append([])
        for size in sizes:
            out[-1].append(values[i:i + size] if size > 1 else values[i])
            i += size
    return out


def to_sklearn(node: KernelNode, n_inputs: int):
    """The scikit-learn kernel of ``node`` with its initial values and fitting bounds."""
    from sklearn.gaussian_process import kernels as skk

    if isinstance(node, Combine):
        cls = skk.Sum if node.op == "+" else skk.Product
        return cls(to_sklearn(node.left, n_inputs), to_sklearn(node.right, n_inputs))
    name, params, _ = _KINDS[node.kind]
    kwargs = {"nu": node.options["nu"]} if node.kind == "matern" else {}
    for key, p in params.items():
        ard = key == "length_scale" and node.options.get("ard")
        kwargs[p.sklearn] = np.full(n_inputs, node.options[key]) if ard else node.options[key]
        kwargs[p.sklearn + "_bounds"] = (node.options[key + "_min"], node.options[key + "_max"])
    return getattr(skk, name)(**kwargs)


def fitted_values(node: KernelNode, fitted, n_inputs: int) -> np.ndarray:
    """The hyperparameters of scikit-learn's fitted kernel (``gpr.kernel_``) as the values vector of ``node``."""
    out: list[float] = []
    stack = [(node, fitted)]
    while stack:
        n, k = stack.pop()
        want = ("Sum" if n.op == "+" else "Product") if isinstance(n, Combine) else _KINDS[n.kind][0]
        if type(k).__name__ != want or (want == "Matern" and float(k.nu) != n.options["nu"]):
            raise ValueError(f"the fitted kernel has {k!r} where the expression has a {want}")
        if isinstance(n, Combine):
            stack += [(n.right, k.k2), (n.left, k.k1)]
            continue
        for p, size in zip(_KINDS[n.kind][1].values(), _layout(n, n_inputs)[0][1]):
            value = np.asarray(getattr(k, p.sklearn), dtype=float).ravel()
            if value.size != size:
                raise ValueError(f"the fitted {want} has {value.size} values of {p.sklearn}, expected {size}")
            out += value.tolist()
    values = np.array(out, dtype=float)
    if not np.all(np.isfinite(values) & (values > 0)):
        raise ValueError(f"the fitted kernel has hyperparameters that are not positive and finite: {values}")
    return values


# ------------------------------------------------------------------------------------------ evaluation

def _numpy_backend(A: np.ndarray, B: np.ndarray | None) -> SimpleNamespace:
    """K(A, B) as an (m x n) array like scikit-learn's kernel(A, B); B None: kernel(A), white on its diagonal."""
    other = A if B is None else B
    shape = (len(A), len(other))
    return SimpleNamespace(
        exp=np.exp, sin=np.sin, inner=lambda: A @ other.T, ones=lambda: np.ones(shape),
        dist=lambda scale, squared: cdist(A / scale, other / scale, "sqeuclidean" if squared else "euclidean"),
        white=lambda noise: noise * np.eye(len(A)) if B is None else np.zeros(shape))


def _casadi_backend(a, B: np.ndarray) -> SimpleNamespace:
    """k(a, B_i) as a CasADi column (n x 1) for a symbolic point a (n_inputs x 1)."""
    def dist(scale, squared: bool):
        scale = np.reshape(scale, (1, -1))
        diff = ca.repmat((a / ca.DM(scale.T)).T, len(B), 1) - ca.DM(B / scale)
        r2 = ca.sum2(diff * diff)
        return r2 if squared else ca.sqrt(r2 + _SQRT_EPS)

    return SimpleNamespace(
        exp=ca.exp, sin=ca.sin, dist=dist, inner=lambda: ca.mtimes(ca.DM(B), a), ones=lambda: ca.DM.ones(len(B), 1),
        white=lambda noise: ca.DM.zeros(len(B), 1))  # a query point is never one of the training points


def _leaf(leaf: Leaf, parts: list, be: SimpleNamespace):
    """One kernel between two sets of points, evaluated with the backend ``be``; ``parts`` its hyperparameters."""
    kind = leaf.kind
    if kind == "rbf":
        return be.exp(-0.5 * be.dist(parts[0], True))
    if kind == "matern":
        r, nu = be.dist(parts[0], False), leaf.options["nu"]
        if nu == 0.5:
            return be.exp(-r)
        s = r * (math.sqrt(3.0) if nu == 1.5 else math.sqrt(5.0))
        return (1.0 + s) * be.exp(-s) if nu == 1.5 else (1.0 + s + s ** 2 / 3.0) * be.exp(-s)
    if kind == "rational_quadratic":
        length, alpha = parts
        return (1.0 + be.dist(1.0, True) / (2.0 * alpha * length ** 2)) ** -alpha
    if kind == "periodic":
        period, length = parts
        return be.exp(-2.0 * (be.sin(math.pi / period * be.dist(1.0, False)) / length) ** 2)
    if kind == "linear":
        return be.inner() + parts[0] ** 2
    return parts[0] * be.ones() if kind == "constant" else be.white(parts[0])


def _diagonal_backend(norm2, latent: bool) -> SimpleNamespace:
    """k(x, x): every distance 0, x.x = ``norm2`` (numpy rows or a CasADi scalar); ``latent`` drops white terms."""
    return SimpleNamespace(exp=np.exp, sin=np.sin, dist=lambda scale, squared: 0.0, inner=lambda: norm2,
                           ones=lambda: 1.0, white=lambda noise: 0.0 if latent else noise)


def _evaluate(node: KernelNode, values, n_inputs: int, be: SimpleNamespace):
    parts = iter(_split(node, values, n_inputs))  # walk() meets the leaves in the same order

    def walk(n):
        if isinstance(n, Leaf):
            return _leaf(n, next(parts), be)
        left, right = walk(n.left), walk(n.right)
        return left + right if n.op == "+" else left * right

    return walk(node)


def _check(n_inputs: int, a=None, **arrays) -> None:
    if a is not None and a.shape != (n_inputs, 1):
        raise ValueError(f"the query point has shape {a.shape}; expected ({n_inputs}, 1)")
    for name, array in arrays.items():
        if array.ndim != 2 or array.shape[1] != n_inputs:
            raise ValueError(f"{name} has shape {array.shape}; expected (n, {n_inputs})")


def casadi_kernel(node: KernelNode, values, a, B: np.ndarray, n_inputs: int):
    """k(a, B_i) for each row of B, an SX column (n x 1); ``a`` is an SX column (n_inputs x 1)."""
    B = np.asarray(B, dtype=float)
    _check(n_inputs, a, B=B)
    return ca.SX(_evaluate(node, values, n_inputs, _casadi_backend(a, B)))


def casadi_kernel_diag(node: KernelNode, values, a, n_inputs: int, latent: bool = False):
    """k(a, a) as an SX scalar; ``latent`` leaves out every white term (the prior variance of the latent f)."""
    _check(n_inputs, a)
    return ca.SX(_evaluate(node, values, n_inputs, _diagonal_backend(ca.sumsqr(a), latent)))


def numpy_kernel(node: KernelNode, values, A: np.ndarray, B: np.ndarray | None, n_inputs: int) -> np.ndarray:
    """K(A, B) as an (m x n) array like scikit-learn's ``kernel(A, B)``; B None gives ``kernel(A)``."""
    A, B = np.asarray(A, dtype=float), None if B is None else np.asarray(B, dtype=float)
    _check(n_inputs, A=A, **({} if B is None else {"B": B}))
    return np.asarray(_evaluate(node, values, n_inputs, _numpy_backend(A, B)), dtype=float)


def numpy_kernel_diag(node: KernelNode, values, A: np.ndarray, n_inputs: int, latent: bool = False) -> np.ndarray:
    """k(a, a) for each row of A, like scikit-learn's ``kernel.diag(A)``; ``latent`` leaves out white terms."""
    A = np.asarray(A, dtype=float)
    _check(n_inputs, A=A)
    out = _evaluate(node, values, n_inputs, _diagonal_backend(np.einsum("ij,ij->i", A, A), latent))
    return np.broadcast_to(np.asarray(out, dtype=float), (len(A),)).copy()
