"""The equation language's recursive-descent parser: tokens (tokenizer.py) to a small AST (nodes.py).

Nothing here evaluates anything (translate.py turns the AST into CasADi expressions) or knows which names
exist (functions.py, translate.py check them).

Grammar (lowest precedence first)::

    program    := statement ((NEWLINE | ';') statement)*
    statement  := expr ['=' expr]
    comparison := sum (('<=' | '>=' | '<' | '>' | '==') sum)*
    sum        := product (('+' | '-') product)*
    product    := unary (('*' | '/') unary)*
    unary      := ('-' | '+') unary | power
    power      := postfix (('^' | '**') unary)?          (right-associative; -x^2 is -(x^2))
    postfix    := atom ('(' args ')')* ['[' INTEGER ']']     (an index picks one output of a call)
    atom       := NUMBER | NAME | '(' expr ')'
"""

from __future__ import annotations

import re

from hilo_cli.errors import ParseError
from hilo_cli.lang.nodes import Binary, Call, Compare, Index, Name, Node, Num, Statement, Unary
from hilo_cli.lang.tokenizer import Token, tokenize

MAX_LENGTH = 1_000_000  # characters of one equation, expression or block of equations
MAX_NESTING = 60  # brackets, signs, powers and calls inside each other
MAX_DEPTH = 250  # operators on one path of the expression tree (a sum of n terms has n - 1)


class _Parser:
    """Recursive descent with two limits, so that no string can exhaust the stack here or in the walks over
    its tree later: MAX_NESTING (the parser's own recursion) and MAX_DEPTH (the tree's)."""

    def __init__(self, text: str):
        if len(text) > MAX_LENGTH:
            raise ParseError(f"the text is {len(text)} characters long; at most {MAX_LENGTH}", 0,
                             hint="split it into several equations or definitions")
        self.text = text
        self.tokens = tokenize(text)
        self.i = 0
        self.level = 0
        self._depth: dict[int, int] = {}

    def _node(self, node: Node, *children: Node) -> Node:
        d = 1 + max((self._depth.get(id(c), 1) for c in children), default=0)
        if d > MAX_DEPTH:
            raise ParseError(f"the expression is too deep: more than {MAX_DEPTH} operators on one path (a sum "
                             f"or product of more than {MAX_DEPTH} terms counts each)", node.offset,
                             hint="split it with intermediate definitions, 'name = ...'")
        self._depth[id(node)] = d
        return node

    def _nested(self, offset: int):
        """Counts one level of nesting while the parser recurses into it."""
        parser = self

        class Level:
            def __enter__(self):
                parser.level += 1
                if parser.level > MAX_NESTING:
                    raise ParseError(f"brackets, signs, powers or calls nest more than {MAX_NESTING} deep here",
                                     offset, hint="split the expression with intermediate definitions")

            def __exit__(self, *exc):
                parser.level -= 1
                return False

        return Level()

    @property
    def tok(self) -> Token:
        return self.tokens[self.i]

    def next(self) -> Token:
        t = self.tokens[self.i]
        self.i += 1
        return t

    def accept(self, op: str) -> Token | None:
        if self.tok.kind == "OP" and self.tok.text == op:
            return self.next()
        return None

    @staticmethod
    def describe(t: Token) -> str:
        if t.kind == "END":
            return "the end of the expression"
        if t.kind == "NEWLINE":
            return "the end of the line"
        return f"'{t.text}'"

    def at_statement_end(self) -> bool:
        return self.tok.kind in ("NEWLINE", "END")

    # expressions
    def expr(self) -> Node:
        return self.comparison()

    def comparison(self) -> Node:
        first = self.sum()
        ops, operands = [], [first]
        while self.tok.kind == "OP" and self.tok.text in ("<=", ">=", "<", ">", "=="):
            ops.append(self.next().text)
            operands.append(self.sum())
        if not ops:
            return first
        return self._node(Compare(first.offset, ops, operands), *operands)

    def sum(self) -> Node:
        node = self.product()
        while self.tok.kind == "OP" and self.tok.text in "+-":
            op = self.next().text
            right = self.product()
            node = self._node(Binary(node.offset, op, node, right), node, right)
        return node

    def product(self) -> Node:
        node = self.unary()
        while self.tok.kind == "OP" and self.tok.text in "*/":
            op = self.next().text
            right = self.unary()
            node = self._node(Binary(node.offset, op, node, right), node, right)
        return node

    def unary(self) -> Node:
        if self.tok.kind == "OP" and self.tok.text in "+-":
            t = self.next()
            with self._nested(t.offset):
                operand = self.unary()
            return self._node(Unary(t.offset, t.text, operand), operand)
        return self.power()

    def power(self) -> Node:
        base = self.postfix()
        op = self.accept("^")
        if op:
            with self._nested(op.offset):
                exponent = self.unary()
            return self._node(Binary(base.offset, "^", base, exponent), base, exponent)
        return base

    def postfix(self) -> Node:
        node = self.atom()
        while self.tok.kind == "OP" and self.tok.text == "(":
            if not isinstance(node, Name):
                raise ParseError("only a function or a variable name can be followed by '('",
                                 self.tok.offset, hint="write a multiplication explicitly, e.g. (a)*(b)")
            opening = self.next()
            args = []
            with self._nested(opening.offset):
                if not self.accept(")"):
                    while True:
                        args.append(self.expr())
                        if self.accept(")"):
                            break
                        if not self.accept(","):
                            raise ParseError(f"expected ',' or ')' in the call of '{node.name}', found "
                                             f"{self.describe(self.tok)}", self.tok.offset)
            node = self._node(Call(node.offset, node.name, args), *args)
        if self.tok.kind == "OP" and self.tok.text == "[":
            node = self._index(node)
        return node

    def _index(self, node: Node) -> Node:
        bracket = self.next()
        if not isinstance(node, Call):
            raise ParseError("only the call of a function with several outputs can be indexed", bracket.offset,
                             hint="write name(arguments)[i]")
        t = self.tok
        if t.kind != "NUM" or not t.value.is_integer() or not t.text.isdigit():
            raise ParseError(f"an index is a whole number from 0, found {self.describe(t)}", t.offset)
        self.next()
        if not self.accept("]"):
            raise ParseError(f"expected ']' to close the '[' at column {bracket.offset + 1}, found "
                             f"{self.describe(self.tok)}", self.tok.offset)
        return self._node(Index(bracket.offset, node, int(t.value)), node)

    def atom(self) -> Node:
        t = self.tok
        if t.kind == "NUM":
            self.next()
            return Num(t.offset, t.value)
        if t.kind == "NAME":
            self.next()
            return Name(t.offset, t.text)
        if t.kind == "OP" and t.text == "(":
            self.next()
            with self._nested(t.offset):
                inner = self.expr()
            if not self.accept(")"):
                raise ParseError(f"expected ')' to close the '(' at column {t.offset + 1}, found "
                                 f"{self.describe(self.tok)}", self.tok.offset)
            return inner
        if t.kind in ("END", "NEWLINE"):
            raise ParseError("the expression ends too early: a value is missing", t.offset)
        raise ParseError(f"expected a number, a name or '(', found '{t.text}'", t.offset)

    def finish(self) -> None:
        if not self.at_statement_end():
            t = self.tok
            raise ParseError(f"unexpected {self.describe(t)} after a complete expression", t.offset,
                             hint="an operator may be missing")


def parse_expression(text: str) -> Node:
    """Parse one expression (a cost, a constraint, a reference, an output)."""
    p = _Parser(text)
    while p.tok.kind == "NEWLINE":
        p.next()
    if p.tok.kind == "END":
        raise ParseError("the expression is empty", 0)
    node = p.expr()
    while p.tok.kind == "NEWLINE":
        p.next()
        if p.tok.kind != "END":
            raise ParseError("only one expression is expected here", p.tok.offset)
    p.finish()
    if p.tok.kind != "END":
        raise ParseError("only one expression is expected here", p.tok.offset)
    return node


_DERIV = re.compile(r"^d([A-Za-z_][A-Za-z0-9_]*)$")


def _classify(lhs: Node, rhs: Node, offset: int) -> Statement:
    if isinstance(lhs, Binary) and lhs.op == "/" and isinstance(lhs.left, Name) \
            and isinstance(lhs.right, Name) and lhs.right.name == "dt":
        m = _DERIV.match(lhs.left.name)
        if m:
            return Statement("ode", m.group(1), rhs, offset, lhs.left.offset + 1)
    if isinstance(lhs, Call) and len(lhs.args) == 1:
        a = lhs.args[0]
        if isinstance(a, Binary) and a.op == "+" and isinstance(a.left, Name) and a.left.name == "k" \
                and isinstance(a.right, Num) and a.right.value == 1:
            return Statement("update", lhs.func, rhs, offset, lhs.offset)
        if isinstance(a, Name) and a.name in ("t", "k"):
            return Statement("def", lhs.func, rhs, offset, lhs.offset)
    if isinstance(lhs, Name):
        return Statement("def", lhs.name, rhs, offset, lhs.offset)
    if isinstance(lhs, Num) and lhs.value == 0:
        return Statement("alg", None, rhs, offset, lhs.offset)
    raise ParseError("the left side must be 'dx/dt', 'x(k+1)', '0' or a name", lhs.offset,
                     hint="write e.g. 'dv/dt = a', 'x(k+1) = x + u', '0 = z - x^2' or 'beta = ...'")


def parse_program(text: str) -> list[Statement]:
    """Parse an equations block: one statement per line (or separated by ';'), '#' starts a comment."""
    p = _Parser(text)
    out: list[Statement] = []
    while True:
        while p.tok.kind == "NEWLINE":
            p.next()
        if p.tok.kind == "END":
            return out
        start = p.tok.offset
        lhs = p.expr()
        if isinstance(lhs, Compare):
            raise ParseError("a comparison is not an equation; constraints belong under 'constraints'",
                             lhs.offset)
        if not p.accept("="):
            if p.at_statement_end():
                raise ParseError("an equation needs '='", p.tok.offset, hint="write e.g. 'dv/dt = a'")
            p.finish()
        rhs = p.expr()
        if isinstance(rhs, Compare):
            raise ParseError("a comparison is not an equation", rhs.offset)
        if p.tok.kind == "OP" and p.tok.text == "=":
            raise ParseError("only one '=' per equation", p.tok.offset)
        p.finish()
        out.append(_classify(lhs, rhs, start))
