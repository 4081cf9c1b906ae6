"""The AST of the equation language. Every node keeps the character offset where it starts, so an error can
point at the column inside the user's string."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class Node:
    offset: int


@dataclass
class Num(Node):
    value: float


@dataclass
class Name(Node):
    name: str


@dataclass
class Call(Node):
    func: str
    args: list


@dataclass
class Index(Node):
    """One output of a call of a function with several: ``drag(v, delta)[1]``."""

    call: Call
    index: int


@dataclass
class Unary(Node):
    op: str
    operand: Node


@dataclass
class Binary(Node):
    op: str  # + - * / ^
    left: Node
    right: Node


@dataclass
class Compare(Node):
    ops: list  # '<=', '>=', '<', '>', '=='
    operands: list


@dataclass
class Statement:
    """One line of an equations block, classified by its left-hand side."""

    kind: str  # 'ode' (dx/dt = ...), 'update' (x(k+1) = ...), 'alg' (0 = ...), 'def' (name = ...)
    target: str | None
    rhs: Node
    offset: int  # where the statement starts
    target_offset: int = 0


def names_in(node: Node, out: list | None = None) -> list:
    """All Name nodes in an expression, in order."""
    out = [] if out is None else out
    if isinstance(node, Name):
        out.append(node)
    elif isinstance(node, Call):
        for a in node.args:
            names_in(a, out)
    elif isinstance(node, Index):
        names_in(node.call, out)
    elif isinstance(node, Unary):
        names_in(node.operand, out)
    elif isinstance(node, Binary):
        names_in(node.left, out)
        names_in(node.right, out)
    elif isinstance(node, Compare):
        for a in node.operands:
            names_in(a, out)
    return out
