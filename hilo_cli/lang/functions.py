"""The one table of names that may be called in equation strings: arity and CasADi translation of each.

Name checks (translate.check_names), the translation (translate.to_casadi), reserved names and the spec
reference all read this table. ``FunctionTable.extended`` adds callables for one problem (the learned
components will register their networks here) without changing the built-in table.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any, Callable, Iterable

import casadi as ca

CONSTANTS = {"pi": 3.141592653589793, "e": 2.718281828459045}
TIME = "t"


@dataclass(frozen=True)
class Function:
    """A callable name: ``min_args`` to ``max_args`` arguments (None: any number from ``min_args``), and
    ``build``, which makes the CasADi expression from the argument expressions. A function with several
    ``outputs`` (their names) returns a column, and each use picks one: ``name(...)[i]``."""

    name: str
    min_args: int
    max_args: int | None
    build: Callable[..., Any]
    outputs: tuple[str, ...] = ()

    def accepts(self, n: int) -> bool:
        return n >= self.min_args and (self.max_args is None or n <= self.max_args)

    def arity_text(self) -> str:
        lo, hi = self.min_args, self.max_args
        want = str(lo) if lo == hi else (f"{lo} to {hi}" if hi is not None else f"at least {lo}")
        return f"{want} argument{'s' if want != '1' else ''}"


class FunctionTable:
    """Callable names by name, in the order they were given."""

    def __init__(self, functions: Iterable[Function]):
        self._by_name: dict[str, Function] = {}
        for f in functions:
            if f.name in self._by_name or f.name in CONSTANTS or f.name == TIME:
                raise ValueError(f"the name '{f.name}' is taken")
            self._by_name[f.name] = f

    def __contains__(self, name: object) -> bool:
        return name in self._by_name

    def __getitem__(self, name: str) -> Function:
        return self._by_name[name]

    def __iter__(self):
        return iter(self._by_name)

    def extended(self, functions: Iterable[Function]) -> "FunctionTable":
        """This table with more callables (a name may not be taken twice)."""
        return FunctionTable([*self._by_name.values(), *functions])

    def reserved(self) -> set[str]:
        """Names a model may not declare: every callable, the constants and time."""
        return set(self._by_name) | set(CONSTANTS) | {TIME}


def _fold(op):
    return lambda *args: functools.reduce(op, args)


def _unary(name: str, fn) -> Function:
    return Function(name, 1, 1, fn)


BUILTINS = FunctionTable([
    _unary("sin", ca.sin), _unary("cos", ca.cos), _unary("tan", ca.tan),
    _unary("asin", ca.asin), _unary("arcsin", ca.asin), _unary("acos", ca.acos), _unary("arccos", ca.acos),
    _unary("atan", ca.atan), _unary("arctan", ca.atan),
    Function("atan2", 2, 2, ca.atan2), Function("arctan2", 2, 2, ca.atan2),
    _unary("sinh", ca.sinh), _unary("cosh", ca.cosh), _unary("tanh", ca.tanh),
    _unary("exp", ca.exp), _unary("log", ca.log), _unary("ln", ca.log), _unary("log10", ca.log10),
    _unary("sqrt", ca.sqrt), _unary("abs", ca.fabs),
    Function("min", 2, None, _fold(ca.fmin)), Function("max", 2, None, _fold(ca.fmax)),
    _unary("sign", ca.sign), Function("if_else", 3, 3, ca.if_else),
])
