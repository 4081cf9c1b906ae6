"""Validating loaded data against the spec models, with pydantic's errors turned into located, friendly
SpecErrors (one line per problem, every problem of the file at once)."""

from __future__ import annotations

import types
import typing
from typing import Any

from pydantic import BaseModel, ValidationError

from hilo_cli import FORMAT_VERSION
from hilo_cli.errors import Location, SpecError, SpecErrors, dotted, suggest
from hilo_cli.load.source_map import SourceMap
from hilo_cli.spec.control import CONTROLLER_TYPES
from hilo_cli.spec.estimation import ESTIMATOR_TYPES
from hilo_cli.spec.learning import LEARNED_TYPES
from hilo_cli.spec.root import Spec

_TYPE_WORDS = {
    "float_type": "a number", "float_parsing": "a number", "int_type": "an integer", "int_parsing": "an integer",
    "int_from_float": "an integer", "string_type": "a string", "bool_type": "true or false",
    "dict_type": "a mapping (key: value)", "list_type": "a list", "model_type": "a mapping (key: value)",
    "model_attributes_type": "a mapping (key: value)", "finite_number": "a finite number",
}


_MEMBERS = {"float", "int", "str", "bool"}  # what pydantic appends to a location for each member of a union


def _merge_unions(errors: list[dict]) -> list[dict]:
    """One error for a value that matched no member of a union of plain types (pydantic gives one per
    member: 'expected a number', 'expected an integer', ... at the same key)."""
    out, merged = [], {}
    for err in errors:
        loc = err["loc"]
        if loc and loc[-1] in _MEMBERS and err["type"] in _TYPE_WORDS:
            words = _TYPE_WORDS[err["type"]]
            if loc[:-1] in merged:
                if words not in merged[loc[:-1]]["words"]:
                    merged[loc[:-1]]["words"].append(words)
                continue
            err = merged[loc[:-1]] = {**err, "loc": loc[:-1], "words": [words]}
        out.append(err)
    return out


def _fields_at(model: type[BaseModel], loc: tuple, tag: str | None = None) -> list[str]:
    """The field names allowed at ``loc`` inside ``model`` (for 'did you mean'); ``tag`` picks the member of
    the controller union."""
    cur: Any = model
    for part in loc:
        cur = _pick(cur, tag)
        if isinstance(cur, type) and issubclass(cur, BaseModel):
            if isinstance(part, str) and part in cur.model_fields:
                cur = cur.model_fields[part].annotation
                cur = _unwrap(cur)
                continue
            return []
        args = getattr(cur, "__args__", ())
        if args:  # dict[str, X] or list[X]
            cur = _unwrap(args[-1])
            continue
        return []
    cur = _pick(cur, tag)
    if isinstance(cur, type) and issubclass(cur, BaseModel):
        return list(cur.model_fields)
    return []


def _pick(tp: Any, tag: str | None) -> Any:
    members = [_unwrap(a) for a in typing.get_args(_unwrap(tp))]
    members = [a for a in members if isinstance(a, type) and issubclass(a, BaseModel)]
    if len(members) > 1:
        for m in members:
            lit = m.model_fields.get("type")
            if lit is not None and tag in typing.get_args(lit.annotation):
                return m
        if all("type" not in m.model_fields for m in members):
            return members[0]  # a union told apart by its keys (simulation.plant): the first is the usual one
    return tp


def _unwrap(tp: Any) -> Any:
    while True:
        origin = typing.get_origin(tp)
        if origin is typing.Annotated:
            tp = typing.get_args(tp)[0]
            continue
        if origin in (typing.Union, types.UnionType):
            inner = [a for a in typing.get_args(tp) if a is not type(None)]
            if len(inner) == 1:
                tp = inner[0]
                continue
        return tp


def _got(value: Any, width: int = 60) -> str:
    """A value for a message, cut short when long."""
    text = repr(value)
    return text if len(text) <= width else f"{text[:width]}... ({len(text)} characters)"


def _user_loc(loc: tuple) -> tuple:
    """The location as the user wrote it: pydantic puts the member of a tagged union into it (controller.nmpc,
    learned.drag.ann, simulation.plant.model), a key that is in no file."""
    for prefix, n, tags in ((("controller",), 1, CONTROLLER_TYPES), (("learned",), 2, LEARNED_TYPES),
                            (("estimator",), 1, ESTIMATOR_TYPES), (("simulation", "plant"), 2, ("model", "file"))):
        if loc[:len(prefix)] == prefix and len(loc) > n and loc[n] in tags:
            return loc[:n] + loc[n + 1:]
    return loc


def _tag_at(data: Any, loc: tuple) -> str | None:
    """The type of the tagged union the location is in (what _fields_at needs to pick its member)."""
    try:
        part = data[loc[0]] if loc[:1] in (("controller",), ("estimator",)) else \
            data["learned"][loc[1]] if loc[:1] == ("learned",) and len(loc) > 1 else None
    except (KeyError, TypeError, IndexError):
        return None
    return part.get("type") if isinstance(part, dict) else None


def _one(err: dict, smap: SourceMap, tag: str | None) -> SpecError:
    loc = _user_loc(tuple(p for p in err["loc"] if not (isinstance(p, str) and p.startswith("function-"))))
    typ = err["type"]
    got = err.get("input")
    if typ in ("union_tag_invalid", "union_tag_not_found"):
        what, types = ("learned component", LEARNED_TYPES) if loc[:1] == ("learned",) else \
            ("estimator", ESTIMATOR_TYPES) if loc[:1] == ("estimator",) else ("controller", CONTROLLER_TYPES)
        kinds = ", ".join(types)
        if typ == "union_tag_not_found":
            return SpecError(f"missing the {what} type; one of {kinds}", smap.locate(loc), dotted(loc),
                             hint=f"add 'type: {types[0]}' (or {', '.join(types[1:])})")
        bad = err.get("ctx", {}).get("tag")
        return SpecError(f"unknown {what} type '{bad}'; expected one of {kinds}",
                         smap.locate(loc + ("type",)), dotted(loc + ("type",)),
                         hint=suggest(str(bad), types))
    if typ == "extra_forbidden":
        key = loc[-1]
        allowed = _fields_at(Spec, loc[:-1], tag)
        hint = suggest(str(key), allowed)
        return SpecError(f"unknown key '{key}'", smap.locate(loc, key=True), dotted(loc),
                         hint=hint or f"allowed here: {', '.join(allowed) or 'nothing'}")
    if typ == "missing":
        return SpecError(f"missing required key '{loc[-1]}'", smap.locate(loc[:-1]), dotted(loc[:-1]),
                         hint=f"add '{loc[-1]}:' here")
    if typ == "literal_error":
        expected = err.get("ctx", {}).get("expected", "")
        return SpecError(f"expected {expected}, got {_got(got)}", smap.locate(loc), dotted(loc))
    if typ in _TYPE_WORDS:
        shown = _got(got) if not isinstance(got, (dict, list)) else ("a mapping" if isinstance(got, dict)
                                                                    else "a list")
        words = err.get("words", [_TYPE_WORDS[typ]])
        expected = words[0] if len(words) == 1 else ", ".join(words[:-1]) + " or " + words[-1]
        hint = f"a solver's own setting is one key: '{loc[-1]}.<name>: value'" \
            if len(loc) > 1 and loc[-2] == "options" and isinstance(got, dict) else None
        return SpecError(f"expected {expected}, got {shown}", smap.locate(loc), dotted(loc), hint=hint)
    if typ == "solver_option":
        key = err["ctx"]["option"]
        where = loc + (key,)
        return SpecError(err["ctx"]["message"], smap.locate(where, key=True), dotted(where),
                         hint="remove it" if "may not" in err["ctx"]["message"] else None)
    if typ == "too_short":
        n = err.get("ctx", {}).get("min_length", 1)
        return SpecError(f"expected at least {n} item{'s' if n != 1 else ''}, got {len(got) if got else 'none'}",
                         smap.locate(loc), dotted(loc))
    if typ in ("greater_than", "greater_than_equal", "less_than", "less_than_equal", "string_pattern_mismatch",
               "string_too_long"):
        return SpecError(f"{err['msg'].lower()}, got {_got(got)}", smap.locate(loc), dotted(loc))
    msg = err["msg"]
    for prefix in ("Value error, ", "Assertion failed, "):
        msg = msg.removeprefix(prefix)
    return SpecError(msg, smap.locate(loc), dotted(loc))


def parse_spec(data: Any, smap: SourceMap) -> Spec:
    """Validate loaded data against the spec models; all errors are SpecErrors with file:line:column."""
    if not isinstance(data, dict):
        raise SpecError("a spec is a mapping of sections (hilo, name, model, ...)", smap.locate(()),
                        hint="start the file with 'hilo: 1'")
    if "hilo" not in data:
        raise SpecError("missing the format version", Location(smap.file, 1, 1), hint="start the file with 'hilo: 1'")
    if data["hilo"] != FORMAT_VERSION or isinstance(data["hilo"], bool):
        raise SpecError(f"unknown format version {data['hilo']!r}; this hilo reads version {FORMAT_VERSION}",
                        smap.locate(("hilo",)), "hilo", hint="write 'hilo: 1'")
    try:
        return Spec.model_validate(data)
    except ValidationError as e:
        errors, seen = [], set()
        for err in _merge_unions(e.errors(include_url=False)):
            one = _one(err, smap, _tag_at(data, _user_loc(tuple(err["loc"]))))
            if one.format() not in seen:  # the same problem reached through two members of a union
                seen.add(one.format())
                errors.append(one)
        errors.sort(key=lambda x: ((x.location.line or 0), (x.location.column or 0)) if x.location else (0, 0))
        raise (errors[0] if len(errors) == 1 else SpecErrors(errors)) from None
