"""Tokens of the equation language: numbers, names, operators, statement ends ('\\n' outside brackets, ';')."""

from __future__ import annotations

import re
from dataclasses import dataclass

from hilo_cli.errors import ParseError


@dataclass
class Token:
    kind: str  # NUM NAME OP NEWLINE END
    text: str
    offset: int
    value: float = 0.0


_TOKEN = re.compile(r"""
    (?P<ws>[ \t\r]+)
  | (?P<comment>\#[^\n]*)
  | (?P<newline>\n)
  | (?P<num>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)
  | (?P<name>[A-Za-z_][A-Za-z0-9_]*)
  | (?P<op>\*\*|<=|>=|==|!=|[-+*/^(),;=<>\[\]])
""", re.VERBOSE)


def tokenize(text: str) -> list[Token]:
    tokens: list[Token] = []
    depth = 0
    pos = 0
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if not m:
            ch = text[pos]
            raise ParseError(f"unexpected character {ch!r}", pos,
                             hint="equations use names, numbers, + - * / ^ ( ) , and comparisons")
        kind = m.lastgroup
        s = m.group()
        if kind == "num":
            if m.end() < len(text) and (text[m.end()].isalpha() or text[m.end()] == "_"):
                raise ParseError(f"a number cannot run into a name: '{text[pos:m.end() + 1]}'", pos,
                                 hint="write a multiplication explicitly, e.g. 2*x")
            tokens.append(Token("NUM", s, pos, float(s)))
        elif kind == "name":
            tokens.append(Token("NAME", s, pos))
        elif kind == "op":
            if s in "([":
                depth += 1
            elif s in ")]":
                depth = max(0, depth - 1)
            if s == "!=":
                raise ParseError("'!=' is not an equation or constraint", pos)
            if s == ";":
                tokens.append(Token("NEWLINE", s, pos))
            else:
                tokens.append(Token("OP", "^" if s == "**" else s, pos))
        elif kind == "newline" and depth == 0:
            tokens.append(Token("NEWLINE", s, pos))
        pos = m.end()
    tokens.append(Token("END", "", len(text)))
    return tokens
