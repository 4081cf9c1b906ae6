"""The assignment file: the base spec (a file beside it, or inline), the keys a student may set, the sandbox's
limits and the rubric. Read with hilo's own loader, so that every mistake in it is located at file:line:column;
the base spec is validated as any spec is."""

from __future__ import annotations

import os
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from hilo_cli.classroom.merge import PrefixedMap, parse_open
from hilo_cli.errors import Location, SpecError, SpecErrors, dotted, suggest
from hilo_cli.load.source_map import PathT, SourceMap
from hilo_cli.load.yaml_reader import load_bytes
from hilo_cli.spec import Spec, parse_spec
from hilo_cli.spec.files import data_refs

CRITERIA = ("closed_loop_cost", "max_constraint_violation", "solver_failures", "quadratic_cost", "tracking_error",
            "settling_time", "max_abs")
BOUNDS = ("below", "at_most", "above", "at_least")
_NEEDS_VAR = ("tracking_error", "settling_time", "max_abs")
_COMMON = {"criterion", "points", "name", "message", "hidden"} | set(BOUNDS)
_TAKES = {"closed_loop_cost": set(), "max_constraint_violation": set(), "solver_failures": set(),
          "quadratic_cost": {"weights", "refs"}, "tracking_error": {"var", "state", "ref", "metric"},
          "settling_time": {"var", "state", "ref", "within", "by"}, "max_abs": {"var", "state", "ref"}}


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=False)


class Limits(_Strict):
    """What one submission's run may use."""

    cpu_s: float = Field(60.0, gt=0, le=3600)
    wall_s: float = Field(120.0, gt=0, le=7200)
    memory_mb: int = Field(2048, ge=64, le=262144)  # below some 300 MB a run cannot even start (docs)
    file_mb: int = Field(100, ge=1, le=10000)


class Criterion(_Strict):
    """One line of the rubric."""

    criterion: Literal[CRITERIA]  # type: ignore[valid-type]
    points: float = Field(gt=0, le=1000)
    name: str | None = Field(None, pattern=r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$", max_length=60)
    below: float | None = None
    at_most: float | None = None
    above: float | None = None
    at_least: float | None = None
    var: str | None = None
    state: str | None = None  # the same as var
    ref: float | None = None
    metric: Literal["rms", "max", "final"] = "rms"
    within: float | None = Field(None, gt=0)
    by: float | None = None
    weights: dict[str, float] = Field(default_factory=dict)
    refs: dict[str, float] = Field(default_factory=dict)
    message: str | None = Field(None, max_length=2000)
    hidden: bool = False

    @property
    def target(self) -> str | None:
        return self.var or self.state

    @property
    def bound(self) -> tuple[str, float]:
        """The comparison and its number ('at_most' for settling_time's by)."""
        if self.criterion == "settling_time":
            return "at_most", float(self.by)
        return next((b, float(getattr(self, b))) for b in BOUNDS if getattr(self, b) is not None)

    @property
    def label(self) -> str:
        return self.name or (f"{self.criterion}_{self.target}" if self.target else self.criterion)


class _File(_Strict):
    name: str = Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$", max_length=100)
    title: str = ""
    spec: str | dict[str, Any]
    open: list[str] = Field(min_length=1)
    limits: Limits = Field(default_factory=Limits)
    rubric: list[Criterion] = Field(min_length=1)


@dataclass
class Assignment:
    """A loaded assignment; what a grading process needs of it (it is sent to worker processes as it is)."""

    path: Path
    name: str
    title: str
    open_keys: list[PathT]
    limits: Limits
    rubric: list[Criterion]
    base_text: str  # the text of the file that holds the base spec (the assignment itself for an inline spec)
    base_shown: str  # that file as messages name it
    base_prefix: PathT  # where the spec lies in that file: () or ('assignment', 'spec')
    base_json: bool
    data_files: dict[str, Path] = field(default_factory=dict)  # name as the spec writes it -> file to copy
    variables: list[str] = field(default_factory=list)  # states, inputs, algebraic variables and outputs

    @property
    def max_points(self) -> float:
        return sum(c.points for c in self.rubric)


def _located(e: ValidationError, smap: SourceMap, root: PathT) -> SpecError:
    errors = []
    for err in e.errors(include_url=False):
        loc = root + tuple(p for p in err["loc"] if not (isinstance(p, str) and p.startswith(("function-", "literal"))))
        typ, msg = err["type"], err["msg"].removeprefix("Value error, ")
        if typ == "extra_forbidden":
            errors.append(SpecError(f"unknown key '{loc[-1]}'", smap.locate(loc, key=True), dotted(loc)))
        elif typ == "missing":
            errors.append(SpecError(f"missing required key '{loc[-1]}'", smap.locate(loc[:-1]), dotted(loc[:-1]),
                                    hint=f"add '{loc[-1]}:' here"))
        else:
            errors.append(SpecError(msg[:1].lower() + msg[1:], smap.locate(loc), dotted(loc)))
    return errors[0] if len(errors) == 1 else SpecErrors(errors)


def _check_criterion(c: Criterion, where: PathT, smap: SourceMap, variables: list[str]) -> list[SpecError]:
    """What each criterion needs and refuses, beyond the types."""
    out = []

    def bad(msg: str, key: str | tuple | None = None, hint: str | None = None):
        p = where + (key if isinstance(key, tuple) else (key,) if key else ())
        out.append(SpecError(msg, smap.locate(p, key=key is not None), dotted(p), hint=hint))

    for key in sorted(c.model_fields_set - _COMMON - _TAKES[c.criterion]):
        bad(f"{c.criterion} takes no '{key}'", key, hint=f"it takes {', '.join(sorted(_TAKES[c.criterion]))}"
            if _TAKES[c.criterion] else "it takes a bound and points only")
    bounds = [b for b in BOUNDS if getattr(c, b) is not None]
    if c.criterion == "settling_time":
        if c.by is None or c.within is None:
            bad("settling_time needs 'within' (the band around the reference) and 'by' (the time)")
        if bounds:
            bad("settling_time is bounded by 'by', not by " + bounds[0], bounds[0])
    elif len(bounds) != 1:
        bad(f"{c.criterion} needs exactly one bound of {', '.join(BOUNDS)}"
            + (f", not {len(bounds)}" if bounds else ""))
    if c.criterion in _NEEDS_VAR and not c.target:
        bad(f"{c.criterion} needs 'var' (a column of trajectory.csv: a state, an input or an output)")
    if c.var and c.state:
        bad("give 'var' or 'state', not both", "state")
    if c.criterion == "quadratic_cost" and not c.weights:
        bad("quadratic_cost needs 'weights' ({name: weight, ...})")
    named = [(c.target, ("var" if c.var else "state",))] if c.target else []
    named += [(n, ("weights", n)) for n in c.weights] + [(n, ("refs", n)) for n in c.refs]
    for name, key in named:
        if variables and name not in variables:
            bad(f"'{name}' is not a state, input, algebraic variable or output of the spec", key,
                hint=suggest(name, variables) or f"one of {', '.join(variables)}")
        elif key[0] == "refs" and name not in c.weights:
            bad(f"a reference for '{name}', which has no weight", key, hint="add it to weights, or remove it")
    return out


def _check_open(keys: list[str], base: dict, smap: SourceMap) -> tuple[list[PathT], list[SpecError]]:
    paths, errors = [], []
    for i, key in enumerate(keys):
        where = ("assignment", "open", i)
        try:
            p = parse_open(key)
        except ValueError as e:
            errors.append(SpecError(str(e), smap.locate(where), dotted(where)))
            continue
        unknown = _unknown_part(p, base)
        if unknown is not None:
            part, allowed = unknown
            errors.append(SpecError(f"'{key}': a spec has no key '{part}' there", smap.locate(where), dotted(where),
                                    hint=suggest(part, allowed) or f"allowed there: {', '.join(allowed)}"))
        elif p[0] == "hilo":
            errors.append(SpecError("the format version cannot be open", smap.locate(where), dotted(where)))
        paths.append(p)
    return paths, errors


def _models_in(tp: Any) -> list[type[BaseModel]]:
    """The pydantic models a field's annotation allows (the members of a union, Annotated unwrapped)."""
    while typing.get_origin(tp) is typing.Annotated:
        tp = typing.get_args(tp)[0]
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        return [tp]
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        return [m for a in typing.get_args(tp) for m in _models_in(a)]
    return []


def _unknown_part(path: PathT, base: dict) -> tuple[str, list[str]] | None:
    """The first part of ``path`` that no spec has there, and the keys allowed there; None when every part is
    a key (or the path enters a mapping of names or a list, where hilo's own validation judges the rest). The
    member of a union (the controller's type) is the base's."""
    models: list[type[BaseModel]] = [Spec]
    data: Any = base
    for part in path:
        if not models:
            return None
        tag = data.get("type") if isinstance(data, dict) else None
        model = next((m for m in models if "type" in m.model_fields
                      and tag in typing.get_args(m.model_fields["type"].annotation)), models[0])
        if part not in model.model_fields:
            return part, list(model.model_fields)
        models = _models_in(model.model_fields[part].annotation)
        data = data.get(part) if isinstance(data, dict) else None
    return None


def _named_files(spec: Spec) -> list[str]:
    """The files the base spec names beside it: its data files, a plant's spec file, a teacher's spec file."""
    names = [r.name for r in data_refs(spec)]
    plant = spec.simulation.plant
    names += [plant.file] if plant is not None and hasattr(plant, "file") and isinstance(plant.file, str) else []
    names += [c.teacher.file for c in spec.learned.values() if getattr(c, "teacher", None) is not None
              and c.teacher.file is not None]
    return names


def _text(raw: bytes) -> str:
    return raw.decode("utf-8").replace("\r\n", "\n").replace("\r", "\n")  # as the loader reads it


def _base(a: _File, path: Path, raw: bytes, smap: SourceMap) -> tuple[Any, SourceMap, Path, str, PathT]:
    """The base spec's data and map, its file, the text of the file that holds it, and where in it."""
    where = ("assignment", "spec")
    if isinstance(a.spec, dict):
        return a.spec, PrefixedMap(smap, where), path, _text(raw), where
    full = Path(os.path.normpath(path.parent / a.spec))  # the teacher's file: it may lie above the assignment
    try:
        data, bmap, braw = load_bytes(full)
    except SpecError as e:
        if e.location is not None and e.location.file == str(full) and e.location.line is None:
            raise SpecError(f"the spec '{a.spec}': {e.message}", smap.locate(where), dotted(where),
                            hint=e.hint) from None
        raise
    return data, bmap, full, _text(braw), ()


def load_assignment(path: str | Path) -> Assignment:
    """Read, check and prepare an assignment; every problem with it is a located SpecError."""
    path = Path(path)
    top, smap, raw = load_bytes(path)
    if not isinstance(top, dict) or set(top) != {"assignment"}:
        raise SpecError("an assignment file holds one key, 'assignment:'", smap.locate(()),
                        hint="assignment: {name: ..., spec: base.yaml, open: [...], rubric: [...]}")
    try:
        a = _File.model_validate(top["assignment"])
    except ValidationError as e:
        raise _located(e, smap, ("assignment",)) from None
    data, bmap, bfile, text, prefix = _base(a, path, raw, smap)
    spec = parse_spec(data, bmap)
    opened, errors = _check_open(a.open, data, smap)
    m = spec.model
    variables = [] if m.linear is not None else \
        list(m.states) + list(m.inputs) + list(m.algebraic) + list(m.outputs)
    labels = [c.label for c in a.rubric]
    for i, c in enumerate(a.rubric):
        errors += _check_criterion(c, ("assignment", "rubric", i), smap, variables)
        if labels.index(c.label) < i:
            errors.append(SpecError(f"a second criterion named '{c.label}'", smap.locate(("assignment", "rubric", i)),
                                    hint="give each one its own 'name:' (the columns of the scores)"))
    if errors:
        errors.sort(key=lambda e: (e.location.line or 0) if e.location else 0)
        raise errors[0] if len(errors) == 1 else SpecErrors(errors)
    files = {name: bfile.parent / name for name in _named_files(spec)}
    for name, full in files.items():
        if not full.is_file():
            raise SpecError(f"the base spec's data file '{name}' is not there", Location(str(full)))
    return Assignment(path, a.name, a.title or a.name, opened, a.limits, a.rubric, text, str(bfile), prefix,
                      bfile.suffix.lower() == ".json", files, variables)
