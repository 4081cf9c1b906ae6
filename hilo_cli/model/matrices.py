"""Matrix values of a spec (numbers, lists, 'diag(...)', data files) to numpy arrays of checked shape."""

from __future__ import annotations

from typing import Any

import numpy as np

from hilo_cli.errors import SpecError, dotted
from hilo_cli.load.data_files import DataFiles
from hilo_cli.load.source_map import SourceMap
from hilo_cli.spec.base import matrix_call


def to_array(raw: Any, smap: SourceMap, path: tuple, files: DataFiles) -> np.ndarray:
    """A 0-d, 1-d or 2-d array, exactly as written (no shape interpretation yet); a file's matrix is 2-d."""
    if isinstance(raw, dict):
        return files.matrix(path)
    if isinstance(raw, str):
        name, args = matrix_call(raw)  # the spec validated the call
        if name == "diag":
            return np.diag(args)
        if name == "eye":
            if len(args) != 1:
                raise SpecError("eye(n) takes one size", smap.locate(path), dotted(path))
            return np.eye(int(args[0]))
        if len(args) != 2:
            raise SpecError("zeros(n, m) takes two sizes", smap.locate(path), dotted(path))
        return np.zeros((int(args[0]), int(args[1])))
    return np.array(raw, dtype=float)


def model_matrix(raw: Any, shape: tuple[int, int], what: str, smap: SourceMap, path: tuple,
                 files: DataFiles) -> np.ndarray:
    """A model matrix (A, B, C, D) of the given shape; a flat list is a row or a column where that fits."""
    arr = to_array(raw, smap, path, files)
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


def weight_matrix(raw: Any, n: int, smap: SourceMap, path: tuple, files: DataFiles, what: str = "weight") -> np.ndarray:
    """A weight (or a covariance: ``what``) over n variables: a number (times identity), a list (the diagonal)
    or an n-by-n matrix."""
    arr = to_array(raw, smap, path, files)
    if arr.ndim == 0:
        arr = float(arr) * np.eye(n)
    elif arr.ndim == 1:
        if arr.size != n:
            raise SpecError(f"a diagonal {what} over {n} variable{'s' if n > 1 else ''} needs {n} "
                            f"entr{'ies' if n > 1 else 'y'}, got {arr.size}", smap.locate(path), dotted(path))
        arr = np.diag(arr)
    if arr.shape != (n, n):
        raise SpecError(f"the {what} must be {n}x{n}, got {arr.shape[0]}x{arr.shape[1]}", smap.locate(path),
                        dotted(path))
    if not np.allclose(arr, arr.T):
        raise SpecError(f"a {what} matrix must be symmetric", smap.locate(path), dotted(path))
    if np.min(np.linalg.eigvalsh(arr)) < -1e-12:
        raise SpecError(f"a {what} matrix must be positive semidefinite", smap.locate(path), dotted(path),
                        hint="negative weights reward deviation from the reference" if what == "weight" else
                        "a variance is >= 0, and a covariance at most the product of the standard deviations")
    return arr
