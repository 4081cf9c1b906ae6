"""Tensors of an ONNX graph as hilo rebuilds it: a constant is a NumPy array, a value that depends on the inputs
an SX column of its elements in row-major order, both with the tensor's shape. Broadcasting, products,
concatenation and reshaping work on those columns through index arrays (computed by NumPy), so every operation
on a symbolic tensor is a handful of CasADi calls however large it is."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import casadi as ca
import numpy as np

MAX_ELEMENTS = 1_000_000  # of one tensor of the graph
MAX_WORK = 5_000_000  # SX operations of the rebuilt graph (a product of m x k by k x n counts m k n)


class OnnxError(ValueError):
    """A graph hilo does not rebuild: ``message`` says where and why, ``hint`` what to do."""

    def __init__(self, message: str, hint: str | None = None):
        super().__init__(message)
        self.message, self.hint = message, hint


@dataclass
class Tensor:
    shape: tuple[int, ...]
    value: object  # np.ndarray of that shape (a constant), or an SX column of the elements in row-major order

    @property
    def constant(self) -> bool:
        return isinstance(self.value, np.ndarray)

    @property
    def size(self) -> int:
        return math.prod(self.shape)

    def column(self):
        """The elements as a column: DM for a constant (its numbers as float64), else the SX column."""
        if self.constant:
            return ca.DM(np.asarray(self.value, dtype=float).reshape(-1, 1))
        return self.value

    def take(self, index: np.ndarray):
        """The elements at the row-major positions ``index``: an array of index's shape for a constant, else an SX
        column of them in index's row-major order."""
        if self.constant:
            return self.value.reshape(-1)[index]
        flat = index.reshape(-1)
        if flat.size == self.size and np.array_equal(flat, np.arange(self.size)):
            return self.value
        return self.value[flat.tolist()]

    def positions(self) -> np.ndarray:
        return np.arange(self.size).reshape(self.shape)

    def reshaped(self, shape: tuple[int, ...]) -> "Tensor":
        shape = tuple(int(d) for d in shape)
        if math.prod(shape) != self.size:
            raise OnnxError(f"cannot reshape {list(self.shape)} to {list(shape)}")
        return Tensor(shape, self.value.reshape(shape) if self.constant else self.value)


@dataclass
class Budget:
    """What the rebuilt graph may cost: every tensor at most MAX_ELEMENTS, all symbolic operations together at
    most MAX_WORK (a crafted graph could otherwise ask for gigabytes of expression)."""

    work: int = 0

    def shape(self, shape: tuple[int, ...]) -> tuple[int, ...]:
        if any(d < 0 for d in shape) or math.prod(shape) > MAX_ELEMENTS:
            raise OnnxError(f"it gives a tensor of shape {list(shape)}; at most {MAX_ELEMENTS:,} elements")
        return shape

    def spend(self, n: int) -> None:
        self.work += n
        if self.work > MAX_WORK:
            raise OnnxError(f"the graph needs more than {MAX_WORK:,} operations to rebuild")


def broadcast(*shapes: tuple[int, ...]) -> tuple[int, ...]:
    try:
        return tuple(int(d) for d in np.broadcast_shapes(*shapes))
    except ValueError:
        raise OnnxError(f"the shapes {', '.join(str(list(s)) for s in shapes)} do not broadcast") from None


def elementwise(budget: Budget, fn: Callable, *ts: Tensor) -> Tensor:
    """``fn`` of CasADi columns, elementwise, on the tensors broadcast to one shape (NumPy's rules, as ONNX's)."""
    shape = budget.shape(broadcast(*(t.shape for t in ts)))
    n = math.prod(shape)
    args = []
    for t in ts:
        if t.constant:
            args.append(ca.DM(np.broadcast_to(np.asarray(t.value, dtype=float), shape).reshape(-1, 1)))
        else:
            args.append(t.take(np.broadcast_to(t.positions(), shape)))
    if all(t.constant for t in ts):
        out = fn(*args)
        return Tensor(shape, np.array(ca.evalf(out) if isinstance(out, ca.SX) else out, dtype=float).reshape(shape))
    budget.spend(n)
    out = fn(*args)
    return Tensor(shape, out if isinstance(out, ca.SX) else ca.SX(out))


def transpose(t: Tensor, perm: list[int]) -> Tensor:
    if sorted(perm) != list(range(len(t.shape))):
        raise OnnxError(f"perm {perm} is no permutation of the {len(t.shape)} axes")
    index = t.positions().transpose(perm)
    return Tensor(index.shape, t.take(index))


def _matrix(t: Tensor, index: np.ndarray):
    """The r x c matrix of ``t``'s elements at ``index`` (an r x c array of positions), as DM or SX."""
    r, c = index.shape
    if t.constant:
        return ca.DM(np.asarray(t.take(index), dtype=float))
    return ca.reshape(t.take(index), c, r).T


def matmul(budget: Budget, a: Tensor, b: Tensor) -> Tensor:
    """NumPy's matmul (as ONNX's MatMul): 1-d operands get an axis for the product and lose it after; leading
    axes broadcast."""
    if not a.shape or not b.shape:
        raise OnnxError("MatMul of a scalar")
    sa = a.shape if len(a.shape) > 1 else (1,) + a.shape
    sb = b.shape if len(b.shape) > 1 else b.shape + (1,)
    if sa[-1] != sb[-2]:
        raise OnnxError(f"the product of {list(a.shape)} and {list(b.shape)} does not fit")
    batch = broadcast(sa[:-2], sb[:-2])
    m, k, n = sa[-2], sa[-1], sb[-1]
    shape = batch + ((m,) if len(a.shape) > 1 else ()) + ((n,) if len(b.shape) > 1 else ())
    budget.shape(batch + (m, n))
    if a.constant and b.constant:
        return Tensor(shape, np.matmul(np.asarray(a.value, float), np.asarray(b.value, float)).reshape(shape))
    budget.spend(math.prod(batch) * m * k * n)
    ia = np.broadcast_to(np.arange(a.size).reshape(sa), batch + (m, k))
    ib = np.broadcast_to(np.arange(b.size).reshape(sb), batch + (k, n))
    pieces = [ca.reshape(ca.mtimes(_matrix(a, ia[i]), _matrix(b, ib[i])).T, m * n, 1) for i in np.ndindex(*batch)]
    out = ca.vertcat(*pieces)
    return Tensor(shape, out if isinstance(out, ca.SX) else ca.SX(out))


def concat(budget: Budget, ts: list[Tensor], axis: int) -> Tensor:
    rank = len(ts[0].shape)
    if rank == 0 or any(len(t.shape) != rank for t in ts) or not -rank <= axis < rank:
        raise OnnxError(f"cannot concatenate shapes {', '.join(str(list(t.shape)) for t in ts)} along axis {axis}")
    axis %= rank
    if any(t.shape[:axis] + t.shape[axis + 1:] != ts[0].shape[:axis] + ts[0].shape[axis + 1:] for t in ts):
        raise OnnxError(f"cannot concatenate shapes {', '.join(str(list(t.shape)) for t in ts)} along axis {axis}")
    if all(t.constant for t in ts):
        out = np.concatenate([np.asarray(t.value) for t in ts], axis)
        return Tensor(budget.shape(tuple(out.shape)), out)
    offsets = np.cumsum([0] + [t.size for t in ts])
    index = np.concatenate([t.positions() + o for t, o in zip(ts, offsets)], axis)
    whole = Tensor((int(offsets[-1]),), ca.vertcat(*[ca.SX(t.column()) for t in ts]))
    budget.spend(index.size)
    return Tensor(budget.shape(tuple(index.shape)), whole.take(index))


FLOAT_TYPES = {1: "FLOAT", 10: "FLOAT16", 11: "DOUBLE", 16: "BFLOAT16"}
INT_TYPES = {2: "UINT8", 3: "INT8", 4: "UINT16", 5: "INT16", 6: "INT32", 7: "INT64", 9: "BOOL", 12: "UINT32",
             13: "UINT64"}


def array_of(tensor, what: str) -> np.ndarray:
    """The numbers of a TensorProto (an initializer, a Constant's value) from its own bytes: never a file it
    names (external data is refused), never a type other than numbers; floats as float64, all finite."""
    from onnx import TensorProto, numpy_helper

    if tensor.data_location == TensorProto.EXTERNAL or len(tensor.external_data):
        raise OnnxError(f"{what} keeps its numbers in an external file; hilo reads one self-contained .onnx file",
                        hint="save the model with its weights inside (onnx.save_model(model, path, "
                             "save_as_external_data=False)), within the size limit")
    if tensor.data_type not in FLOAT_TYPES and tensor.data_type not in INT_TYPES:
        raise OnnxError(f"{what} is of the element type {tensor.data_type}, not numbers hilo reads")
    if any(d < 0 for d in tensor.dims) or math.prod(tensor.dims) > MAX_ELEMENTS:
        raise OnnxError(f"{what} has the shape {list(tensor.dims)}; at most {MAX_ELEMENTS:,} elements")
    try:
        a = np.asarray(numpy_helper.to_array(tensor))
    except (ValueError, TypeError) as e:
        why = str(e).splitlines()[0][:120] if str(e) else type(e).__name__
        raise OnnxError(f"{what} cannot be read ({why})") from None
    if tensor.data_type in FLOAT_TYPES:
        a = a.astype(float)
        if not np.all(np.isfinite(a)):
            raise OnnxError(f"{what} holds numbers that are not finite")
    return a


def ints(t: Tensor | None, what: str) -> list[int]:
    """The integers of a constant tensor (a shape, axes)."""
    if t is None or not t.constant:
        raise OnnxError(f"{what} must be a constant (an initializer or a Constant node)")
    v = np.asarray(t.value).reshape(-1)
    if v.size > 64 or not np.all(np.isfinite(v.astype(float))) or np.any(v != np.round(v)):
        raise OnnxError(f"{what} is no list of integers")
    return [int(x) for x in v]


def reshape(t: Tensor, spec: list[int], allowzero: bool) -> Tensor:
    """ONNX's Reshape: a 0 keeps the input's dimension there (unless allowzero), one -1 is inferred."""
    dims = [t.shape[i] if d == 0 and not allowzero and i < len(t.shape) else d for i, d in enumerate(spec)]
    if dims.count(-1) > 1 or any(d < -1 for d in dims):
        raise OnnxError(f"the shape {spec} is no shape")
    if -1 in dims:
        rest = math.prod(d for d in dims if d != -1)
        if rest == 0 or t.size % rest:
            raise OnnxError(f"cannot reshape {list(t.shape)} to {spec}")
        dims[dims.index(-1)] = t.size // rest
    return t.reshaped(tuple(dims))


def flatten(t: Tensor, axis: int) -> Tensor:
    rank = len(t.shape)
    if not -rank <= axis <= rank:
        raise OnnxError(f"axis {axis} of a tensor with {rank} axes")
    if axis < 0:
        axis += rank
    return t.reshaped((math.prod(t.shape[:axis]), math.prod(t.shape[axis:])))


def squeeze(t: Tensor, axes: list[int] | None) -> Tensor:
    rank = len(t.shape)
    if axes is None:
        return t.reshaped(tuple(d for d in t.shape if d != 1))
    norm = {a + rank if a < 0 else a for a in axes}
    if any(not 0 <= a < rank or t.shape[a] != 1 for a in norm):
        raise OnnxError(f"cannot squeeze axes {axes} of {list(t.shape)}")
    return t.reshaped(tuple(d for i, d in enumerate(t.shape) if i not in norm))


def unsqueeze(t: Tensor, axes: list[int]) -> Tensor:
    rank = len(t.shape) + len(axes)
    norm = {a + rank if a < 0 else a for a in axes}
    if len(norm) != len(axes) or any(not 0 <= a < rank for a in norm):
        raise OnnxError(f"cannot unsqueeze {list(t.shape)} at axes {axes}")
    rest = iter(t.shape)
    return t.reshaped(tuple(1 if i in norm else next(rest) for i in range(rank)))
