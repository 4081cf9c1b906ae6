"""`controller.solver.name: auto` for linear MPC (the default): which route solves a problem's QP, by its size.

1. generated: hilo's dual active-set C solver (the code of `hilo codegen`, in double precision, warm started,
   tolerance 1e-9), compiled once into the compile cache (embedded/toolchain.py) and called through ctypes,
   when its Gram matrix (the triangle of (N n_u + N rows)^2 / 2 numbers) has at most GENERATED_MAX_GRAM
   entries, a C compiler is found, HILO_COMPILE is not 0 and no rate bound is soft (it has no slacks).
2. condensed: the states eliminated, DAQP (CasADi) on the dense QP in the N n_u inputs, when N n_u is at most
   CONDENSED_MAX_INPUTS and no rate bound is soft.
3. sparse: the QP over states and inputs, stage by stage: HPIPM's Riccati-based interior point (its time
   grows linearly with N) without rate terms; with them DAQP up to lmpc.MAX_QP_VARIABLES["daqp"] variables,
   else OSQP (and OSQP too where a soft rate bound has no quadratic weight: DAQP needs one).

The thresholds come from the chain of masses (bench/chain_spec.py, docs/control.md's table). Naming a solver
(daqp, osqp, hpipm, qpoases, qrqp, generated) runs that one. summary.json's solver_mode says which route ran.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from hilo_cli.control.base import ControllerKind, Problem, Size, SolveInfo
from hilo_cli.control.condensed_mpc import CondensedMPC
from hilo_cli.control.generated import GeneratedMPC, codegen_sizes
from hilo_cli.control.linear_design import quadratic_stage_costs, rate_stage_costs
from hilo_cli.control.lmpc import MAX_QP_VARIABLES, LinearMPC, linear_mpc_data
from hilo_cli.embedded.codegen import Settings

# the Gram triangle's entries: the first compile took 1.5 s at 115,440 (64-state chain, N 10), 4.6 s at 461,280
# (N 20), 16 s at 1,844,160 (N 40), ~50 s at 7,374,720 (N 80: 181 MB of C, gcc at 2.9 GB; then cached), and its
# warm solves 0.065, 0.083, 0.11 and 0.25 ms against HPIPM's 20, 43, 85 and 167: a minute once beats 0.17 s a step
GENERATED_MAX_GRAM = 8_000_000
# N n_u: on the 64-state chain the condensed DAQP took 26-40 ms at 320 (HPIPM 42 ms), 271 ms at 640 (HPIPM 87)
CONDENSED_MAX_INPUTS = 400
SPARSE_QP_MAX = 1_000  # DAQP on the sparse QP (rate terms only): lmpc.MAX_QP_VARIABLES["daqp"]
GENERATED_TOL = 1e-9  # the host's generated solver: double precision, primal tolerance
# numbered statuses of the solvers auto runs, as the status words (loop/status_words.py) know them
_CODES = {"daqp": {"1": "solved", "2": "solved", "-1": "infeasible", "-4": "iteration limit", "-6": "not finite"},
          "hpipm": {"0": "solved", "1": "iteration limit", "3": "not finite"}}


@dataclass(frozen=True)
class Route:
    kind: str  # generated, condensed or sparse
    solver: str  # generated, daqp, hpipm or osqp
    note: str = ""  # why not a faster one

    @property
    def label(self) -> str:
        what = {"generated": "generated C (dual active set, double)", "condensed": f"condensed QP, {self.solver}",
                "sparse": f"sparse QP, {self.solver}"}[self.kind]
        return what + (f"; {self.note}" if self.note else "")


def rows_per_stage(ctrl, model) -> int:
    """The condensed QP's rows per stage: the states with a finite bound, and the rate bounds."""
    lb, ub = model.bounds["x"]
    return int(np.sum(np.isfinite(lb) | np.isfinite(ub))) + len(ctrl.rate_bounds)


def gram_entries(ctrl, model) -> int:
    """The generated solver's Gram triangle: nr (nr + 1) / 2, nr = N n_u + N rows."""
    nr = ctrl.horizon * (model.nu + rows_per_stage(ctrl, model))
    return nr * (nr + 1) // 2


def compile_refusal() -> str:
    """'' when auto may compile, else why not."""
    if os.environ.get("HILO_COMPILE", "1") == "0":
        return "HILO_COMPILE=0"
    from hilo_cli.embedded.toolchain import c_compiler
    from hilo_cli.errors import ToolchainError

    try:
        c_compiler()
    except ToolchainError:
        return "no C compiler"
    return ""


def choose(ctrl, model) -> Route:
    """The route auto runs for an lmpc controller section and its model."""
    soft = [b for b in ctrl.rate_bounds if b.soft is not None]
    nv = ctrl.horizon * model.nu
    notes = []
    if soft:
        notes.append("a soft rate bound: only the sparse QP has slacks")
    else:
        entries, why = gram_entries(ctrl, model), compile_refusal()
        if entries <= GENERATED_MAX_GRAM and not why:
            return Route("generated", "generated")
        notes.append(why or f"Gram matrix of {entries:,} entries > {GENERATED_MAX_GRAM:,}")
        if nv <= CONDENSED_MAX_INPUTS:
            return Route("condensed", "daqp", notes[0])
        notes.append(f"N n_u = {nv} > {CONDENSED_MAX_INPUTS}")
    note = "; ".join(notes)
    if not ctrl.rate_cost and not ctrl.rate_bounds:
        return Route("sparse", "hpipm", note)
    variables = ctrl.horizon * (model.nx + model.nu) + model.nx + ctrl.horizon * len(soft)
    weightless = any(b.soft.weight == 0 for b in soft)
    return Route("sparse", "daqp" if variables <= SPARSE_QP_MAX and not weightless else "osqp", note)


class AutoController:
    """The chosen route's controller, its steps marked with the route (SolveInfo.mode) and its numbered
    statuses in words."""

    def __init__(self, inner, route: Route):
        self.inner, self.route = inner, route

    def solve(self, x: np.ndarray, t: float = 0.0, z0=None) -> tuple[np.ndarray, SolveInfo]:
        u, info = self.inner.solve(x, t, z0)
        info.mode = self.route.label
        info.status = _CODES.get(self.route.solver, {}).get(info.status, info.status)
        return u, info

    def __getattr__(self, name):  # reset, predicted_inputs, predicted_states, host_input, data, ...
        return getattr(self.inner, name)


class AutoLinearMPC(ControllerKind):
    """The lmpc kind of `solver.name: auto` (registered as lmpc.auto)."""

    @classmethod
    def route(cls, problem: Problem) -> Route:
        return choose(problem.spec.controller, problem.model)

    @classmethod
    def from_problem(cls, problem: Problem) -> AutoController:
        route = cls.route(problem)
        return AutoController(build_route(problem, route), route)

    @classmethod
    def check(cls, problem: Problem) -> None:
        route = cls.route(problem)
        if route.kind == "generated":  # the generated solver's data, without compiling it
            GeneratedMPC.check(problem, host_settings())
        else:
            build_route(problem, route)

    @classmethod
    def stage_costs(cls, problem: Problem, res) -> np.ndarray:
        return quadratic_stage_costs(problem, res) + rate_stage_costs(problem, res)

    @classmethod
    def sizes(cls, problem: Problem) -> list[Size]:
        route = cls.route(problem)
        if route.kind == "generated":
            return codegen_sizes(problem)
        c, m = problem.spec.controller, problem.model
        if route.kind == "condensed":
            return [Size("the condensed QP's variables (daqp)", c.horizon * m.nu, MAX_QP_VARIABLES["daqp"],
                          ("controller", "horizon"))]
        slacks = c.horizon * sum(1 for b in c.rate_bounds if b.soft is not None)
        return [Size(f"the QP's variables ({route.solver})", c.horizon * (m.nx + m.nu) + m.nx + slacks,
                     MAX_QP_VARIABLES[route.solver], ("controller", "horizon"))]


def host_settings():
    """The generated solver as auto runs it on the host: dual active set, double, warm started."""
    return Settings(method="dual_active_set", precision="double", tol=GENERATED_TOL, warm_start=True)


def build_route(problem: Problem, route: Route):
    """The controller of a route."""
    if route.kind == "generated":
        return GeneratedMPC(problem, host_settings())
    if route.kind == "condensed":
        return CondensedMPC(linear_mpc_data(problem), route.solver)
    # HPIPM at its residual tolerance 1e-6 (qp_options): at 1e-8 it failed the 16- and 32-state chains
    return LinearMPC(linear_mpc_data(problem), route.solver)
