"""The kernel expressions of the Gaussian-process components (`kernel: "constant * rbf(ard=true) + white"`):
the kinds of kernel and their hyperparameters, and the parser from a string to a tree of Leaf and Combine.

Grammar, whitespace ignored: sum := product ('+' product)*; product := factor ('*' factor)*; factor := NUMBER
| call | '(' sum ')'; call := NAME ['(' [NAME '=' value (',' NAME '=' value)*] ')']; value := NUMBER | true |
false. A NUMBER c is constant(value=c). Each hyperparameter k has options k_min and k_max: the range it is
fitted in (default: the kind's own), e.g. periodic(period=10, period_min=5, period_max=20).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from hilo_cli.errors import ParseError, suggest

MAX_LENGTH = 2_000  # characters of one kernel expression
MAX_NESTING = 20  # parentheses inside each other
MAX_TERMS = 50  # kernels (and numbers) in one expression

_SCALE = (1e-5, 1e5)  # where length scales, periods, constants, sigma0 and alpha are fitted
_NOISE = (1e-12, 1e2)  # where a white kernel's noise level is fitted
_NU = (0.5, 1.5, 2.5)


@dataclass(frozen=True)
class _Param:
    sklearn: str  # the attribute of the scikit-learn kernel
    default: float
    bounds: tuple[float, float]


_LENGTH = _Param("length_scale", 1.0, _SCALE)
# kind -> (scikit-learn class, hyperparameters in the order of the values vector, other options and defaults)
_KINDS: dict[str, tuple[str, dict[str, _Param], dict]] = {
    "rbf": ("RBF", {"length_scale": _LENGTH}, {"ard": False}),
    "matern": ("Matern", {"length_scale": _LENGTH}, {"nu": 1.5, "ard": False}),
    "rational_quadratic": ("RationalQuadratic", {"length_scale": _LENGTH, "alpha": _Param("alpha", 1.0, _SCALE)}, {}),
    "periodic": ("ExpSineSquared", {"period": _Param("periodicity", 1.0, _SCALE), "length_scale": _LENGTH}, {}),
    "linear": ("DotProduct", {"sigma0": _Param("sigma_0", 1.0, _SCALE)}, {}),
    "constant": ("ConstantKernel", {"value": _Param("constant_value", 1.0, _SCALE)}, {}),
    "white": ("WhiteKernel", {"noise": _Param("noise_level", 1e-2, _NOISE)}, {}),
}
_ALIASES = {"se": "rbf"}
_NAMES = ["rbf", "se", "matern", "rational_quadratic", "periodic", "linear", "constant", "white"]


@dataclass
class Leaf:  # one kernel; options holds every option of its kind, defaults filled in
    kind: str
    options: dict = field(default_factory=dict)
    offset: int = 0


@dataclass
class Combine:  # the sum ('+') or product ('*') of two kernels
    op: str
    left: KernelNode
    right: KernelNode
    offset: int = 0


KernelNode = Leaf | Combine


def _ranges(kind: str) -> dict[str, float]:
    """The default fitting range of each hyperparameter of ``kind``, as options key_min and key_max."""
    out = {}
    for key, p in _KINDS[kind][1].items():
        out[key + "_min"], out[key + "_max"] = p.bounds
    return out


def kernel_names() -> list[str]:
    """The kernel names the expression language knows, aliases included."""
    return list(_NAMES)


# ---------------------------------------------------------------------------------------------- parsing

_TOKEN = re.compile(r"(?P<ws>\s+)|(?P<num>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)|(?P<name>[A-Za-z_][A-Za-z0-9_]*)"
                    r"|(?P<op>[-+*(),=])")


def _tokens(text: str) -> list[tuple[str, str, int]]:
    """(kind, text, offset) for each token, ending with ('END', '', len(text))."""
    out, pos = [], 0
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if not m:
            raise ParseError(f"unexpected character {text[pos]!r} in a kernel expression", pos,
                             hint="combine kernels with + and *, e.g. 'constant * rbf + white'")
        if m.lastgroup != "ws":
            out.append((m.lastgroup.upper(), m.group(), pos))
        pos = m.end()
    return out + [("END", "", len(text))]


def _what(tok) -> str:
    return "the end of the expression" if tok[0] == "END" else f"'{tok[1]}'"


def _checked(key: str, text: str, bounds: tuple[float, float], offset: int) -> float:
    value = float(text)
    if value <= 0:
        raise ParseError(f"'{key}' must be positive, not {text}", offset)
    if not bounds[0] <= value <= bounds[1]:
        raise ParseError(f"'{key}' must lie between {bounds[0]:g} and {bounds[1]:g} (where it is fitted)", offset)
    return value


class _Parser:
    """Recursive descent over the token list; MAX_NESTING bounds its recursion, MAX_TERMS the tree's size."""

    def __init__(self, text: str):
        if len(text) > MAX_LENGTH:
            raise ParseError(f"the kernel expression is {len(text)} characters long; at most {MAX_LENGTH}", 0)
        self.toks, self.i, self.level, self.terms = _tokens(text), 0, 0, 0
        if self.toks[0][0] == "END":
            raise ParseError("the kernel expression is empty", 0, hint="write e.g. 'rbf' or 'constant * rbf + white'")

    def next(self):
        self.i += 1
        return self.toks[self.i - 1]

    def at(self, op: str) -> bool:
        return self.toks[self.i][:2] == ("OP", op)

    def fail(self, message: str, hint: str | None = None):
        raise ParseError(message.replace("{tok}", _what(self.toks[self.i])), self.toks[self.i][2], hint=hint)

    def expect(self, op: str, message: str):
        if not self.at(op):
            self.fail(message)
        return self.next()

    def combine(self, op: str) -> KernelNode:
        """A sum (op '+') of products, or a product (op '*') of factors."""
        part = (lambda: self.combine("*")) if op == "+" else self.factor
        node = part()
        while self.at(op):
            offset = self.next()[2]
            node = Combine(op, node, part(), offset)
        return node

    def factor(self) -> KernelNode:
        kind, text, offset = self.toks[self.i]
        if kind in ("NUM", "NAME"):
            self.terms += 1
            if self.terms > MAX_TERMS:
                self.fail(f"more than {MAX_TERMS} kernels in one expression")
        if kind == "NAME":
            return self.call()
        if kind == "NUM":
            self.next()
            return Leaf("constant", {"value": _checked("value", text, _SCALE, offset)} | _ranges("constant"), offset)
        if not self.at("("):
            self.fail("expected a kernel, found {tok}",
                      hint="there is no subtraction; kernels and their factors are positive" if self.at("-") else None)
        self.next()
        self.level += 1
        if self.level > MAX_NESTING:
            raise ParseError(f"parentheses nest more than {MAX_NESTING} deep", offset)
        node = self.combine("+")
        self.expect(")", f"expected ')' to close the '(' at offset {offset}, found {{tok}}")
        self.level -= 1
        return node

    def call(self) -> Leaf:
        _, name, offset = self.next()
        kind = _ALIASES.get(name, name)
        if kind not in _KINDS:
            raise ParseError(f"unknown kernel '{name}'", offset,
                             hint=suggest(name, _NAMES) or "the kernels are " + ", ".join(_NAMES))
        options = {key: p.default for key, p in _KINDS[kind][1].items()} | _KINDS[kind][2] | _ranges(kind)
        given: set[str] = set()
        if self.at("("):
            self.next()
            while not self.at(")"):
                if given:
                    self.expect(",", "expected ',' or ')' after an option, found {tok}")
                self.option(name, kind, options, given)
            self.next()
        for key in _KINDS[kind][1]:
            lo, hi, value = options[key + "_min"], options[key + "_max"], options[key]
            if lo >= hi:
                raise ParseError(f"{key}_min ({lo:g}) must be below {key}_max ({hi:g})", offset)
            if not lo <= value <= hi:
                raise ParseError(f"the initial {key} ({value:g}) lies outside [{key}_min, {key}_max] = "
                                 f"[{lo:g}, {hi:g}]", offset, hint=f"give {key}= inside the range")
        return Leaf(kind, options, offset)

    def option(self, name: str, kind: str, options: dict, given: set[str]) -> None:
        if self.toks[self.i][0] != "NAME":
            self.fail(f"expected an option name of '{name}' or ')', found {{tok}}")
        _, key, offset = self.next()
        if key not in options:
            raise ParseError(f"unknown option '{key}' of '{name}'", offset,
                             hint=suggest(key, options) or "its options are " + ", ".join(options))
        if key in given:
            raise ParseError(f"option '{key}' given twice", offset)
        self.expect("=", f"expected '=' after '{key}', found {{tok}}")
        given.add(key)
        options[key] = self.value(kind, key)

    def value(self, kind: str, key: str):
        offset, minus = self.toks[self.i][2], "-" if self.at("-") else ""
        tok = self.next() if not minus else (self.next(), self.next())[1]
        if key == "ard":
            if minus or tok[0] != "NAME" or tok[1] not in ("true", "false"):
                raise ParseError(f"option 'ard' takes true or false, not {_what(tok)}", offset)
            return tok[1] == "true"
        if tok[0] != "NUM":
            raise ParseError(f"option '{key}' takes a positive number, not {_what(tok)}", tok[2])
        if key == "nu":
            if minus or float(tok[1]) not in _NU:
                raise ParseError(f"nu must be 0.5, 1.5 or 2.5, not {minus}{tok[1]}", offset,
                                 hint="the Matern kernel is built for these three smoothness values")
            return float(tok[1])
        base = key.removesuffix("_min").removesuffix("_max")
        return _checked(key, minus + tok[1], _KINDS[kind][1][base].bounds, offset)


def parse_kernel(text: str) -> KernelNode:
    """The tree of a kernel expression; a ParseError at the offending character offset otherwise."""
    if not isinstance(text, str):
        raise ParseError(f"a kernel expression is a string, not {type(text).__name__}", 0)
    parser = _Parser(text)
    node = parser.combine("+")
    if parser.at(")"):
        parser.fail("unbalanced ')': no '(' opens it", hint="remove it or add a '('")
    if parser.toks[parser.i][0] != "END":
        parser.fail("expected '+' or '*' between kernels, found {tok}")
    return node
