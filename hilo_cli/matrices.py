"""Matrix values of a spec (lists, 'diag(...)', files) to numpy arrays of checked shape; safe data paths."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

from hilo_cli.errors import SpecError, dotted
from hilo_cli.loader import SourceMap

_FUNC = re.compile(r"^\s*(diag|eye|zeros)\s*\((.*)\)\s*$")


def safe_path(name: str, base_dir: Path, smap: SourceMap, path: tuple, allow_outside: bool = False) -> Path:
    """Resolve a data path relative to the spec's folder; it may not leave that folder."""
    loc = smap.locate(path)
    where = dotted(path)
    p = Path(name)
    if p.is_absolute() and not allow_outside:
        raise SpecError(f"'{name}' is an absolute path; data paths are relative to the spec's folder", loc, where,
                        hint="put the file next to the spec (or in a folder below it)")
    full = (base_dir / p).resolve()
    if not allow_outside:
        try:
            full.relative_to(base_dir.resolve())
        except ValueError:
            raise SpecError(f"'{name}' points outside the spec's folder", loc, where,
                            hint="a spec may only read files in its own folder and below") from None
    if not full.is_file():
        raise SpecError(f"data file '{name}' not found (looked for {full})", loc, where,
                        hint="check the name; paths are relative to the spec file")
    return full


def read_csv_matrix(full: Path, smap: SourceMap, path: tuple) -> np.ndarray:
    loc = smap.locate(path)
    try:
        text = full.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise SpecError(f"cannot read '{full.name}': {e}", loc) from None
    rows = []
    for i, line in enumerate(text.splitlines(), 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        try:
            rows.append([float(c) for c in line.split(",")])
        except ValueError:
            raise SpecError(f"{full.name}:{i}: a matrix file holds numbers separated by commas", loc) from None
    if not rows or len({len(r) for r in rows}) != 1:
        raise SpecError(f"{full.name}: rows must all have the same, non-zero number of columns", loc)
    arr = np.array(rows, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise SpecError(f"{full.name}: the matrix holds NaN or infinite values", loc)
    return arr


def to_array(raw: Any, smap: SourceMap, path: tuple, base_dir: Path) -> np.ndarray:
    """A 0-d, 1-d or 2-d array, exactly as written (no shape interpretation yet)."""
    if isinstance(raw, dict):
        return read_csv_matrix(safe_path(raw["file"], base_dir, smap, path + ("file",)), smap, path)
    if isinstance(raw, str):
        m = _FUNC.match(raw)
        args = [float(a) for a in m.group(2).split(",")]
        if m.group(1) == "diag":
            return np.diag(args)
        if m.group(1) == "eye":
            if len(args) != 1:
                raise SpecError("eye(n) takes one size", smap.locate(path), dotted(path))
            return np.eye(int(args[0]))
        if len(args) != 2:
            raise SpecError("zeros(n, m) takes two sizes", smap.locate(path), dotted(path))
        return np.zeros((int(args[0]), int(args[1])))
    return np.array(raw, dtype=float)


def model_matrix(raw: Any, shape: tuple[int, int], what: str, smap: SourceMap, path: tuple,
                 base_dir: Path) -> np.ndarray:
    """A model matrix (A, B, C, D) of the given shape; a flat list is a row or a column where that fits."""
    arr = to_array(raw, smap, path, base_dir)
    if arr.ndim == 0:
        arr = arr.reshape(1, 1)
    elif arr.ndim == 1:
        if shape[0] == 1 and arr.size == shape[1]:
            arr = arr.reshape(1, -1)
        elif shape[1] == 1 and arr.size == shape[0]:
            arr = arr.reshape(-1, 1)
        else:
            arr = arr.reshape(1, -1)
    if arr.shape != shape:
        raise SpecError(f"{what} must be {shape[0]}x{shape[1]}, got {arr.shape[0]}x{arr.shape[1]}",
                        smap.locate(path), dotted(path), hint=_shape_hint(what))
    return arr


def _shape_hint(what: str) -> str:
    return {"A": "A is n_states by n_states", "B": "B is n_states by n_inputs",
            "C": "C is n_outputs by n_states", "D": "D is n_outputs by n_inputs"}.get(what[:1], "")


def weight_matrix(raw: Any, n: int, smap: SourceMap, path: tuple, base_dir: Path) -> np.ndarray:
    """A weight over n variables: a number (times identity), a list (the diagonal) or an n-by-n matrix."""
    arr = to_array(raw, smap, path, base_dir)
    if arr.ndim == 0:
        arr = float(arr) * np.eye(n)
    elif arr.ndim == 1:
        if arr.size != n:
            raise SpecError(f"a diagonal weight over {n} variable{'s' if n > 1 else ''} needs {n} "
                            f"entr{'ies' if n > 1 else 'y'}, got {arr.size}", smap.locate(path), dotted(path))
        arr = np.diag(arr)
    if arr.shape != (n, n):
        raise SpecError(f"the weight must be {n}x{n}, got {arr.shape[0]}x{arr.shape[1]}", smap.locate(path), dotted(path))
    if not np.allclose(arr, arr.T):
        raise SpecError("a weight matrix must be symmetric", smap.locate(path), dotted(path))
    if np.min(np.linalg.eigvalsh(arr)) < -1e-12:
        raise SpecError("a weight matrix must be positive semidefinite", smap.locate(path), dotted(path),
                        hint="negative weights reward deviation from the reference")
    return arr
