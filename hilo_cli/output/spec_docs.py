"""Writer: the Markdown spec reference (docs/spec-reference.md), generated from the pydantic models' field
descriptions and the equation language's tables."""

from __future__ import annotations

import json
import types
import typing

from pydantic import BaseModel
from pydantic_core import PydanticUndefined

from hilo_cli.spec import Spec


def _type_name(tp) -> str:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin is typing.Annotated:
        base = args[0]
        if base is typing.Any:
            meta = " ".join(str(getattr(a, "json_schema", "")) for a in args[1:])
            if "diag" in meta:
                return "matrix"
            if "array" in meta and "string" in meta:
                return "number, expression or list of them" if "anyOf" in meta and "number" in meta else \
                    "text or list of strings"
            return "number or expression"
        return _type_name(base)
    if origin is typing.Literal:
        return " \\| ".join(f"`{a}`" for a in args)
    if origin in (typing.Union, types.UnionType):
        parts = [_type_name(a) for a in args if a is not type(None)]
        return " or ".join(parts)
    if origin is dict:
        return f"mapping of name to {_type_name(args[1])}"
    if origin is list:
        return f"list of {_type_name(args[0])}"
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        return f"[{tp.__name__}](#{tp.__name__.lower()})"
    return {float: "number", int: "integer", str: "string", bool: "boolean"}.get(tp, str(tp))


def _models(root: type[BaseModel]) -> list[type[BaseModel]]:
    seen: list[type[BaseModel]] = []

    def walk(tp):
        if isinstance(tp, type) and issubclass(tp, BaseModel):
            if tp in seen:
                return
            seen.append(tp)
            for f in tp.model_fields.values():
                walk(f.annotation)
            return
        for a in typing.get_args(tp):
            walk(a)

    walk(root)
    return seen


def markdown_reference() -> str:
    lines = [
        "# Spec reference",
        "",
        "Generated from the pydantic models by `hilo docs`; do not edit by hand (a test fails when it drifts).",
        "Every section rejects unknown keys. Numbers are never read from strings. Paths are relative to the",
        "spec's folder and may not leave it.",
        "",
    ]
    for model in _models(Spec):
        lines += [f"## {model.__name__}", "", " ".join((model.__doc__ or "").split()), "",
                  "| key | type | default | description |", "| --- | --- | --- | --- |"]
        for name, f in model.model_fields.items():
            if f.is_required():
                default = "required"
            elif f.default_factory is not None:
                value = f.default_factory()
                default = "defaults below" if isinstance(value, BaseModel) else f"`{json.dumps(value)}`"
            elif f.default is PydanticUndefined:
                default = ""
            else:
                default = f"`{json.dumps(f.default)}`"
            desc = (f.description or "").replace("|", "\\|")
            tp = typing.Annotated[(f.annotation, *f.metadata)] if f.annotation is typing.Any and f.metadata \
                else f.annotation
            lines.append(f"| `{name}` | {_type_name(tp)} | {default} | {desc} |")
        lines.append("")
    lines += _language_section()
    lines += [""] + _options_section()
    return "\n".join(lines).rstrip() + "\n"


def _language_section() -> list[str]:
    from hilo_cli.lang.functions import BUILTINS, CONSTANTS

    funcs = ", ".join(f"`{f}`" for f in BUILTINS)
    consts = ", ".join(f"`{c}`" for c in CONSTANTS)
    return [
        "## Equation language",
        "",
        "Equations, outputs, costs, references and constraints are strings in a small language that is parsed,",
        "never evaluated by Python.",
        "",
        "- Operators: `+ - * /`, powers `^` or `**` (right-associative; `-x^2` is `-(x^2)`), unary minus,",
        "  parentheses; comparisons `<= >= < > ==` in constraints, chained as in `-1 <= a*v <= 1`.",
        "- Numbers: `2`, `2.`, `.5`, `1e-3`, `2.5E+4`.",
        f"- Constants: {consts}; time: `t` (in `model.time_unit`, seconds by default; `k*dt` in discrete models).",
        f"- Functions: {funcs}. `if_else(cond, a, b)` takes a comparison as its condition.",
        "- Statements, one per line or separated by `;`, `#` starts a comment, a line break inside",
        "  parentheses continues the statement: `dx/dt = ...` (continuous), `x(k+1) = ...` (discrete),",
        "  `0 = ...` (algebraic equation of a DAE), `name = ...` (an intermediate definition, in any order).",
        "- HILO-MPC's strings are accepted as they are: `v(t)` and `a(k)` mean `v` and `a`.",
    ]


def _kind_text(kind: tuple) -> str:
    import math

    if kind[0] == "float":
        _, lo, hi, closed = kind
        if lo == -math.inf:
            return "number"
        text = f"number {'>=' if closed else '>'} {lo:g}"
        return text + (f", <= {hi:g}" if hi < math.inf else "")
    if kind[0] == "int":
        return f"integer {kind[1]}..{kind[2]}"
    if kind[0] == "bool":
        return "true/false"
    return " \\| ".join(f"`{v}`" for v in kind[1])


def _options_section() -> list[str]:
    from hilo_cli.spec.solver_options import NLP_SOLVERS, QP_SOLVERS, REFUSED

    lines = ["## Solver options", "",
             "`controller.solver.options`, of NMPC and of linear MPC, takes only these options; anything else",
             "is an error at its key. None of them can name a file, a library or code",
             "(docs/security.md). Refused by name, for every solver: " +
             ", ".join(f"`{k}`" for k in sorted(REFUSED)) + ".", ""]
    for title, table in (("NMPC", NLP_SOLVERS), ("linear MPC", QP_SOLVERS)):
        for solver, (plain, prefixed) in table.items():
            if not plain and not prefixed:
                continue
            lines += [f"### {solver} ({title})", "", "| value | options |", "| --- | --- |"]
            prefix = f"{solver}." if table is QP_SOLVERS and prefixed else ""
            by_kind: dict[str, list[str]] = {}
            for name, kind in {**plain, **prefixed}.items():
                by_kind.setdefault(_kind_text(kind), []).append(f"`{prefix}{name}`")
            lines += [f"| {k} | {', '.join(names)} |" for k, names in by_kind.items()] + [""]
    return lines
