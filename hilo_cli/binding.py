"""Python binding to the generated C solver: compiled with the system compiler into a shared library (cached by
a hash of its source, like compiled NMPC steps) and called through ctypes. GeneratedMPC is the controller of
an lmpc spec whose solver is `generated`: the same code that runs on the board, in the host's closed loop."""

from __future__ import annotations

import ctypes
import hashlib
import os
import subprocess
import time
from pathlib import Path

import numpy as np

from hilo_cli.compiled import c_compiler, cache_dir
from hilo_cli.nmpc import SolveInfo

STATUS = {0: "solved", 1: "iteration limit", 2: "infeasible"}
STRICT = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"]


def build_library(files: dict[str, str], name: str, extra_flags: tuple[str, ...] = ()) -> Path:
    """Compiles <name>.c of the rendered files into a shared library; returns its path (cached)."""
    source = files[f"{name}.c"]
    header = files[f"{name}.h"]
    digest = hashlib.sha256((source + header + " ".join(extra_flags)).encode()).hexdigest()[:24]
    folder = cache_dir() / "codegen" / digest
    lib = folder / f"lib{name}.so"
    if not lib.exists():
        folder.mkdir(parents=True, exist_ok=True)
        (folder / f"{name}.c").write_text(source)
        (folder / f"{name}.h").write_text(header)
        part = folder / f"lib{name}.{os.getpid()}.so"
        run = subprocess.run([c_compiler(), *STRICT, "-O2", "-fPIC", "-shared", *extra_flags, str(folder / f"{name}.c"),
                              "-o", str(part)], capture_output=True, text=True)
        if run.returncode != 0:
            raise RuntimeError(f"compiling the generated solver failed:\n{run.stderr[-2000:]}")
        os.replace(part, lib)
    return lib


class CSolver:
    """One loaded generated solver: init(), solve(x) -> (U, status, iterations)."""

    def __init__(self, lib: Path, name: str, nx: int, nv: int, precision: str):
        self.so = ctypes.CDLL(str(lib))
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


def load_generated(qp, name: str, settings, spec: str = "spec") -> CSolver:
    from hilo_cli.codegen import render

    files = render(qp, name, spec, settings.precision, settings)
    return CSolver(build_library(files, name), name, qp.F.shape[1], qp.H.shape[0], settings.precision)


class GeneratedMPC:
    """Linear MPC solved by the generated C code (the spec's codegen section) in the host's closed loop."""

    def __init__(self, problem):
        from hilo_cli.c_project import c_name, settings_from_spec
        from hilo_cli.condensing import condense_linear_mpc
        from hilo_cli.lmpc import LinearMPC

        c = problem.spec.controller
        self.mpc = LinearMPC(c, problem.model, problem.smap, problem.base_dir)
        self.qp = condense_linear_mpc(self.mpc, problem.model)
        cg = problem.spec.codegen
        self.settings = settings_from_spec(cg)
        self.solver = load_generated(self.qp, cg.name or c_name(problem.spec.name), self.settings)
        self.solver.init()
        self.nu = problem.model.nu
        self.last_U = np.zeros(self.qp.H.shape[0])
        self.last_x = np.zeros(self.qp.F.shape[1])

    def solve(self, x: np.ndarray, t: float = 0.0, z0=None) -> tuple[np.ndarray, SolveInfo]:
        dx = np.asarray(x, float) - self.mpc.xr
        start = time.perf_counter()
        U, status, iters = self.solver.solve(dx)
        elapsed = time.perf_counter() - start
        self.last_U, self.last_x = U, dx
        u = U[:self.nu] + self.mpc.ur
        return u, SolveInfo(status == 0, STATUS.get(status, f"status {status}"), iters, elapsed,
                            self.qp.cost(U, dx))

    def predicted_inputs(self) -> np.ndarray:
        return self.last_U.reshape(-1, self.nu) + self.mpc.ur

    def predicted_states(self) -> np.ndarray:
        return self.qp.states(self.last_U, self.last_x) + self.mpc.xr
