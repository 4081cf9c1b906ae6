"""Spec models of the `controller:` section: NMPC, linear MPC, LQR and PID."""

from __future__ import annotations

from typing import Annotated, Any, Literal, Union

from pydantic import BeforeValidator, Field, ValidationInfo, WithJsonSchema, field_validator, model_validator
from pydantic_core import PydanticCustomError

from hilo_cli.spec.base import MATRIX_SCHEMA, DataField, Matrix, Name, Strict, check_expr_or_number, check_matrix
from hilo_cli.spec.solver_options import NLP_SOLVERS, QP_SOLVERS, REFUSED, option_problem
from hilo_cli.spec.terms import RATE_BOUNDS_DOC, RATE_COST_DOC, Constraints, CostTerm, RateBound, RateTerm, Scenarios


def _allowed_options(options: dict, solver: str | None, table: dict) -> dict:
    if solver is None:  # the solver's name is wrong: that error is reported
        return options
    for key, value in options.items():
        problem = option_problem(solver, key, value, table)
        if problem is not None:
            raise PydanticCustomError("solver_option", "{message}", {"message": problem, "option": key})
    return options


class Solver(Strict):
    """The NLP solver and its options."""

    name: Literal["auto", "ipopt", "fatrop", "sqpmethod"] = Field(
        "auto", description="auto (CasADi's SQP method, compiled when the run has at least 100 steps and a C "
                             "compiler is found, with IPOPT solving any step it fails from the same start; IPOPT "
                             "alone for free_dt; docs/control.md says which mode runs which problem), ipopt "
                             "(interior point; the most robust), fatrop (interior point exploiting the "
                             "optimal-control structure) or sqpmethod (CasADi's SQP with the QP solver qpsol; the "
                             "fastest on small smooth problems, and the one that compiles). Default: auto.")
    qpsol: Literal["qrqp", "qpoases"] = Field(
        "qrqp", description="QP solver inside sqpmethod: qrqp (active set, compiles) or qpoases. "
                            "Default: qrqp.")
    options: dict[str, float | int | str | bool] = Field(
        default_factory=dict, description="Options of the solver, from an allow-list per solver of numeric and "
                                          "enumerated options (docs/security.md), e.g. {tol: 1e-8, max_iter: 200, "
                                          "mu_strategy: adaptive}; 'ipopt.tol' names the solver's explicitly. "
                                          "Not with auto (pin the solver they are for). Default: none.")
    tol: float = Field(1e-8, gt=0, description="Convergence tolerance (optimality and feasibility). Default: 1e-8.")
    max_iter: int = Field(500, ge=1, description="Iteration limit per solve (auto: its SQP steps stop at 50 and "
                                                 "IPOPT takes over). Default: 500.")
    expand: bool = Field(True, description="Expand the problem to scalar form (faster for small problems). "
                                           "Default: true.")
    compile: bool | None = Field(None, description="Generate C for the whole solver step, compile it with the "
                                                   "system compiler (cached by a hash of the problem) and call it "
                                                   "once per sample. sqpmethod or auto with qrqp. Default: auto "
                                                   "compiles runs of at least 100 steps, sqpmethod never.")
    real_time_iteration: bool = Field(False, description="One SQP iteration per sample (real-time iteration): "
                                      "the shifted previous solution is linearized once and one QP is solved. The "
                                      "fastest mode; a step counts as successful when its QP is solved, not when "
                                      "the NLP has converged; a step whose QP fails is solved by IPOPT from the same "
                                      "start instead (its status says so). sqpmethod only (an approximation, which "
                                      "auto never makes). Default: false.")

    @field_validator("options")
    @classmethod
    def _allowed(cls, v, info: ValidationInfo):
        name = info.data.get("name")
        if name == "auto" and v:
            for key, value in v.items():  # an option no spec may set is refused for what it is
                if key.split(".", 1)[-1] in REFUSED:
                    raise PydanticCustomError("solver_option", "{message}", {
                        "message": option_problem("ipopt", key, value, NLP_SOLVERS), "option": key})
            raise PydanticCustomError("solver_option", "{message}", {"option": next(iter(v)), "message": (
                "options are for the solver they name, and auto runs more than one: pin name: ipopt or "
                "sqpmethod to set them")})
        return _allowed_options(v, name, NLP_SOLVERS)

    @model_validator(mode="after")
    def _combinations(self):
        if self.real_time_iteration and self.name != "sqpmethod":
            raise PydanticCustomError("solver", "real_time_iteration needs name: sqpmethod (auto solves every "
                                      "step to the tolerance)", {})
        if self.compile and self.name not in ("sqpmethod", "auto"):
            raise PydanticCustomError("solver", "compile needs name: sqpmethod or auto", {})
        if self.compile and self.qpsol != "qrqp":
            raise PydanticCustomError("solver", "compile needs qpsol: qrqp (the QP solver CasADi can generate "
                                      "as C)", {})
        return self


class PathVariable(Strict):
    """A virtual path state theta with dtheta/dt = speed, chosen by the controller (path following)."""

    name: Name = Field("theta", description="Name of the path variable, usable in references (not t, dt or a "
                                            "function's name). Default: theta.")
    start: float = Field(0.0, description="Value at the start of the run. Default: 0.")
    end: float | None = Field(None, description="The end of the path: beyond it references hold their value "
                                                "at end (the path variable itself runs on). "
                                                "Default: none.")
    speed_min: float = Field(0.0, description="Lower bound of the path speed u_pf (> 0 forces progress). "
                                              "Default: 0.")
    speed_max: float | None = Field(None, description="Upper bound of the path speed. Default: none.")
    speed_ref: float | None = Field(None, description="A path speed to track, with speed_weight. Default: none.")
    speed_weight: float = Field(0.0, ge=0, description="Weight of (u_pf - speed_ref)^2 in the stage cost. "
                                                       "Default: 0.")


class FreeDt(Strict):
    """Sampling intervals as decision variables (minimum-time and optimal-sampling problems)."""

    min: float = Field(gt=0, description="Smallest interval, in the model's time_unit.")
    max: float = Field(gt=0, description="Largest interval, in the model's time_unit.")

    @field_validator("max")
    @classmethod
    def _order(cls, v, info: ValidationInfo):
        if "min" in info.data and v < info.data["min"]:
            raise PydanticCustomError("free_dt", "max ({mx}) is below min ({mn})", {"mx": v, "mn": info.data["min"]})
        return v


class NMPC(Strict):
    """Nonlinear model predictive control by multiple shooting over the model's discretization."""

    type: Literal["nmpc"] = Field(description="The controller type.")
    horizon: int = Field(20, ge=1, le=10000, description="Prediction horizon N in steps of model.dt. Default: 20.")
    control_horizon: int | None = Field(None, ge=1, description="Control horizon Nc <= N: the input is held "
                                        "constant from step Nc-1 on. Default: N.")
    stage_cost: list[CostTerm] = Field(default_factory=list, description="Terms of the stage cost l, summed "
                                       "over the steps k = 0..N-1 of the horizon. Default: none.")
    terminal_cost: list[CostTerm] = Field(default_factory=list, description="Terms of the terminal cost e at "
                                          "step N. Default: none.")
    constraints: Constraints = Field(default_factory=list, description="Path constraints: strings such as "
                                     "'px^2 + py^2 <= 100' or '-1 <= a*v <= 1', or {expr, soft}. Those with "
                                     "inputs hold at k = 0..N-1, those without at k = 1..N. Default: none.")
    terminal_constraints: Constraints = Field(default_factory=list, description="Constraints at the end of "
                                              "the horizon on states and outputs. Default: none.")
    rate_cost: list[RateTerm] = Field(default_factory=list, description=RATE_COST_DOC)
    rate_bounds: list[RateBound] = Field(default_factory=list, description=RATE_BOUNDS_DOC)
    scenarios: Scenarios | None = Field(None, description="Multi-stage robust NMPC over a scenario tree of "
                                        "uncertain parameters. Default: none (nominal).")
    path: PathVariable | None = Field(None, description="Path following: a virtual path variable and its speed. "
                                                        "Default: none.")
    transcription: Literal["multiple_shooting", "single_shooting"] = Field(
        "multiple_shooting", description="multiple_shooting: states at every step are variables, tied by the "
                                         "discretization; single_shooting: only the inputs are, the states follow "
                                         "from x_0 (explicit Runge-Kutta or discrete models, no DAEs); smaller "
                                         "QPs, the fastest with solver sqpmethod on small problems. Default: "
                                         "multiple_shooting.")
    free_dt: FreeDt | None = Field(None, description="Optimize the sampling intervals within bounds; the plant "
                                                     "then runs with the first optimized interval. Default: "
                                                     "fixed model.dt.")
    solver: Solver = Field(default_factory=Solver, description="Solver settings.")
    warm_start: bool = Field(True, description="Start each solve from the previous solution (primal and dual, "
                                               "shifted by one step). Default: true.")

    @field_validator("control_horizon")
    @classmethod
    def _control_horizon(cls, v, info: ValidationInfo):
        n = info.data.get("horizon")
        if v is not None and n is not None and v > n:
            raise PydanticCustomError("horizon", "control_horizon ({nc}) may not exceed horizon ({n})",
                                      {"nc": v, "n": n})
        return v


def _weight_or_dare(v: Any) -> Any:
    return v if v == "dare" else check_matrix(v)


TerminalWeight = Annotated[Any, BeforeValidator(_weight_or_dare), WithJsonSchema(
    {"anyOf": [{"const": "dare"}, MATRIX_SCHEMA]}), DataField("matrix")]


class QPSolver(Strict):
    """The QP solver of linear MPC."""

    name: Literal["auto", "qpoases", "osqp", "daqp", "hpipm", "qrqp", "generated"] = Field(
        "auto", description="auto: the fastest route for the problem's size (docs/control.md): the generated C "
                            "solver (double precision, compiled once into the cache) where its Gram matrix fits, "
                            "else DAQP on the condensed QP for a small N n_u, else HPIPM on the sparse QP "
                            "(DAQP or OSQP with rate terms); summary.json's solver_mode says which ran. Or a "
                            "CasADi conic solver by name, or generated: the C solver of the spec's codegen "
                            "section, compiled with the system compiler and called through ctypes. Default: auto.")
    options: dict[str, float | int | str | bool] = Field(default_factory=dict, description="Options of the QP "
                                                         "solver, from an allow-list per solver (docs/security.md):"
                                                         " qpOASES and qrqp by name, OSQP, DAQP and HPIPM as "
                                                         "osqp.<name>, daqp.<name>, hpipm.<name>. Default: none.")

    @field_validator("options")
    @classmethod
    def _allowed(cls, v, info: ValidationInfo):
        return _allowed_options(v, info.data.get("name"), QP_SOLVERS)


class LinearPoint(Strict):
    x_ref: dict[str, float] = Field(default_factory=dict, description="State set point by name; the model is "
                                    "linearized here if it is nonlinear (it must be an equilibrium). Default: 0.")
    u_ref: dict[str, float] = Field(default_factory=dict, description="Input at the set point by name. "
                                    "Default: 0.")


class LMPC(LinearPoint):
    """Linear MPC: a QP over the horizon of a linear (or linearized, zero-order-hold discretized) model."""

    type: Literal["lmpc"] = Field(description="The controller type.")
    horizon: int = Field(20, ge=1, le=10000, description="Prediction horizon N. Default: 20.")
    Q: Matrix = Field(1.0, description="State weight (n_x by n_x, a diagonal or a number). Default: 1.")
    R: Matrix = Field(1.0, description="Input weight (n_u by n_u, a diagonal or a number). Default: 1.")
    P: TerminalWeight = Field("dare", description="Terminal weight: a matrix, or 'dare' for the solution of the "
                                                  "discrete algebraic Riccati equation. Default: dare.")
    rate_cost: list[RateTerm] = Field(default_factory=list, description=RATE_COST_DOC)
    rate_bounds: list[RateBound] = Field(default_factory=list, description=RATE_BOUNDS_DOC)
    solver: QPSolver = Field(default_factory=QPSolver, description="QP solver settings.")


class LQR(LinearPoint):
    """Linear-quadratic regulator u = u_ref - K (x - x_ref), infinite or finite horizon."""

    type: Literal["lqr"] = Field(description="The controller type.")
    Q: Matrix = Field(1.0, description="State weight. Default: 1.")
    R: Matrix = Field(1.0, description="Input weight. Default: 1.")
    riccati: Literal["discrete", "continuous"] = Field(
        "discrete", description="discrete: the gain of the model sampled at dt (DARE); continuous: the gain of the "
                                "continuous model (CARE), applied with a zero-order hold. Default: discrete.")
    horizon: int | None = Field(None, ge=1, description="Finite horizon N: time-varying gains from the backward "
                                                        "Riccati recursion, K_k applied at step k; the run may "
                                                        "have at most N steps. Default: infinite horizon.")
    P: Matrix | None = Field(None, description="Terminal weight of the finite horizon. Default: Q.")


class PID(Strict):
    """A discrete PID loop from one measured variable to one input, with output limits and anti-windup."""

    type: Literal["pid"] = Field(description="The controller type.")
    measure: str = Field(description="The controlled variable: a state or an output.")
    input: str = Field(description="The input it acts on; other inputs stay at 0 (or their bound).")
    setpoint: Annotated[Any, BeforeValidator(check_expr_or_number), WithJsonSchema(
        {"anyOf": [{"type": "number"}, {"type": "string"}]})] = Field(
        description="Set point: a number or an expression of time t.")
    kp: float = Field(description="Proportional gain.")
    ki: float = Field(0.0, description="Integral gain (per unit of model time). Default: 0.")
    kd: float = Field(0.0, description="Derivative gain (model time). Default: 0.")
    derivative_filter: float = Field(0.0, ge=0, description="Time constant of a first-order filter on the "
                                                            "derivative, in model time. Default: 0 (none).")
    bias: float = Field(0.0, description="Input added to the PID action (feed-forward). Default: 0.")
    u_min: float | None = Field(None, description="Lower output limit. Default: the input's min.")
    u_max: float | None = Field(None, description="Upper output limit. Default: the input's max.")
    anti_windup: Literal["clamping", "back_calculation", "none"] = Field(
        "clamping", description="clamping: the integral stops while the output saturates in the direction of "
                                "the error; back_calculation: the integral is driven back by the saturation "
                                "excess over tracking_time. Default: clamping.")
    tracking_time: float | None = Field(None, gt=0, description="Back-calculation time constant in model time. "
                                        "Default: sqrt(Ti*Td), or Ti without derivative action.")


class LawSolver(Strict):
    """How a learned law is evaluated in the loop."""

    name: Literal["casadi", "generated"] = Field(
        "casadi", description="casadi: the network's CasADi expression (double); generated: the C forward pass "
                              "hilo codegen writes for it (codegen.precision), compiled with the system compiler "
                              "and called through ctypes, the code a board runs. Default: casadi.")


class LearnedController(Strict):
    """A control law learned by a network (an ann of learned: trained on a teacher's samples): u = law(inputs),
    projected onto the input bounds."""

    type: Literal["learned"] = Field(description="The controller type.")
    law: Name = Field(description="The learned component that is the law: its inputs are states of the model "
                                  "(and t), its outputs the model's inputs, all of them, in order.")
    project: bool = Field(True, description="Clip the law's output to the inputs' bounds. Default: true.")
    compare: bool = Field(False, description="Also run the law's teacher in the closed loop on the same plant and "
                                             "report in summary.json the closed-loop cost ratio, the largest "
                                             "|u - u_teacher| along the learned loop and both constraint "
                                             "violations. Default: false.")
    solver: LawSolver = Field(default_factory=LawSolver, description="How the law is evaluated: casadi, or "
                              "generated (the C of hilo codegen). Default: casadi.")


Controller = Annotated[Union[NMPC, LMPC, LQR, PID, LearnedController], Field(discriminator="type")]
CONTROLLER_TYPES = ("nmpc", "lmpc", "lqr", "pid", "learned")
