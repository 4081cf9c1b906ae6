"""Spec models of the terms a controller's horizon is made of: cost terms, constraints (hard or soft),
input-rate costs and bounds, and the scenarios of multi-stage NMPC."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BeforeValidator, Field, WithJsonSchema, model_validator
from pydantic_core import PydanticCustomError

from hilo_cli.spec.base import MATRIX_SCHEMA, DataField, Matrix, Refs, Strict, check_matrix


def _matrix_or_dare(v: Any) -> Any:
    return v if v == "dare" else check_matrix(v)


TermWeight = Annotated[Any, BeforeValidator(_matrix_or_dare), WithJsonSchema(
    {"anyOf": [{"const": "dare"}, MATRIX_SCHEMA]}), DataField("matrix")]


class CostTerm(Strict):
    """One term of a cost: a weighted squared deviation of variables from references, or an expression."""

    var: str | None = Field(None, description="One state, input, output or intermediate name.")
    vars: list[str] | None = Field(None, min_length=1, description="Several names, weighted together (weight "
                                   "may then be a full matrix).")
    ref: Refs = Field(0.0, description="Reference: a number, an expression of time t, parameters or the path "
                                       "variable (e.g. '30 - 14*cos(t)'), or a table {table: file.csv, column: "
                                       "name, over: t}; per variable, a list. Default: 0.")
    weight: TermWeight = Field(1.0, description="Weight: a number, a list (diagonal) or a full matrix over vars; "
                                              "in a terminal cost over all the states also 'dare' (the discrete "
                                              "Riccati solution at the reference, with the stage cost's curvature "
                                              "as weights). "
                                            "Default: 1.")
    expr: str | None = Field(None, description="A general cost expression added as it is, e.g. '0.1*a^2' (in "
                                               "stage costs also 'dt', the length of the interval). Use instead "
                                               "of var/vars.")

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


class Soft(Strict):
    """A slack that lets a constraint be violated at a price: weight*s^2 + linear_weight*s, 0 <= s <= max."""

    weight: float = Field(100.0, ge=0, description="Quadratic weight on the slack. Default: 100.")
    linear_weight: float = Field(1000.0, ge=0, description="Linear weight on the slack; above the constraint's "
                                 "multiplier it makes the penalty exact, so the slack is zero whenever the hard "
                                 "problem is feasible. Default: 1000.")
    max: float | None = Field(None, gt=0, description="Largest violation allowed. Default: unbounded.")


def _soft(v: Any) -> Any:
    return {} if v is True else (None if v is False else v)


class Constraint(Strict):
    """A constraint with options; a plain string is the same as {expr: string}."""

    expr: str = Field(description="A comparison, e.g. 'px^2 + py^2 <= 100' or '-1 <= a*v <= 1'.")
    soft: Annotated[Soft | None, BeforeValidator(_soft)] = Field(
        None, description="Make the constraint soft: true (default weights) or {weight, linear_weight, max}. "
                          "Default: hard.")


def _constraint(v: Any) -> Any:
    if isinstance(v, str):
        return {"expr": v}
    if v is True or v is False:
        raise PydanticCustomError("constraint", "a constraint is a string or {expr: ..., soft: {...}}", {})
    return v


Constraints = list[Annotated[Constraint, BeforeValidator(_constraint)]]


class RateTerm(Strict):
    """A penalty on the change of inputs between steps: (u_k - u_{k-1})' W (u_k - u_{k-1}), where u_{-1} is
    the input applied at the previous sample (before the first: model.u0)."""

    var: str | None = Field(None, description="One input name.")
    vars: list[str] | None = Field(None, min_length=1, description="Several inputs, weighted together (weight "
                                   "may then be a full matrix).")
    weight: Matrix = Field(1.0, description="Weight: a number, a list (diagonal) or a full matrix over vars. "
                                            "Default: 1.")

    @model_validator(mode="after")
    def _one_kind(self):
        given = [k for k in ("var", "vars") if getattr(self, k) is not None]
        if len(given) != 1:
            raise PydanticCustomError("cost", "a rate cost term has exactly one of 'var' or 'vars'; got {got}",
                                      {"got": ", ".join(given) or "none"})
        return self


class RateBound(Strict):
    """A bound on the change of one input between steps: |u_k - u_{k-1}| <= max."""

    var: str = Field(description="The input name.")
    max: float = Field(gt=0, description="The largest change per step, in the input's unit.")
    soft: Annotated[Soft | None, BeforeValidator(_soft)] = Field(
        None, description="Make the bound soft: true (default weights) or {weight, linear_weight, max}. "
                          "Default: hard.")


RATE_COST_DOC = ("Input-rate penalty: terms {var: F, weight: 0.1} or {vars: [...], weight: matrix} on "
                 "(u_k - u_{k-1})^2 over the horizon, u_{-1} being the input applied at the previous sample "
                 "(model.u0 before the first). Default: none.")
RATE_BOUNDS_DOC = ("Input-rate bounds |u_k - u_{k-1}| <= max, hard or soft: [{var: F, max: 5, soft: true}]. "
                   "Default: none.")


class Scenarios(Strict):
    """Multi-stage (scenario-tree) robust NMPC: the uncertain parameters and their values."""

    parameters: dict[str, Annotated[list[float], Field(min_length=1)]] = Field(
        min_length=1, description="Uncertain model parameters and their possible values, e.g. {alpha: [1.0, "
                                  "1.05, 0.95]}; the first value of each is the nominal one.")
    combine: Literal["all", "list"] = Field(
        "all", description="all: every combination of the values (3 x 3 values give 9); list: the i-th "
                           "values of every parameter together (all lists of one length). Default: all.")
    robust_horizon: int = Field(1, ge=1, description="Steps over which the tree branches; after them each "
                                "branch keeps its values and inputs are not shared. Default: 1.")
    weights: list[Annotated[float, Field(gt=0)]] | None = Field(
        None, min_length=1, description="A weight per combination (normalized to sum 1; a branch's weight is the "
                                        "product along it). Default: equal.")
