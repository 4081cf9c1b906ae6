"""The equation language against an independent evaluator: random expression trees are rendered to text,
parsed and built in CasADi, and compared with a direct numpy evaluation of the same tree."""

import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from hilo_cli.errors import ParseError, SpecError
from hilo_cli.lang.parser import parse_expression, parse_program
from hilo_cli.lang.translate import check_names, to_casadi
from hilo_cli.load.yaml_reader import parse_text
from hilo_cli.model.build import build_model
from hilo_cli.spec import parse_spec

VARS = {"x": 0.7, "y": -1.3, "z_1": 2.2}

# name -> (arity, numpy implementation, domain guard on the arguments)
FUNCS = {
    "sin": (1, np.sin), "cos": (1, np.cos), "tan": (1, np.tan), "atan": (1, np.arctan),
    "arctan": (1, np.arctan), "asin": (1, np.arcsin),
    "sinh": (1, np.sinh), "cosh": (1, np.cosh), "tanh": (1, np.tanh), "exp": (1, np.exp),
    "log": (1, np.log), "log10": (1, np.log10), "sqrt": (1, np.sqrt), "abs": (1, np.abs),
    "sign": (1, np.sign), "atan2": (2, np.arctan2), "min": (2, np.minimum), "max": (2, np.maximum),
}


def number_forms(v: float) -> list:
    """The same number written in several usual ways: 12.5, 1.250000e+01, 1.25E+1, 12.5 as .5 etc."""
    forms = [repr(v), f"{v:e}", f"{v:.3E}", str(int(v)), f"{int(v)}.", f".{int(v * 10) % 10}"]
    return forms


leaf = st.one_of(
    st.sampled_from(list(VARS)).map(lambda n: ("var", n)),
    st.tuples(st.floats(min_value=0.0, max_value=50.0, allow_nan=False), st.integers(0, 5))
    .map(lambda t: ("num", number_forms(t[0])[t[1]])),
    st.sampled_from(["pi", "e"]).map(lambda n: ("const", n)),
)


def extend(children):
    return st.one_of(
        st.tuples(st.sampled_from(["+", "-", "*", "/"]), children, children).map(lambda t: ("bin",) + t),
        st.tuples(children, st.sampled_from([2, 3, 0.5])).map(lambda t: ("pow", t[0], t[1])),
        children.map(lambda c: ("neg", c)),
        st.tuples(st.sampled_from([f for f, (n, _) in FUNCS.items() if n == 1]), children)
        .map(lambda t: ("call", t[0], [t[1]])),
        st.tuples(st.sampled_from([f for f, (n, _) in FUNCS.items() if n == 2]), children, children)
        .map(lambda t: ("call", t[0], [t[1], t[2]])),
        st.tuples(children, st.sampled_from(["<=", ">=", "<", ">"]), children, children, children)
        .map(lambda t: ("ifelse", t[0], t[1], t[2], t[3], t[4])),
    )


trees = st.recursive(leaf, extend, max_leaves=12)


def render(t, style: int = 0) -> str:
    """Text of a tree, fully parenthesized where precedence could matter; style varies spelling."""
    kind = t[0]
    if kind == "var":
        return t[1] + ("(t)" if style % 3 == 1 else "")
    if kind == "num":
        return t[1]
    if kind == "const":
        return t[1]
    if kind == "bin":
        return f"({render(t[2], style)} {t[1]} {render(t[3], style + 1)})"
    if kind == "pow":
        op = "^" if style % 2 else "**"
        return f"({render(t[1], style)}){op}{t[2]}"
    if kind == "neg":
        return f"(-{render(t[1], style)})"
    if kind == "call":
        return f"{t[1]}(" + ", ".join(render(a, style + i) for i, a in enumerate(t[2])) + ")"
    if kind == "ifelse":
        return (f"if_else({render(t[1], style)} {t[2]} {render(t[3], style)}, "
                f"{render(t[4], style)}, {render(t[5], style)})")
    raise AssertionError(kind)


class NonFinite(Exception):
    """An intermediate value is inf or NaN, or a signed zero matters: IEEE corner cases (atan2 of
    infinities, say) are not the parser's business, so such trees are left out."""


def evaluate(t):
    v = _evaluate(t)
    if not np.isfinite(v):
        raise NonFinite
    return v


def _evaluate(t):
    """Independent evaluation with numpy (no parser, no CasADi)."""
    kind = t[0]
    with np.errstate(all="ignore"):
        if kind == "var":
            return np.float64(VARS[t[1]])
        if kind == "num":
            return np.float64(float(t[1]))
        if kind == "const":
            return np.float64(math.pi if t[1] == "pi" else math.e)
        if kind == "bin":
            a, b = evaluate(t[2]), evaluate(t[3])
            return {"+": a + b, "-": a - b, "*": a * b, "/": np.divide(a, b)}[t[1]]
        if kind == "pow":
            return np.power(evaluate(t[1]), np.float64(t[2]))
        if kind == "neg":
            return -evaluate(t[1])
        if kind == "call":
            args = [evaluate(a) for a in t[2]]
            if t[1] == "atan2" and args[0] == 0:
                raise NonFinite  # the sign of a zero decides between pi and -pi: IEEE lore, not parsing
            return FUNCS[t[1]][1](*args)
        if kind == "ifelse":
            a, b = evaluate(t[1]), evaluate(t[3])
            cond = {"<=": a <= b, ">=": a >= b, "<": a < b, ">": a > b}[t[2]]
            return evaluate(t[4]) if cond else evaluate(t[5])
    raise AssertionError(kind)


def through_casadi(text: str) -> float:
    node = parse_expression(text)
    syms = {n: ca.SX.sym(n) for n in VARS}
    check_names(node, set(syms) | {"t"})
    expr = to_casadi(node, syms)
    f = ca.Function("f", list(syms.values()), [ca.SX(expr)])
    return float(f(*VARS.values()))


@settings(max_examples=400, deadline=None, derandomize=True, database=None, suppress_health_check=[HealthCheck.too_slow])
@given(trees, st.integers(0, 5))
def test_parser_and_casadi_agree_with_numpy(tree, style):
    text = render(tree, style)
    try:
        expected = float(evaluate(tree))
    except NonFinite:
        assume(False)
    got = through_casadi(text)
    assert got == pytest.approx(expected, rel=1e-9, abs=1e-9), text


@pytest.mark.parametrize("text,value", [
    ("-2^2", -4.0), ("2^-1", 0.5), ("2^3^2", 512.0), ("2**3", 8.0), ("1e3 + .5 + 2. + 3E-1", 1002.8),
    ("-x^2", -0.49), ("x - -y", 0.7 - 1.3), ("max(1, 2, 3)", 3.0), ("min(x, y, z_1)", -1.3),
    ("if_else(x > y, 1, 2)", 1.0), ("sign(y)", -1.0), ("abs(y)", 1.3), ("arccos(0.5)", math.acos(0.5)),
    ("log10(1000)", 3.0), ("atan2(1, 1)", math.pi / 4), ("(x)*(y)", 0.7 * -1.3), ("x(t) + y(k)", -0.6),
    ("1 +\n 2", None),
])
def test_precedence_and_forms(text, value):
    if value is None:
        with pytest.raises(ParseError):
            parse_expression(text)
        return
    assert through_casadi(text) == pytest.approx(value, rel=1e-12)


def test_statements_and_line_continuation():
    stmts = parse_program("dx/dt = (v +\n  1) # comment\nv(k+1) = v; 0 = z - x\nbeta = 2")
    assert [(s.kind, s.target) for s in stmts] == [("ode", "x"), ("update", "v"), ("alg", None), ("def", "beta")]


JUNK_ALPHABET = st.sampled_from(list("xyz_1234567890.eE+-*/^()<>=,;#\n\t !@$%&|~`'\"[]{}") +
                                ["sin", "atan2", "if_else", "dt", "d", "(k+1)", "**", "<=", "pi"])


@settings(max_examples=600, deadline=None, derandomize=True, database=None)
@given(st.lists(JUNK_ALPHABET, max_size=25).map("".join))
def test_junk_only_raises_parse_errors(text):
    for parse in (parse_expression, parse_program):
        try:
            parse(text)
        except ParseError as e:
            assert 0 <= e.offset <= len(text)


SPEC = """hilo: 1
name: junk
model:
  dt: 0.1
  states: {{x: {{}}, y: {{}}}}
  inputs: {{u: {{}}}}
  equations: {eq}
"""


@settings(max_examples=150, deadline=None, derandomize=True, database=None)
@given(st.lists(JUNK_ALPHABET, max_size=20).map("".join))
def test_junk_in_a_spec_only_raises_spec_errors(text):
    import json

    try:
        data, smap = parse_text(SPEC.format(eq=json.dumps(text)), "junk.yaml")
        spec = parse_spec(data, smap)
        build_model(spec.model, smap, Path("."))
    except SpecError as e:
        assert e.location is not None and e.location.file == "junk.yaml"
        assert e.location.line is not None
