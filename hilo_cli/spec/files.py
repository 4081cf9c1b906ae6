"""Every data file a validated spec names, found through the fields marked with DataField: matrices given as
{file: ...}, reference tables {table: ...}, the training data of learned components ({file: ...}) and the ONNX
files of networks (onnx: name.onnx, read as bytes). The loader reads them all once (load/data_files.py)."""

from __future__ import annotations

import typing
from typing import Any

from pydantic import BaseModel

from hilo_cli.load.data_files import DataRef
from hilo_cli.spec.base import DataField


def _data_kind(annotation: Any, metadata: list) -> str | None:
    for m in metadata:
        if isinstance(m, DataField):
            return m.kind
    if typing.get_origin(annotation) is typing.Annotated:
        args = typing.get_args(annotation)
        return _data_kind(args[0], list(args[1:]))
    for arg in typing.get_args(annotation):
        kind = _data_kind(arg, [])
        if kind is not None:
            return kind
    return None


def _refs_in_value(kind: str, value: Any, path: tuple) -> list[DataRef]:
    if kind == "matrix" and isinstance(value, dict):
        return [DataRef(path, "file", value["file"], "matrix", value.get("array"))]
    if kind == "dataset" and isinstance(value, BaseModel):  # training data of a learned component
        return [DataRef(path, "file", value.file, "table")]
    if kind == "binary" and isinstance(value, str):  # a file read as bytes (a network's ONNX graph)
        return [DataRef(path[:-1], path[-1], value, "binary")]
    if kind == "table":
        items = [(path + (i,), v) for i, v in enumerate(value)] if isinstance(value, list) else [(path, value)]
        return [DataRef(p, "table", v["table"], "table") for p, v in items if isinstance(v, dict)]
    return []


def data_refs(model: BaseModel, path: tuple = ()) -> list[DataRef]:
    """The files named anywhere inside ``model`` (a Spec, or a part of one at ``path``), in field order."""
    out: list[DataRef] = []
    for name, field in type(model).model_fields.items():
        value = getattr(model, name)
        here = path + (name,)
        kind = _data_kind(field.annotation, list(field.metadata))
        if kind is not None:
            out += _refs_in_value(kind, value, here)
        elif isinstance(value, BaseModel):
            out += data_refs(value, here)
        elif isinstance(value, list):
            out += [r for i, v in enumerate(value) if isinstance(v, BaseModel) for r in data_refs(v, here + (i,))]
        elif isinstance(value, dict):
            out += [r for k, v in value.items() if isinstance(v, BaseModel) for r in data_refs(v, here + (k,))]
    return out
