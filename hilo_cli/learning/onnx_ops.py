"""The ONNX operators hilo rebuilds, each as CasADi expressions of the tensors of learning/onnx_tensors.py: those
of feed-forward networks (products, elementwise arithmetic, activations, concatenation and reshaping of
constants). A handler takes the node's inputs (None for an optional one left out), its attributes and the
opset, and gives its outputs; ONNX's semantics, in float64."""

from __future__ import annotations

import math
from typing import Callable

import casadi as ca
import numpy as np

from hilo_cli.learning.onnx_tensors import (
    Budget,
    OnnxError,
    Tensor,
    array_of,
    concat,
    elementwise,
    flatten,
    ints,
    matmul,
    reshape,
    squeeze,
    transpose,
    unsqueeze,
)

SQRT2 = math.sqrt(2.0)
SELU_ALPHA, SELU_GAMMA = 1.6732632423543772848170429916717, 1.0507009873554804934193349852946


def _softplus(x):
    """ln(exp(x) + 1), without overflow for large x."""
    return ca.fmax(x, 0) + ca.log1p(ca.exp(-ca.fabs(x)))


UNARY: dict[str, Callable] = {
    "Relu": lambda x: ca.fmax(x, 0),
    "Tanh": ca.tanh,
    "Sigmoid": lambda x: 1 / (1 + ca.exp(-x)),
    "Softplus": _softplus,
    "Softsign": lambda x: x / (1 + ca.fabs(x)),
    "Erf": ca.erf,
    "Neg": lambda x: -x,
    "Abs": ca.fabs,
    "Exp": ca.exp,
    "Log": ca.log,
    "Sqrt": ca.sqrt,
    "Reciprocal": lambda x: 1 / x,
    "Sin": ca.sin,
    "Cos": ca.cos,
}

BINARY: dict[str, Callable] = {
    "Add": lambda a, b: a + b,
    "Sub": lambda a, b: a - b,
    "Mul": lambda a, b: a * b,
    "Div": lambda a, b: a / b,
    "Pow": lambda a, b: a ** b,
    "Greater": lambda a, b: a > b,
    "Less": lambda a, b: a < b,
    "GreaterOrEqual": lambda a, b: a >= b,
    "LessOrEqual": lambda a, b: a <= b,
    "Equal": lambda a, b: a == b,
}


def real(at: dict, key: str, default: float) -> float:
    """A float attribute: ONNX stores it as float32, hilo reads the shortest decimal that rounds to it (0.2, not
    0.200000003): the number the exporter was given, as torch's LeakyReLU(0.2) computes with it. An attribute
    left out is ``default``, the number ONNX's definition means (SELU's constants in float64, as torch has them,
    not the float32 roundings its schema lists)."""
    if key not in at:
        return default
    return float(str(np.float32(at[key])))


def _leaky(alpha: float) -> Callable:
    return lambda x: ca.if_else(x >= 0, x, alpha * x)


def _elu(alpha: float, gamma: float = 1.0) -> Callable:
    if gamma == 1.0:
        return lambda x: ca.if_else(x >= 0, x, alpha * ca.expm1(x))
    return lambda x: gamma * ca.if_else(x > 0, x, alpha * ca.expm1(x))


def _gelu(approximate: str) -> Callable:
    if approximate == "tanh":
        c = math.sqrt(2.0 / math.pi)
        return lambda x: 0.5 * x * (1 + ca.tanh(c * (x + 0.044715 * x ** 3)))
    if approximate != "none":
        raise OnnxError(f"approximate '{approximate}' is neither none nor tanh")
    return lambda x: 0.5 * x * (1 + ca.erf(x / SQRT2))


def _with_attributes(op: str, at: dict) -> Callable:
    if op == "LeakyRelu":
        return _leaky(real(at, "alpha", 0.01))
    if op == "Elu":
        return _elu(real(at, "alpha", 1.0))
    if op == "Selu":
        return _elu(real(at, "alpha", SELU_ALPHA), real(at, "gamma", SELU_GAMMA))
    if op == "HardSigmoid":
        a, b = real(at, "alpha", 0.2), real(at, "beta", 0.5)
        return lambda x: ca.fmax(0, ca.fmin(1, a * x + b))
    if op == "Gelu":
        v = at.get("approximate", "none")
        return _gelu(v.decode() if isinstance(v, bytes) else str(v))
    raise KeyError(op)


ATTRIBUTED = ("LeakyRelu", "Elu", "Selu", "HardSigmoid", "Gelu")


def _gemm(b: Budget, ins, at, opset) -> list[Tensor]:
    A, B = ins[0], ins[1]
    if len(A.shape) != 2 or len(B.shape) != 2:
        raise OnnxError(f"Gemm takes matrices, got {list(A.shape)} and {list(B.shape)}")
    if at.get("transA", 0):
        A = transpose(A, [1, 0])
    if at.get("transB", 0):
        B = transpose(B, [1, 0])
    Y = matmul(b, A, B)
    alpha, beta = real(at, "alpha", 1.0), real(at, "beta", 1.0)
    if alpha != 1.0:
        Y = elementwise(b, lambda y: alpha * y, Y)
    C = ins[2] if len(ins) > 2 else None
    if C is not None:
        if len(C.shape) > 2 or tuple(np.broadcast_shapes(C.shape, Y.shape)) != Y.shape:
            raise OnnxError(f"C of shape {list(C.shape)} does not broadcast to {list(Y.shape)}")
        Y = elementwise(b, (lambda y, c: y + c) if beta == 1.0 else (lambda y, c: y + beta * c), Y, C)
    return [Y]


def _where(b: Budget, ins, at, opset) -> list[Tensor]:
    return [elementwise(b, lambda c, x, y: ca.if_else(ca.SX(c), ca.SX(x), ca.SX(y)), *ins)]


def _clip(b: Budget, ins, at, opset) -> list[Tensor]:
    if opset < 11:
        bounds = [Tensor((), np.array(real(at, "min", -np.inf))), Tensor((), np.array(real(at, "max", np.inf)))]
    else:
        bounds = [ins[1] if len(ins) > 1 else None, ins[2] if len(ins) > 2 else None]
    x = ins[0]
    if bounds[0] is not None:
        x = elementwise(b, ca.fmax, x, bounds[0])
    if bounds[1] is not None:
        x = elementwise(b, ca.fmin, x, bounds[1])
    return [x]


def _constant(b: Budget, ins, at, opset) -> list[Tensor]:
    if "value" in at:
        a = array_of(at["value"], "its value")
    elif "value_float" in at:
        a = np.array(real(at, "value_float", 0.0))
    elif "value_floats" in at:
        a = np.array([float(str(np.float32(v))) for v in at["value_floats"]])
    elif "value_int" in at or "value_ints" in at:
        a = np.array(at["value_int"] if "value_int" in at else list(at["value_ints"]), dtype=np.int64)
    else:
        raise OnnxError(f"a Constant with {', '.join(at) or 'no value'}: hilo reads value, value_float(s) and "
                        "value_int(s)")
    return [Tensor(b.shape(tuple(a.shape)), a)]


def _axes(ins, at, opset, first_input_opset: int) -> list[int] | None:
    if opset >= first_input_opset:
        return ints(ins[1], "the axes") if len(ins) > 1 and ins[1] is not None else None
    return list(at["axes"]) if "axes" in at else None


def _concat(b, ins, at, opset):
    if "axis" not in at and opset >= 4:
        raise OnnxError("Concat needs its axis")
    return [concat(b, list(ins), int(at.get("axis", 0)))]


def _extremum(fn: Callable) -> Callable:
    def run(b, ins, at, opset):
        out = ins[0]
        for t in ins[1:]:
            out = elementwise(b, fn, out, t)
        return [out]
    return run


def _unsqueeze(b, ins, at, opset):
    axes = _axes(ins, at, opset, 13)
    if axes is None:
        raise OnnxError("Unsqueeze needs its axes")
    return [unsqueeze(ins[0], axes)]


SHAPING: dict[str, Callable] = {
    "Identity": lambda b, ins, at, opset: [ins[0]],
    "Gemm": _gemm,
    "MatMul": lambda b, ins, at, opset: [matmul(b, ins[0], ins[1])],
    "Where": _where,
    "Max": _extremum(ca.fmax),
    "Min": _extremum(ca.fmin),
    "Clip": _clip,
    "Constant": _constant,
    "Concat": _concat,
    "Flatten": lambda b, ins, at, opset: [flatten(ins[0], int(at.get("axis", 1)))],
    "Reshape": lambda b, ins, at, opset: [reshape(ins[0], ints(ins[1], "the shape of a Reshape") if opset >= 5
                                                  else list(at.get("shape", [])), bool(at.get("allowzero", 0)))],
    "Transpose": lambda b, ins, at, opset: [transpose(ins[0], list(at.get("perm", range(len(ins[0].shape))[::-1])))],
    "Squeeze": lambda b, ins, at, opset: [squeeze(ins[0], _axes(ins, at, opset, 13))],
    "Unsqueeze": _unsqueeze,
}

SUPPORTED = tuple(sorted([*UNARY, *BINARY, *ATTRIBUTED, *SHAPING]))


def apply(op: str, b: Budget, ins: list[Tensor | None], at: dict, opset: int) -> list[Tensor]:
    """The outputs of the node ``op`` (one of SUPPORTED) on ``ins``."""
    required = {**{k: 1 for k in UNARY}, **{k: 2 for k in BINARY}, **{k: 1 for k in ATTRIBUTED}, "Identity": 1,
                "Gemm": 2, "MatMul": 2, "Where": 3, "Clip": 1, "Constant": 0, "Concat": 1, "Max": 1, "Min": 1,
                "Flatten": 1, "Reshape": 1 if opset < 5 else 2, "Transpose": 1, "Squeeze": 1, "Unsqueeze": 1}[op]
    variadic = op in ("Concat", "Max", "Min")
    if len(ins) < required or any(t is None for t in ins[:required]) or (variadic and None in ins):
        raise OnnxError(f"it needs {required} input{'s' if required != 1 else ''}, got {len(ins)}")
    if op in UNARY:
        return [elementwise(b, UNARY[op], ins[0])]
    if op in BINARY:
        return [elementwise(b, BINARY[op], ins[0], ins[1])]
    if op in ATTRIBUTED:
        return [elementwise(b, _with_attributes(op, at), ins[0])]
    return SHAPING[op](b, ins, at, opset)
