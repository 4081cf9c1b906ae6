"""From equation ASTs to CasADi expressions, with name resolution and 'did you mean' errors; callable names
come from a FunctionTable (the built-in one unless a problem extends it)."""

from __future__ import annotations

from typing import Mapping

import casadi as ca

from hilo_cli.errors import ParseError, suggest
from hilo_cli.lang.functions import BUILTINS, CONSTANTS, FunctionTable
from hilo_cli.lang.nodes import Binary, Call, Compare, Index, Name, Node, Num, Unary


def check_names(node: Node, known: Mapping | set, what: str = "name", functions: FunctionTable = BUILTINS) -> None:
    """Raise ParseError for the first name in ``node`` that is neither known, nor a constant, nor called as a
    function of ``functions`` with an arity it accepts."""
    _walk_check(node, known, what, functions)


def _walk_check(node: Node, known, what: str, functions: FunctionTable) -> None:
    if isinstance(node, Name):
        if node.name not in known and node.name not in CONSTANTS:
            if node.name in functions:
                raise ParseError(f"'{node.name}' is a function; call it with arguments", node.offset)
            hint = suggest(node.name, list(known) + list(CONSTANTS))
            raise ParseError(f"unknown {what} '{node.name}'", node.offset,
                             hint=hint or "declare it under states, inputs, parameters or as an equation")
    elif isinstance(node, Index):
        if node.call.func in known and node.call.func not in functions:
            raise ParseError(f"'{node.call.func}' is a variable; it has no outputs to index", node.offset)
        _check_call(node.call, known, what, functions, node.index, node.offset)
    elif isinstance(node, Call):
        if node.func in known and node.func not in functions:
            _check_time_call(node)
            return
        _check_call(node, known, what, functions)
    elif isinstance(node, Unary):
        _walk_check(node.operand, known, what, functions)
    elif isinstance(node, Binary):
        _walk_check(node.left, known, what, functions)
        _walk_check(node.right, known, what, functions)
    elif isinstance(node, Compare):
        for a in node.operands:
            _walk_check(a, known, what, functions)


def _check_call(node: Call, known, what: str, functions: FunctionTable, index: int | None = None,
                index_offset: int = 0) -> None:
    if node.func not in functions:
        hint = suggest(node.func, list(functions))
        raise ParseError(f"unknown function '{node.func}'", node.offset,
                         hint=hint or "see the equation language in docs/spec-reference.md")
    fn = functions[node.func]
    if not fn.accepts(len(node.args)):
        raise ParseError(f"'{node.func}' takes {fn.arity_text()}, got {len(node.args)}", node.offset)
    n = len(fn.outputs)
    if index is None and n > 1:
        raise ParseError(f"'{node.func}' has {n} outputs ({', '.join(fn.outputs)}); pick one with "
                         f"{node.func}(...)[i], i from 0 to {n - 1}", node.offset)
    if index is not None and index >= max(n, 1):
        raise ParseError(f"'{node.func}' has {max(n, 1)} output{'s' if n > 1 else ''}"
                         + (f" ({', '.join(fn.outputs)})" if n > 1 else "") + f"; there is no output {index}",
                         index_offset, hint=f"an index from 0 to {max(n, 1) - 1}")
    for a in node.args:
        _walk_check(a, known, what, functions)


def _check_time_call(node: Call) -> None:
    """HILO-MPC writes v(t) and a(k) for the current value of a variable; nothing else is a variable call."""
    if len(node.args) == 1 and isinstance(node.args[0], Name) and node.args[0].name in ("t", "k"):
        return
    raise ParseError(f"'{node.func}' is a variable; only '{node.func}(t)' or '{node.func}(k)' may follow it",
                     node.offset, hint="delayed or shifted values are not part of the language")


def to_casadi(node: Node, env: Mapping, functions: FunctionTable = BUILTINS):
    """Build the CasADi expression of ``node``; ``env`` maps every name to an SX/MX/float. Names are
    assumed checked (check_names) already."""
    if isinstance(node, Num):
        return ca.SX(node.value)  # never Python floats: 1/0 and (-8)^0.5 must give inf/nan, not exceptions
    if isinstance(node, Name):
        if node.name in env:
            return env[node.name]
        return ca.SX(CONSTANTS[node.name])
    if isinstance(node, Index):
        return to_casadi(node.call, env, functions)[node.index]
    if isinstance(node, Call):
        if node.func in env and node.func not in functions:
            return env[node.func]
        if node.func not in functions:
            raise ParseError(f"unknown function '{node.func}'", node.offset)
        return functions[node.func].build(*(to_casadi(a, env, functions) for a in node.args))
    if isinstance(node, Unary):
        v = to_casadi(node.operand, env, functions)
        return -v if node.op == "-" else v
    if isinstance(node, Binary):
        a = to_casadi(node.left, env, functions)
        b = to_casadi(node.right, env, functions)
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
        vals = [to_casadi(a, env, functions) for a in node.operands]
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
