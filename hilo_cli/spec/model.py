"""Spec models of the `model:` section: variables, parameters, equations or matrices, discretization."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BeforeValidator, Field

from hilo_cli.spec.base import Equations, Matrix, Name, Strict, none_to_empty


class Variable(Strict):
    """A state, input or algebraic variable."""

    unit: str | None = Field(None, description="Unit shown on plots and in results, e.g. 'm/s'. Default: none.")
    label: str | None = Field(None, description="Readable name for plots. Default: the variable's name.")
    description: str | None = Field(None, description="Free text. Default: none.")
    min: float | None = Field(None, description="Lower bound, used by controllers. Default: unbounded.")
    max: float | None = Field(None, description="Upper bound, used by controllers. Default: unbounded.")
    scale: float | None = Field(None, gt=0, description="Typical magnitude: NMPC's NLP works in value/scale, "
                                "results and costs stay in the variable's unit (do-mpc's scaling). Default: 1.")


class Parameter(Strict):
    """A named constant of the model."""

    value: float = Field(description="The parameter's value.")
    unit: str | None = Field(None, description="Unit, for documentation. Default: none.")
    label: str | None = Field(None, description="Readable name. Default: the parameter's name.")


class Output(Strict):
    """A measurement equation y = h(t, x, z, u, p)."""

    expr: str = Field(description="The output as an expression of time t, states, algebraic variables, inputs, "
                                  "parameters and intermediate definitions, e.g. 'sqrt(px^2 + py^2)'.")
    unit: str | None = Field(None, description="Unit shown on plots. Default: none.")
    label: str | None = Field(None, description="Readable name for plots. Default: the output's name.")


class Linear(Strict):
    """A linear model x' = A x + B u (continuous) or x(k+1) = A x + B u (discrete), y = C x + D u."""

    A: Matrix = Field(description="State matrix, n_x by n_x.")
    B: Matrix = Field(description="Input matrix, n_x by n_u.")
    C: Matrix | None = Field(None, description="Output matrix, n_y by n_x. Default: no outputs beyond the "
                                               "states (all states are measured).")
    D: Matrix | None = Field(None, description="Feed-through matrix, n_y by n_u. Default: zeros.")


class Discretization(Strict):
    """How a continuous model is turned into a discrete step for controllers (and for simulation when
    simulation.integrator is 'discretization')."""

    method: Literal["collocation", "euler", "midpoint", "heun", "rk3", "rk4"] = Field(
        "collocation", description="Orthogonal collocation or an explicit Runge-Kutta method by Butcher tableau "
                                   "(euler: order 1, midpoint and heun: 2, rk3: 3, rk4: 4). Default: collocation.")
    scheme: Literal["radau", "legendre"] = Field(
        "radau", description="Collocation points: Gauss-Radau (stiffly accurate, order 2d-1, the choice for "
                             "DAEs) or Gauss-Legendre (order 2d). Default: radau.")
    degree: int = Field(3, ge=1, le=9, description="Collocation polynomial degree d. Default: 3.")
    substeps: int = Field(1, ge=1, le=100, description="Steps per sampling interval: of the explicit method, or "
                                                        "finite elements of the collocation (each with its own "
                                                        "degree collocation points). Default: 1.")


Variables = dict[Name, Annotated[Variable, BeforeValidator(none_to_empty)]]


def _param(v):
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return {"value": v}
    return v


class Model(Strict):
    """The dynamic model: continuous ODE or semi-explicit index-1 DAE, or discrete time; nonlinear equations
    as strings, or linear matrices."""

    time: Literal["continuous", "discrete"] = Field(
        "continuous", description="continuous: equations are 'dx/dt = ...' (and '0 = ...' for algebraic "
                                  "variables); discrete: 'x(k+1) = ...'. Default: continuous.")
    dt: float = Field(gt=0, le=1e6, description="Sampling time in the model's time_unit (seconds by default): the "
                                                 "controller's step and the simulation step; at most 1e6. "
                                                 "Required.")
    states: Variables = Field(description="Differential (or discrete) states by name, in order.")
    inputs: Variables = Field(default_factory=dict, description="Inputs by name, in order. Default: none.")
    algebraic: Variables = Field(default_factory=dict, description="Algebraic variables z of a semi-explicit "
                                 "index-1 DAE, each determined by one '0 = ...' equation. Default: none.")
    parameters: dict[Name, Annotated[Parameter, BeforeValidator(_param)]] = Field(
        default_factory=dict, description="Parameters by name: a number or {value, unit, label}. Default: none.")
    outputs: dict[Name, Output] = Field(default_factory=dict, description="Measurement equations by name. "
                                        "Default: none, and then all states are measured.")
    equations: Equations | None = Field(None, description="The model equations, one per line (or a list of "
                                        "strings): 'dx/dt = ...', 'x(k+1) = ...', '0 = ...' and intermediate "
                                        "definitions 'name = ...' in any order. HILO-MPC's 'v(t)' and 'a(k)' are "
                                        "accepted. Give either equations or linear.")
    linear: Linear | None = Field(None, description="Matrices of a linear model instead of equations.")
    x0: dict[str, float] = Field(default_factory=dict, description="Initial state by name. Default: 0 for "
                                 "every state not named.")
    u0: dict[str, float] = Field(default_factory=dict, description="The input applied before the first sample "
                                 "by name: where input-rate costs and bounds start from. Default: 0.")
    time_unit: Literal["s", "min", "h", "d"] = Field("s", description="The unit of time of the model (dt, t, "
                                                     "rates): shown on plots and in results; nothing is "
                                                     "converted. Default: s.")
    z0: dict[str, float] = Field(default_factory=dict, description="Initial guess of the algebraic variables "
                                 "by name. Default: 0.")
    discretization: Discretization = Field(default_factory=Discretization, description="Discretization of a "
                                           "continuous model for the controller. Default: Radau collocation of "
                                           "degree 3.")
