"""Spec model of the `codegen:` section: which embedded solver `hilo codegen` (and the `generated` QP solver
of linear MPC) emits, in what precision and with which iteration bound; a learned law's C takes its precision
and name."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, field_validator
from pydantic_core import PydanticCustomError

from hilo_cli.spec.base import Strict


class Target(Strict):
    """The board the generated solver must fit: `hilo codegen` and `hilo hil` refuse a solver whose estimated
    flash or RAM exceeds it (docs/embedded.md)."""

    flash_kb: float = Field(256.0, gt=0, description="Flash for the solver's code and constant data, kB (1024 "
                                                      "bytes). Default: 256 (a Cortex-M4 such as the STM32F401).")
    ram_kb: float = Field(64.0, gt=0, description="RAM for the solver's static data and stack, kB. Default: 64.")


class Codegen(Strict):
    """The C solver generated for an lmpc controller (condensed QP, no heap, fixed iteration bound), or the C
    forward pass of a learned controller's law (which reads precision and name only)."""

    method: Literal["dual_active_set", "fgm"] = Field(
        "dual_active_set", description="dual_active_set: exact dual active-set method on the condensed QP (fast "
        "and accurate, the default by bench/embedded); fgm: augmented Lagrangian with Nesterov's fast gradient "
        "method (muAO-MPC's algorithm, a fixed number of iterations). Default: dual_active_set.")
    precision: Literal["single", "double"] = Field(
        "single", description="Floating-point type of the generated code: single (float, the Cortex-M4F's FPU) or "
                              "double. Default: single.")
    name: str | None = Field(None, pattern=r"^[A-Za-z_][A-Za-z0-9_]{0,40}$",
                             description="C prefix of the generated functions and files (not host_board, the host "
                                         "board's own file). Default: the spec's name with other characters "
                                         "turned into '_'.")

    @field_validator("name")
    @classmethod
    def _not_a_project_file(cls, v):
        if v == "host_board":
            raise PydanticCustomError("codegen", "the name host_board would overwrite the host board's "
                                      "host_board.c; choose another", {})
        return v
    max_iter: int | None = Field(None, ge=1, le=100000, description="dual_active_set: the iteration bound "
                                 "(working-set changes). Default: 4 N n_u.")
    tol: float | None = Field(None, gt=0, description="Primal tolerance: dual_active_set stops when no constraint "
                              "is violated by more; both report status 1 (iteration limit) above it. Default: "
                              "1e-6 (double), 1e-5 (single).")
    warm_start: bool = Field(True, description="dual_active_set: start from the previous solve's working set "
                                               "and keep its factorization (the constraint rows do not change "
                                               "with the state). Default: true.")
    outer: int = Field(2, ge=1, le=10000, description="fgm: augmented-Lagrangian (outer) iterations. Default: 2.")
    inner: int = Field(10, ge=1, le=100000, description="fgm: fast-gradient (inner) iterations per outer one. "
                                                        "Default: 10.")
    penalty: float | None = Field(None, gt=0, description="fgm: the augmented-Lagrangian penalty. Default: "
                                  "lambda_max(H) / lambda_max(E'E).")
    target: Target | None = Field(default_factory=Target, description="The board's flash and RAM: the estimate "
                                  "of the solver's (printed by hilo codegen, in footprint.json) must fit, or "
                                  "codegen refuses the problem; null: no check. Default: {flash_kb: 256, ram_kb: "
                                  "64}.")
