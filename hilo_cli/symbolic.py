"""From equation ASTs to CasADi expressions, with name resolution and 'did you mean' errors."""

from __future__ import annotations

from typing import Callable, Mapping

import casadi as ca

from hilo_cli.equations import (CONSTANTS, FUNCTIONS, Binary, Call, Compare, Name, Node, Num, ParseError,
                                Unary)
from hilo_cli.errors import suggest

_UNARY: dict[str, Callable] = {
    "sin": ca.sin, "cos": ca.cos, "tan": ca.tan,
    "asin": ca.asin, "arcsin": ca.asin, "acos": ca.acos, "arccos": ca.acos,
    "atan": ca.atan, "arctan": ca.atan,
    "sinh": ca.sinh, "cosh": ca.cosh, "tanh": ca.tanh,
    "exp": ca.exp, "log": ca.log, "ln": ca.log, "log10": ca.log10, "sqrt": ca.sqrt, "abs": ca.fabs,
    "sign": ca.sign,
}


def check_names(node: Node, known: Mapping | set, what: str = "name") -> None:
    """Raise ParseError for the first name in ``node`` that is neither known nor a constant."""
    _walk_check(node, known, what)


def _walk_check(node: Node, known, what: str) -> None:
    if isinstance(node, Name):
        if node.name not in known and node.name not in CONSTANTS:
            if node.name in FUNCTIONS:
                raise ParseError(f"'{node.name}' is a function; call it with arguments", node.offset)
            hint = suggest(node.name, list(known) + list(CONSTANTS))
            raise ParseError(f"unknown {what} '{node.name}'", node.offset,
                             hint=hint or "declare it under states, inputs, parameters or as an equation")
    elif isinstance(node, Call):
        if node.func in known and node.func not in FUNCTIONS:
            _check_time_call(node)
            return
        if node.func not in FUNCTIONS:
            hint = suggest(node.func, list(FUNCTIONS))
            raise ParseError(f"unknown function '{node.func}'", node.offset,
                             hint=hint or "see the equation language in docs/spec-reference.md")
        lo, hi = FUNCTIONS[node.func]
        n = len(node.args)
        if n < lo or (hi is not None and n > hi):
            want = str(lo) if lo == hi else (f"{lo} to {hi}" if hi else f"at least {lo}")
            raise ParseError(f"'{node.func}' takes {want} argument{'s' if want != '1' else ''}, got {n}",
                             node.offset)
        for a in node.args:
            _walk_check(a, known, what)
    elif isinstance(node, Unary):
        _walk_check(node.operand, known, what)
    elif isinstance(node, Binary):
        _walk_check(node.left, known, what)
        _walk_check(node.right, known, what)
    elif isinstance(node, Compare):
        for a in node.operands:
            _walk_check(a, known, what)


def _check_time_call(node: Call) -> None:
    """HILO-MPC writes v(t) and a(k) for the current value of a variable; nothing else is a variable call."""
    if len(node.args) == 1 and isinstance(node.args[0], Name) and node.args[0].name in ("t", "k"):
        return
    raise ParseError(f"'{node.func}' is a variable; only '{node.func}(t)' or '{node.func}(k)' may follow it",
                     node.offset, hint="delayed or shifted values are not part of the language")


def to_casadi(node: Node, env: Mapping):
    """Build the CasADi expression of ``node``; ``env`` maps every name to an SX/MX/float. Names are
    assumed checked (check_names) already."""
    if isinstance(node, Num):
        return ca.SX(node.value)  # never Python floats: 1/0 and (-8)^0.5 must give inf/nan, not exceptions
    if isinstance(node, Name):
        if node.name in env:
            return env[node.name]
        return ca.SX(CONSTANTS[node.name])
    if isinstance(node, Call):
        if node.func in env and node.func not in FUNCTIONS:
            return env[node.func]
        args = [to_casadi(a, env) for a in node.args]
        f = node.func
        if f in _UNARY:
            return _UNARY[f](args[0])
        if f in ("atan2", "arctan2"):
            return ca.atan2(args[0], args[1])
        if f == "min":
            out = args[0]
            for a in args[1:]:
                out = ca.fmin(out, a)
            return out
        if f == "max":
            out = args[0]
            for a in args[1:]:
                out = ca.fmax(out, a)
            return out
        if f == "if_else":
            return ca.if_else(args[0], args[1], args[2])
        raise ParseError(f"unknown function '{f}'", node.offset)
    if isinstance(node, Unary):
        v = to_casadi(node.operand, env)
        return -v if node.op == "-" else v
    if isinstance(node, Binary):
        a = to_casadi(node.left, env)
        b = to_casadi(node.right, env)
        if node.op == "+":
            return a + b
        if node.op == "-":
            return a - b
        if node.op == "*":
            return a * b
        if node.op == "/":
            return a / b
        return a ** b
    if isinstance(node, Compare):
        vals = [to_casadi(a, env) for a in node.operands]
        out = None
        for op, a, b in zip(node.ops, vals, vals[1:]):
            c = _compare(op, a, b)
            out = c if out is None else ca.logic_and(out, c)
        return out
    raise ParseError("unsupported expression", node.offset)


def _compare(op: str, a, b):
    if op == "<=":
        return a <= b
    if op == ">=":
        return a >= b
    if op == "<":
        return a < b
    if op == ">":
        return a > b
    return a == b
