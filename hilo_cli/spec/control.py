"""Spec models of the `controller:` section."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator
from pydantic_core import PydanticCustomError

from hilo_cli.spec.base import Matrix, Refs, Strict


class CostTerm(Strict):
    """One term of a cost: a weighted squared deviation of variables from references, or an expression."""

    var: str | None = Field(None, description="One state, input, output or intermediate name.")
    vars: list[str] | None = Field(None, description="Several names, weighted together (weight may then be a "
                                   "full matrix).")
    ref: Refs = Field(0.0, description="Reference: a number or an expression (per variable, a list). Default: 0.")
    weight: Matrix = Field(1.0, description="Weight: a number, a list (diagonal) or a full matrix over vars. "
                                            "Default: 1.")
    expr: str | None = Field(None, description="A general cost expression added as it is, e.g. '0.1*a^2'. "
                                               "Use instead of var/vars.")

    @model_validator(mode="after")
    def _one_kind(self):
        given = [k for k in ("var", "vars", "expr") if getattr(self, k) is not None]
        if len(given) != 1:
            raise PydanticCustomError("cost", "a cost term has exactly one of 'var', 'vars' or 'expr'; got {got}",
                                      {"got": ", ".join(given) or "none"})
        if self.expr is not None and ("ref" in self.model_fields_set or "weight" in self.model_fields_set):
            raise PydanticCustomError("cost", "an 'expr' cost term takes no ref or weight; write them into "
                                      "the expression", {})
        return self


class Solver(Strict):
    """The NLP solver and its options."""

    name: Literal["ipopt"] = Field("ipopt", description="NLP solver. Default: ipopt.")
    options: dict[str, float | int | str | bool] = Field(
        default_factory=dict, description="Options passed to the solver as they are, e.g. {tol: 1e-8, "
                                          "max_iter: 200}. Default: none.")
    expand: bool = Field(True, description="Expand the problem to scalar form (faster for small problems). "
                                           "Default: true.")


class NMPC(Strict):
    """Nonlinear model predictive control by multiple shooting over the model's discretization."""

    type: Literal["nmpc"] = Field(description="The controller type.")
    horizon: int = Field(20, ge=1, le=10000, description="Prediction horizon N in steps of model.dt. Default: 20.")
    stage_cost: list[CostTerm] = Field(default_factory=list, description="Terms of the stage cost l, summed "
                                       "over the steps k = 0..N-1 of the horizon. Default: none.")
    terminal_cost: list[CostTerm] = Field(default_factory=list, description="Terms of the terminal cost e at "
                                          "step N. Default: none.")
    constraints: list[str] = Field(default_factory=list, description="Nonlinear path constraints, e.g. "
                                   "'px^2 + py^2 <= 100' or '-1 <= a*v <= 1', imposed at every step. Default: none.")
    terminal_constraints: list[str] = Field(default_factory=list, description="Constraints at the end of the "
                                            "horizon on states and outputs. Default: none.")
    solver: Solver = Field(default_factory=Solver, description="Solver settings. Default: IPOPT, quiet.")
    warm_start: bool = Field(True, description="Start each solve from the previous solution (primal and dual, "
                                               "shifted by one step). Default: true.")
