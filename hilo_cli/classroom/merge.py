"""A submission laid over the assignment's spec: the student may set the open keys (each replaces the base's
value there as a whole) and may repeat any fixed value as it is (a copy of the whole base spec is a valid
submission); anything else that differs from the base, or is not in it, is refused by its key path, at its line
and column. The merged spec keeps its positions: a value under an open key that the submission sets is located in
the submission, everything else in the assignment's spec."""

from __future__ import annotations

import math
from typing import Any

from hilo_cli.errors import Location, SpecError, SpecErrors, dotted
from hilo_cli.load.source_map import PathT, SourceMap

ALWAYS_OPEN = (("name",), ("description",))  # harmless keys every submission may set
_MISSING = object()


def parse_open(key: str) -> PathT:
    """'controller.stage_cost' -> ('controller', 'stage_cost'); ValueError for what is not a dotted key path."""
    parts = tuple(key.split("."))
    if not key or any(not p or not (p.replace("_", "a").replace("-", "a").isalnum()) for p in parts):
        raise ValueError(f"'{key}' is not a key path such as controller.stage_cost (names and dots only)")
    return parts


def is_open(path: PathT, open_paths) -> bool:
    return any(path[:len(o)] == o for o in tuple(open_paths) + ALWAYS_OPEN)


def _above_open(path: PathT, open_paths) -> bool:
    return any(len(o) > len(path) and o[:len(path)] == path for o in open_paths)


class PrefixedMap(SourceMap):
    """The positions of a spec that lies inside another file, under ``prefix`` (an assignment's inline spec)."""

    def __init__(self, inner: SourceMap, prefix: PathT):
        self.__dict__.update(inner.__dict__)
        self._inner, self._prefix = inner, tuple(prefix)

    def locate(self, path: PathT, offset: int | None = None, value: str | None = None,
               key: bool = False) -> Location:
        return self._inner.locate(self._prefix + tuple(path), offset, value, key)


class MergedMap(SourceMap):
    """Where each value of a merged spec came from: the submission for what it set under an open key, the
    assignment's spec for the rest."""

    def __init__(self, base: SourceMap, submission: SourceMap, open_paths):
        self.__dict__.update(submission.__dict__)
        self._base, self._sub, self._open = base, submission, tuple(open_paths)

    def _from_submission(self, path: PathT) -> bool:
        for o in self._open + ALWAYS_OPEN:
            if path[:len(o)] == o:
                return o in self._sub.values
        return False

    def locate(self, path: PathT, offset: int | None = None, value: str | None = None,
               key: bool = False) -> Location:
        path = tuple(path)
        inner = self._sub if self._from_submission(path) else self._base
        return inner.locate(path, offset, value, key)


def _same(a: Any, b: Any) -> bool:
    """Equal as data: numbers by value (1 and 1.0 alike, NaN like NaN), never a boolean like a number."""
    if isinstance(a, bool) or isinstance(b, bool):
        return type(a) is type(b) and a == b
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return a == b or (isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return type(a) is type(b) and a == b


def _differences(base: Any, sub: Any, path: PathT) -> list[PathT]:
    """The deepest paths at which ``sub`` sets something that ``base`` does not hold (keys it leaves out are
    taken from the base)."""
    if base is _MISSING:
        return [path]
    if isinstance(base, dict) and isinstance(sub, dict):
        out: list[PathT] = []
        for k, v in sub.items():
            out += _differences(base.get(k, _MISSING), v, path + (k,))
        return out
    if isinstance(base, list) and isinstance(sub, list) and len(base) == len(sub):
        return [p for i, (b, s) in enumerate(zip(base, sub)) for p in _differences(b, s, path + (i,))]
    return [] if _same(base, sub) else [path]


def _shown(open_paths) -> str:
    return ", ".join(dotted(o) for o in open_paths) or "nothing but name and description"


def check_mapping(sub: Any, sub_map: SourceMap, open_paths) -> None:
    """SpecError unless the submission is a mapping (of spec keys)."""
    if not isinstance(sub, dict):
        raise SpecError("a submission is a mapping of spec keys (controller: ..., ...)", sub_map.locate(()),
                        hint=f"the assignment lets you set {_shown(open_paths)}")


def merge_submission(base: Any, base_map: SourceMap, sub: Any, sub_map: SourceMap,
                     open_paths) -> tuple[dict, MergedMap]:
    """The spec data of ``sub`` over ``base`` and its map; SpecError(s) at every fixed key the submission
    changes, by key path and position."""
    open_paths = tuple(open_paths)
    check_mapping(sub, sub_map, open_paths)
    shown = _shown(open_paths)
    refused: list[PathT] = []

    def walk(b: Any, s: Any, path: PathT) -> Any:
        if is_open(path, open_paths):
            return s
        if not _above_open(path, open_paths):
            refused.extend(_differences(b, s, path))
            return b
        if not isinstance(s, dict):
            refused.append(path)
            return b
        out = dict(b) if isinstance(b, dict) else {}
        for k, v in s.items():
            out[k] = walk(out.get(k, _MISSING), v, path + (k,))
        return out

    merged = walk(base, sub, ())
    if refused:
        errors = [SpecError("fixed by the assignment", sub_map.locate(p, key=True), dotted(p),
                            hint=f"a submission may set only {shown}; leave the rest out or as the assignment "
                                 "has it") for p in refused]
        errors.sort(key=lambda e: (e.location.line or 0, e.location.column or 0))
        raise errors[0] if len(errors) == 1 else SpecErrors(errors)
    return merged, MergedMap(base_map, sub_map, open_paths)
