"""A learned law evaluated by its generated C (embedded/network.py: the forward pass `hilo codegen` writes,
compiled with the system compiler and called through ctypes) in the host's closed loop: the code a board runs,
as the learned controller's solver 'generated'. Scored like the law itself, by its teacher."""

from __future__ import annotations

import time

import numpy as np

from hilo_cli.control.base import Problem, SolveInfo
from hilo_cli.control.learned import LearnedLaw, _law
from hilo_cli.embedded.binding import STATUS, CSolver, build_library
from hilo_cli.embedded.c_project import render_law_project
from hilo_cli.embedded.codegen import solver_name, source_text
from hilo_cli.embedded.network import LawNetwork, fold, render_law
from hilo_cli.errors import SpecError, dotted
from hilo_cli.learning.components import from_onnx


def check_law(problem: Problem):
    """The law's component and the indices of its inputs in the state, when hilo generates C for it: a network
    trained by hilo, of the states only (a board is sent x, not t); SpecErrors located otherwise."""
    comp, index = _law(problem)
    law, smap = problem.spec.controller.law, problem.smap
    if comp.type != "ann":
        where = ("learned", law, "type")
        raise SpecError(f"hilo generates C for networks (type ann); the law '{law}' is a {comp.type}",
                        smap.locate(where), dotted(where), hint="learn the law with type: ann, or use solver casadi")
    if from_onnx(comp):
        where = ("learned", law, "onnx")
        raise SpecError(f"hilo generates C for the networks it trains (layers and activation of the spec); the law "
                        f"'{law}' is read from an ONNX file, whose graph it does not map to C", smap.locate(where),
                        dotted(where), hint="train the law with hilo (teacher:, data: or generate:), or evaluate "
                                            "it with solver casadi")
    if "t" in comp.inputs:
        where = ("learned", law, "inputs")
        raise SpecError(f"the generated law is given the state only (a board is sent x, not t); 't' is an input "
                        f"of the law '{law}'", smap.locate(where), dotted(where),
                        hint="leave t out of the law's inputs, or evaluate it with solver casadi")
    return comp, index


def law_network(problem: Problem) -> LawNetwork:
    """The trained law as embedded/network.py takes it (weights with the scalers folded in, its inputs' indices
    in the state, the input bounds, the projection)."""
    comp, index = check_law(problem)
    c = problem.spec.controller
    got = problem.trained.get(c.law)
    if got is None:
        raise SpecError(f"the law '{c.law}' is not trained yet", problem.smap.locate(("controller", "law")),
                        "controller.law", hint="hilo run and hilo train train it")
    W, b, acts = fold(got.arrays)
    lb, ub = problem.model.bounds["u"]
    return LawNetwork(W, b, acts, index, problem.model.nx, np.asarray(lb, float), np.asarray(ub, float), c.project)


class GeneratedLaw(LearnedLaw):
    # hil.json's comparison of the board's loop: its section, the key of the reference's cost, the plot label
    HIL_REFERENCE = ("vs_host_law", "host_closed_loop_cost", "the law on the host (CasADi)")

    def __init__(self, problem: Problem):
        net = law_network(problem)
        name, precision = solver_name(problem.spec), problem.spec.codegen.precision
        files = render_law(net, name, source_text(problem.spec.name, problem.sha256), precision)
        self.solver = CSolver(build_library(files, name), name, net.nx, net.widths[-1], precision)
        self.nu = net.widths[-1]

    @classmethod
    def from_problem(cls, problem: Problem) -> "GeneratedLaw":
        return cls(problem)

    @classmethod
    def check(cls, problem: Problem) -> None:
        """The law's checks, and what C generation needs of it (nothing rendered or compiled)."""
        super().check(problem)
        check_law(problem)

    @classmethod
    def project(cls, problem: Problem) -> tuple[str, dict[str, str], str]:
        """The C name, the files of `hilo codegen` (embedded/c_project.py) and what they compute."""
        net, name, cg = law_network(problem), solver_name(problem.spec), problem.spec.codegen
        files = render_law_project(net, name, source_text(problem.spec.name, problem.sha256), cg.precision)
        widths = "-".join(str(w) for w in net.widths)
        return name, files, f"a {widths} network's forward pass, {cg.precision}"

    @classmethod
    def board_set_point(cls, problem: Problem) -> tuple[np.ndarray, np.ndarray]:
        """A law is given the state itself and answers the input itself."""
        return np.zeros(problem.model.nx), np.zeros(problem.model.nu)

    @classmethod
    def reference_controller(cls, problem: Problem):
        """The law's CasADi expression (double), as `hilo run` evaluates it by default."""
        return LearnedLaw.from_problem(problem)

    def host_input(self, dx: np.ndarray) -> np.ndarray:
        """The input the host build of the generated law gives at the state dx."""
        return self.solver.solve(dx)[0]

    def solve(self, x, t: float = 0.0, z0=None):
        start = time.perf_counter()
        u, status, iters = self.solver.solve(np.asarray(x, dtype=float).ravel())
        elapsed = time.perf_counter() - start
        return u, SolveInfo(status == 0, STATUS.get(status, f"status {status}"), iters, elapsed, float("nan"))
