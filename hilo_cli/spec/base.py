"""Shared pieces of the spec models: the strict base class and value types with clear errors."""

from __future__ import annotations

import math
import re
from typing import Annotated, Any

from pydantic import AfterValidator, BaseModel, BeforeValidator, ConfigDict, WithJsonSchema
from pydantic_core import PydanticCustomError

NAME_PATTERN = r"^[A-Za-z_][A-Za-z0-9_]*$"
_NAME = re.compile(NAME_PATTERN)


class Strict(BaseModel):
    """Unknown keys are errors, types are not coerced (a string is never read as a number), no NaN."""

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, frozen=False,
                              validate_default=False)


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _finite(v: Any, what: str) -> float:
    if not _is_number(v):
        raise PydanticCustomError("number", "expected a number{what}, got {got}",
                                  {"what": what, "got": repr(v)})
    if not math.isfinite(v):
        raise PydanticCustomError("finite", "expected a finite number{what}, got {got}",
                                  {"what": what, "got": repr(v)})
    return float(v)


MAX_MATRIX_SIDE = 10_000  # rows or columns of a matrix written as eye(n) or zeros(n, m)
MATRIX_CALL = re.compile(r"^\s*(diag|eye|zeros)\s*\((.*)\)\s*$")


def matrix_call(v: str) -> tuple[str, list[float]] | None:
    """'diag(1, 2)' -> ('diag', [1.0, 2.0]); None for a string that is no matrix call. Raises ValueError for
    arguments that are not numbers."""
    m = MATRIX_CALL.match(v)
    if not m:
        return None
    return m.group(1), ([float(a) for a in m.group(2).split(",")] if m.group(2).strip() else [])


class DataField:
    """Marks a spec field whose value may name a data file ('matrix': {file: ...}; 'table': {table: ...}), so
    that the loader finds every file a spec names (spec/files.py)."""

    def __init__(self, kind: str):
        self.kind = kind


def check_matrix(v: Any) -> Any:
    """A matrix is a number, a list (a vector, or a diagonal for weights), a list of rows, a string
    'diag(1, 2)', 'eye(3)', 'zeros(2, 3)', or {file: name.csv} (or name.npz, with 'array' naming one of its
    arrays). Shapes are checked by the builders."""
    if _is_number(v):
        return _finite(v, "")
    if isinstance(v, str):
        try:
            call = matrix_call(v)
        except ValueError:
            raise PydanticCustomError("matrix", "the arguments of {got} must be numbers", {"got": repr(v)}) from None
        if call is None:
            raise PydanticCustomError("matrix", "expected a matrix, got the string {got}; write a list of rows, "
                                      "'diag(...)', 'eye(n)', 'zeros(n, m)' or a mapping 'file: name.csv'",
                                      {"got": repr(v)})
        name, args = call
        if not args or not all(math.isfinite(a) for a in args):
            raise PydanticCustomError("matrix", "{got} needs finite numeric arguments", {"got": repr(v)})
        if name in ("eye", "zeros") and not all(a.is_integer() and a >= 0 for a in args):
            raise PydanticCustomError("matrix", "{got} needs whole-number sizes", {"got": repr(v)})
        if name in ("eye", "zeros") and (max(args) > MAX_MATRIX_SIDE or math.prod(args) > MAX_MATRIX_SIDE ** 2):
            raise PydanticCustomError("matrix", "{got} is larger than hilo builds: at most {n} rows and columns",
                                      {"got": repr(v)[:40], "n": MAX_MATRIX_SIDE})
        return v
    if isinstance(v, dict):
        if "file" not in v or not set(v) <= {"file", "array"} or not all(isinstance(x, str) for x in v.values()):
            raise PydanticCustomError("matrix", "a matrix from a file is a mapping with the key file (and, for an "
                                      ".npz file, array), got {got}", {"got": repr(v)})
        return v
    if isinstance(v, list):
        if not v:
            raise PydanticCustomError("matrix", "a matrix may not be empty", {})
        if all(_is_number(x) for x in v):
            return [_finite(x, " in the matrix") for x in v]
        if all(isinstance(r, list) for r in v):
            rows = [[_finite(x, " in the matrix") for x in r] for r in v]
            widths = {len(r) for r in rows}
            if len(widths) != 1 or 0 in widths:
                raise PydanticCustomError("matrix", "the rows of a matrix must all have the same, non-zero "
                                          "length; got lengths {lens}", {"lens": [len(r) for r in rows]})
            return rows
        raise PydanticCustomError("matrix", "expected a list of numbers or a list of rows, got {got}",
                                  {"got": repr(v)})
    raise PydanticCustomError("matrix", "expected a matrix, got {got}", {"got": repr(v)})


MATRIX_SCHEMA = {
    "description": "A number, a list (vector or diagonal), a list of rows, 'diag(...)', 'eye(n)', "
                   "'zeros(n, m)', or {file: name.csv} (or name.npz; relative to the spec's folder).",
    "anyOf": [
        {"type": "number"},
        {"type": "array", "items": {"type": "number"}},
        {"type": "array", "items": {"type": "array", "items": {"type": "number"}}},
        {"type": "string", "pattern": MATRIX_CALL.pattern},
        {"type": "object", "properties": {
            "file": {"type": "string", "description": "A CSV file of numbers (no header) or an NPZ file, relative "
                                                      "to the spec's folder."},
            "array": {"type": "string", "description": "The array of an NPZ file that holds more than one."}},
         "required": ["file"], "additionalProperties": False},
    ],
}

Matrix = Annotated[Any, BeforeValidator(check_matrix), WithJsonSchema(MATRIX_SCHEMA), DataField("matrix")]


def check_expr_or_number(v: Any) -> Any:
    if _is_number(v):
        return _finite(v, "")
    if isinstance(v, str):
        if not v.strip():
            raise PydanticCustomError("expr", "expected a number or an expression, got an empty string", {})
        return v
    raise PydanticCustomError("expr", "expected a number or an expression string, got {got}", {"got": repr(v)})


_TABLE_KEYS = {"table", "column", "over"}


def check_ref(v: Any) -> Any:
    """A reference: a number, an expression, or {table: file.csv, column: name, over: t | <path variable>}."""
    if isinstance(v, dict):
        if not {"table", "column"} <= set(v) or not set(v) <= _TABLE_KEYS:
            raise PydanticCustomError("ref", "a reference table is a mapping with the keys table (a CSV file) and "
                                      "column, and optionally over (t or the path variable); got {got}",
                                      {"got": repr(v)})
        if not all(isinstance(v[k], str) for k in v):
            raise PydanticCustomError("ref", "table, column and over are strings, got {got}", {"got": repr(v)})
        return v
    return check_expr_or_number(v)


def check_refs(v: Any) -> Any:
    if isinstance(v, list):
        if not v:
            raise PydanticCustomError("expr", "the list of references is empty", {})
        return [check_ref(x) for x in v]
    return check_ref(v)


TABLE_SCHEMA = {"type": "object", "additionalProperties": False, "required": ["table", "column"],
                "properties": {
                    "table": {"type": "string", "description": "CSV file with a header row (or an NPZ file of "
                                                               "vectors), relative to the spec's folder; its first "
                                                               "column is the abscissa."},
                    "column": {"type": "string", "description": "The column holding the reference values."},
                    "over": {"type": "string", "description": "What the first column is: t (time, the default) "
                                                              "or the path variable; values are interpolated "
                                                              "linearly and held beyond the ends."}}}
EXPR_OR_NUMBER_SCHEMA = {"anyOf": [{"type": "number"}, {"type": "string"}, TABLE_SCHEMA]}
Refs = Annotated[Any, BeforeValidator(check_refs), WithJsonSchema(
    {"anyOf": [EXPR_OR_NUMBER_SCHEMA, {"type": "array", "items": EXPR_OR_NUMBER_SCHEMA}]}), DataField("table")]


def check_name(v: Any) -> str:
    if not isinstance(v, str) or not _NAME.match(v):
        raise PydanticCustomError("name", "expected a name (letters, digits and _, not starting with a digit), "
                                  "got {got}", {"got": repr(v)})
    return v


Name = Annotated[str, AfterValidator(check_name)]


def none_to_empty(v: Any) -> Any:
    """`px:` with nothing after it means the same as `px: {}`."""
    return {} if v is None else v


def check_equations(v: Any) -> Any:
    if isinstance(v, str):
        return v
    if isinstance(v, list) and all(isinstance(x, str) for x in v):
        return v
    raise PydanticCustomError("equations", "equations are a block of text or a list of strings, got {got}",
                              {"got": repr(v)})


Equations = Annotated[Any, BeforeValidator(check_equations), WithJsonSchema(
    {"anyOf": [{"type": "string"}, {"type": "array", "items": {"type": "string"}}]})]
