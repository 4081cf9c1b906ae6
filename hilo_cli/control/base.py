"""What every controller is: ``solve(x, t, z) -> (u, SolveInfo)``; and the registry of controller kinds
that prepares, builds, checks and scores a spec's controller, so no code switches on the controller's type.

A kind is a ControllerKind subclass registered under a spec's controller type ('lqr') or under type and
solver ('lmpc.generated': a backend that replaces the type's default for that solver), as the class or as
"module:Class" (imported on first use, so a spec loads only the controller it names). It offers

    prepare(spec, smap, model, files, functions)   at load: the controller's model and objective
    from_problem(problem) -> Controller     the controller of a loaded problem, ready to solve
    check(problem)                          raises every SpecError that from_problem would, and builds
                                            nothing it need not (nothing is compiled)
    stage_costs(problem, res) -> array      its own stage cost along a closed loop, per step
    constraint_violation(problem, res)      the worst violation of its own hard constraints along a loop
    sizes(problem) -> [Size]                what it would set up, for the limits of loop/limits.py
"""

from __future__ import annotations

import abc
import importlib
import re
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np


@dataclass
class SolveInfo:
    success: bool
    status: str
    iterations: int
    solve_time: float  # seconds, wall clock around the solver call alone (no Python around it)
    cost: float
    dt: float | None = None  # the interval the plant should run for, when the controller chose it
    extra: dict = field(default_factory=dict)  # controller-internal values to record (path variable, slacks)
    mode: str = ""  # the solver mode that gave this step (NMPC's, e.g. 'sqpmethod compiled (...)')
    fallback: bool = False  # the step's first solver (mode) failed and IPOPT solved it from the same start


@dataclass(frozen=True)
class Size:
    """A size a spec implies (loop/limits.py holds it against its limit)."""

    what: str
    amount: int
    limit: int
    path: tuple  # the spec value that makes it big


class Controller(Protocol):
    def solve(self, x: np.ndarray, t: float = 0.0, z0: np.ndarray | None = None) -> tuple[np.ndarray, SolveInfo]:
        ...


class Problem(Protocol):
    """What the controller kinds read of a loaded problem (loop.problem.Problem)."""

    spec: Any
    smap: Any
    model: Any  # the plant's DynamicModel
    controller_model: Any  # NMPC's model: the plant's, with a path variable if any
    objective: Any  # NMPC's ControlObjective, else None
    files: Any  # the DataFiles of the spec
    functions: Any  # the FunctionTable its equation strings may call
    sha256: str


class ControllerKind(abc.ABC):
    """A kind must say how it is built and what its stage cost is; by default it has no model or objective of
    its own, its check is to build the controller, and it has no constraints beyond the model's bounds."""

    @classmethod
    def prepare(cls, spec, smap, model, files, functions):
        return model, None

    @classmethod
    @abc.abstractmethod
    def from_problem(cls, problem: Problem) -> Controller:
        """The controller of a loaded problem, ready to solve."""

    @classmethod
    def check(cls, problem: Problem) -> None:
        cls.from_problem(problem)

    @classmethod
    @abc.abstractmethod
    def stage_costs(cls, problem: Problem, res) -> np.ndarray:
        """Its own stage cost along the closed loop ``res``, per step."""

    @classmethod
    def sizes(cls, problem: Problem) -> list[Size]:
        """What it would set up, estimated from the loaded problem before anything is built."""
        return []

    @classmethod
    def constraint_violation(cls, problem: Problem, res) -> float:
        """The worst violation of the controller's own hard constraints along a closed loop (beyond bounds)."""
        return 0.0


_KINDS: dict[str, type | str] = {
    "nmpc": "hilo_cli.control.nmpc:NMPC",
    "lmpc": "hilo_cli.control.lmpc:LinearMPC",
    "lmpc.generated": "hilo_cli.control.generated:GeneratedMPC",
    "lmpc.auto": "hilo_cli.control.lmpc_auto:AutoLinearMPC",
    "lqr": "hilo_cli.control.lqr:LQRController",
    "pid": "hilo_cli.control.pid:PIDController",
    "learned": "hilo_cli.control.learned:LearnedLaw",
    "learned.generated": "hilo_cli.control.generated_law:GeneratedLaw",
}


def register(name: str, kind: type | str) -> None:
    """Adds the kind of controller spec ``name`` ('type' or 'type.solver'): a class or "module:Class"."""
    if name in _KINDS:
        raise ValueError(f"a controller kind '{name}' is registered already")
    _KINDS[name] = kind


def _kind(name: str) -> type:
    kind = _KINDS[name]
    if isinstance(kind, str):
        module, _, attr = kind.partition(":")
        kind = _KINDS[name] = getattr(importlib.import_module(module), attr)
    return kind


def kind_of(ctrl) -> type:
    """The registered kind of a controller spec: its type with its solver's name if such a backend is
    registered, else its type."""
    solver = getattr(getattr(ctrl, "solver", None), "name", None)
    key = f"{ctrl.type}.{solver}"
    return _kind(key if key in _KINDS else ctrl.type)


def generated_kind(ctrl) -> type | None:
    """The kind that runs a controller spec's generated C (registered as 'type.generated'), whatever solver
    the spec names, or None when there is none: what hilo codegen and hilo hil work on. Such a kind also
    offers project(problem) -> (C name, files, what), board_set_point(problem) -> (x_ref, u_ref) (the board
    gets x - x_ref and answers u - u_ref), reference_controller(problem) (the host's own controller the board's
    loop is compared with), HIL_REFERENCE (its names in hil.json) and, built, host_input(dx) -> u."""
    key = f"{ctrl.type}.generated"
    return _kind(key) if key in _KINDS else None


def build_controller(problem: Problem) -> Controller | None:
    c = problem.spec.controller
    return None if c is None else kind_of(c).from_problem(problem)


def check_controller(problem: Problem) -> None:
    c = problem.spec.controller
    if c is not None:
        kind_of(c).check(problem)


def path_constraint_violation(problem: Problem, res) -> float:
    """The worst violation of the controller's own hard constraints along the closed loop ``res``."""
    c = problem.spec.controller
    return 0.0 if c is None or res.steps == 0 else kind_of(c).constraint_violation(problem, res)


def solver_message(err: Exception) -> str:
    """What a CasADi exception says went wrong, without its source locations: 'Unknown option: x', 'No such
    IPOPT option: x', 'type mismatch' (at most 300 characters)."""
    lines = [ln.strip() for ln in str(err).splitlines() if ln.strip()]
    if not lines:
        return type(err).__name__
    located = [i for i, ln in enumerate(lines) if re.search(r"\.(?:cpp|hpp|h):\d+:", ln)]
    if located and "Assertion" not in lines[located[-1]]:
        text = re.sub(r"^.*?\.(?:cpp|hpp|h):\d+:\s*", "", lines[located[-1]])
    else:
        text = lines[-1]
    return text[:300]


def stage_costs(problem: Problem, res) -> np.ndarray:
    """The controller's own stage cost along the closed loop ``res`` (a loop.closed_loop.LoopResult), per
    step; zeros without a controller."""
    c = problem.spec.controller
    if c is None or res.steps == 0:
        return np.zeros(res.steps)
    return kind_of(c).stage_costs(problem, res)
