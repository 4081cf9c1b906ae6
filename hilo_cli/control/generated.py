"""Linear MPC solved by the generated C code (the spec's codegen section, compiled and called through
ctypes) in the host's closed loop: the code a board runs, as the lmpc solver 'generated'."""

from __future__ import annotations

import json
import time

import numpy as np

from hilo_cli.control.base import ControllerKind, Problem, Size, SolveInfo
from hilo_cli.control.condensing import condense_controller, condense_linear_mpc, refuse_soft_rates
from hilo_cli.control.linear_design import quadratic_stage_costs, rate_stage_costs, set_point
from hilo_cli.control.lmpc import LinearMPC, linear_mpc_data
from hilo_cli.embedded.binding import STATUS, load_generated
from hilo_cli.embedded.c_project import render_project
from hilo_cli.embedded.codegen import Settings, context, solver_name, source_text
from hilo_cli.embedded.footprint import Footprint, footprint, sizes_context
from hilo_cli.errors import SpecError


class GeneratedMPC(ControllerKind):
    # hil.json's comparison of the board's loop: its section, the key of the reference's cost, the plot label
    HIL_REFERENCE = ("vs_exact_mpc", "exact_closed_loop_cost", "exact MPC (host)")

    def __init__(self, problem: Problem, settings: Settings | None = None):
        """``settings``: the solver to generate (solver.name auto's host settings); default the spec's codegen
        section."""
        refuse_soft_rates(problem)
        self.data = linear_mpc_data(problem)
        self.xr, self.ur = self.data.xr, self.data.ur
        self.qp = condense_linear_mpc(self.data)
        self.settings = settings or Settings.from_spec(problem.spec.codegen)
        self.solver = load_generated(self.qp, solver_name(problem.spec), self.settings,
                                     source_text(problem.spec.name, problem.sha256))
        self.nu = problem.model.nu
        self.reset()

    def reset(self) -> None:
        """The solver's warm start cleared and its previous input (rate terms) back at model.u0."""
        self.solver.init()
        self.p = self.qp.p0.copy()  # what the C solver holds as u_prev, for the cost

    @classmethod
    def from_problem(cls, problem: Problem) -> "GeneratedMPC":
        return cls(problem)

    @classmethod
    def check(cls, problem: Problem, settings: Settings | None = None) -> None:
        """The generation-time data of the solver, without rendering or compiling anything."""
        refuse_soft_rates(problem)
        qp = condense_linear_mpc(linear_mpc_data(problem))
        context(qp, solver_name(problem.spec), "", settings or Settings.from_spec(problem.spec.codegen))

    @classmethod
    def stage_costs(cls, problem: Problem, res) -> np.ndarray:
        return quadratic_stage_costs(problem, res) + rate_stage_costs(problem, res)

    @classmethod
    def sizes(cls, problem: Problem) -> list[Size]:
        return codegen_sizes(problem)

    @classmethod
    def project(cls, problem: Problem) -> tuple[str, dict[str, str], str]:
        """The C name, the files of `hilo codegen` (embedded/c_project.py, and footprint.json: the flash and
        RAM estimate) and what they solve; refused before anything is rendered when the estimate exceeds the
        spec's codegen.target."""
        name, cg = solver_name(problem.spec), problem.spec.codegen
        qp, settings = condense_controller(problem), Settings.from_spec(cg)
        fp = footprint(sizes_context(qp, settings))
        refuse_oversize(problem, fp)
        files = render_project(qp, name, source_text(problem.spec.name, problem.sha256), settings)
        target = None if cg.target is None else cg.target.model_dump()
        fits = target is None or (fp.flash_bytes <= 1024 * target["flash_kb"] and fp.ram_bytes <= 1024 *
                                  target["ram_kb"])
        files["footprint.json"] = json.dumps({**fp.as_dict(), "precision": cg.precision, "nx": qp.F.shape[1],
                                              "nu": problem.model.nu, "N": problem.spec.controller.horizon,
                                              "rows": int(qp.E.shape[0]), "target": target, "fits": fits,
                                              "estimate": "static data and stack; code at -O2 on the M4F"},
                                             indent=2) + "\n"
        words = fp.words(*(None, None) if target is None else (target["flash_kb"], target["ram_kb"]))
        return name, files, f"{cg.method}, {cg.precision}; estimated {words}"

    @classmethod
    def board_set_point(cls, problem: Problem) -> tuple[np.ndarray, np.ndarray]:
        """The board solves in deviations from the set point."""
        return set_point(problem.spec.controller, problem.model, problem.smap)

    @classmethod
    def reference_controller(cls, problem: Problem):
        """The exact sparse QP (daqp) on the host."""
        return LinearMPC(linear_mpc_data(problem), "daqp")

    def host_input(self, dx: np.ndarray) -> np.ndarray:
        """The input the host build of the generated solver gives at the deviation dx."""
        U, _, _ = self.solver.solve(dx)
        self.p = U[:self.nu].copy()
        return U[:self.nu] + self.ur

    def solve(self, x: np.ndarray, t: float = 0.0, z0=None) -> tuple[np.ndarray, SolveInfo]:
        dx = np.asarray(x, float) - self.xr
        start = time.perf_counter()
        U, status, iters = self.solver.solve(dx)
        elapsed = time.perf_counter() - start
        u = U[:self.nu] + self.ur
        cost = self.qp.cost(U, dx, self.p)
        self.p = U[:self.nu].copy()  # the C solver keeps its own (u_prev): the same values
        return u, SolveInfo(status == 0, STATUS.get(status, f"status {status}"), iters, elapsed, cost)


MAX_CODEGEN_INPUTS = 1_000  # N n_u: H and the factor are dense (N n_u)^2
MAX_CODEGEN_ROWS = 2_000  # N n_u + the state rows: the Gram matrix is a dense triangle of them


def codegen_sizes(problem: Problem) -> list[Size]:
    """What the generated solver holds: its dense matrices grow with the square of these (hilo codegen, hilo
    hil, and the lmpc solver 'generated')."""
    c, m = problem.spec.controller, problem.model
    lb, ub = m.bounds["x"]
    rows = int(sum(1 for lo, hi in zip(lb, ub) if lo > -float("inf") or hi < float("inf"))) + len(c.rate_bounds)
    nv = c.horizon * m.nu
    return [Size("the generated solver's inputs (horizon x inputs)", nv, MAX_CODEGEN_INPUTS,
                 ("controller", "horizon")),
            Size("the generated solver's constraint rows", nv + c.horizon * rows, MAX_CODEGEN_ROWS,
                 ("controller", "horizon"))]


def refuse_oversize(problem: Problem, fp: Footprint) -> None:
    """A SpecError at codegen.target (or the horizon) when the solver's estimate exceeds the target, with
    its sizes and what makes it smaller."""
    cg, c = problem.spec.codegen, problem.spec.controller
    if cg.target is None:
        return
    over = [f"{what} {n / 1024:,.1f} kB > {top:g} kB" for what, n, top in
            (("flash", fp.flash_bytes, cg.target.flash_kb), ("RAM", fp.ram_bytes, cg.target.ram_kb))
            if n > 1024 * top]
    if not over:
        return
    nv = c.horizon * problem.model.nu
    hint = (f"the {fp.method} solver's data grows with the square of N n_u = {nv} and of the constraint rows "
            f"(estimated {fp.words()}): shorten controller.horizon, bound fewer states (each bounded state is a "
            "row per stage), " + ("use codegen.method: fgm (no Gram matrix, a few vectors of RAM), "
                                  if fp.method == "dual_active_set" else "") +
            "or name a larger board in codegen.target {flash_kb, ram_kb} (null: no check)")
    path = ("codegen", "target") if "target" in cg.model_fields_set else ("controller", "horizon")
    raise SpecError(f"the generated solver does not fit the target board: {', '.join(over)}",
                    problem.smap.locate(path), ".".join(path), hint=hint)
