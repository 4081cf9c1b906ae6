"""Python binding to a generated C solver: compiled with the system compiler into a shared library (the
compile cache of toolchain.py) and called through ctypes: the same code that runs on the board."""

from __future__ import annotations

import ctypes
import os
import tempfile
from pathlib import Path

import numpy as np

from hilo_cli.embedded.codegen import Settings, render
from hilo_cli.embedded.toolchain import STRICT, compile_library

STATUS = {0: "solved", 1: "iteration limit", 2: "infeasible", 3: "not finite"}


def build_library(files: dict[str, str], name: str) -> Path:
    """The shared library of <name>.c of the rendered files (cached)."""
    sources = {f"{name}.c": files[f"{name}.c"], f"{name}.h": files[f"{name}.h"]}
    return compile_library(sources, f"{name}.c", f"lib{name}.so", (*STRICT, "-O2"))


def private_copy(lib: Path) -> ctypes.CDLL:
    """The library loaded from a copy of its own: the generated solver keeps its warm start in static
    variables, and the same file loaded twice is one instance, so two solvers of one spec in one process (a
    suite, a comparison) would share it. The copy is unlinked once loaded."""
    fd, path = tempfile.mkstemp(prefix=lib.stem + "-", suffix=".so", dir=lib.parent)
    try:
        with os.fdopen(fd, "wb") as out:
            out.write(lib.read_bytes())
        return ctypes.CDLL(path)
    finally:
        os.unlink(path)


class CSolver:
    """One loaded generated solver, with a state of its own: init(), solve(x) -> (U, status, iterations)."""

    def __init__(self, lib: Path, name: str, nx: int, nv: int, precision: str):
        self.so = private_copy(lib)
        self.real = ctypes.c_double if precision == "double" else ctypes.c_float
        self._solve = self.so[f"{name}_solve"]
        self._solve.restype = ctypes.c_int
        self._iters = self.so[f"{name}_iterations"]
        self._iters.restype = ctypes.c_int
        self._init = self.so[f"{name}_init"]
        self.x = (self.real * nx)()
        self.u = (self.real * nv)()
        self.nx, self.nv = nx, nv

    def init(self) -> None:
        self._init()

    def solve(self, x) -> tuple[np.ndarray, int, int]:
        for i, v in enumerate(np.asarray(x, float).ravel()):
            self.x[i] = v
        status = self._solve(self.x, self.u)
        return np.array(self.u[:], dtype=float), int(status), int(self._iters())


def load_generated(qp, name: str, settings: Settings, source: str = "spec") -> CSolver:
    """The solver generated for the condensed QP ``qp``, compiled (or from the cache) and loaded."""
    files = render(qp, name, source, settings.precision, settings)
    return CSolver(build_library(files, name), name, qp.F.shape[1], qp.H.shape[0], settings.precision)
