"""What a solver's status means, in words: one table for every status text the controllers report (IPOPT,
CasADi's SQP method and its QP solver qrqp, fatrop, the QP solvers of linear MPC, hilo's generated solver), and
what to try about it. The texts are templates filled from the spec ({max_iter}, {tol}, {solver}, {settings}),
so that the words speak of this problem's own settings.

Lookup (``explain``): the status's code for the solver that gave it (DAQP and fatrop report numbers), then the
status text itself (up to the first ' (' of a note such as '(IPOPT, after a failed real-time iteration ...)'),
then phrases of the free texts of qpOASES and CasADi ('... infeasible ...', 'solver error: ...')."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Words:
    meaning: str  # what happened, for this problem
    remedy: str = ""  # what to try ('' for a solved step)
    ok: bool = False  # a status of a solved step


SOLVED = Words("the solver converged: the input is the optimal one of the horizon", ok=True)

_INFEASIBLE = Words(
    "no inputs within their bounds keep every state bound, path constraint and terminal constraint over the "
    "horizon from the state of this step: they contradict each other, or the state is too far out for the "
    "inputs to bring it back in time",
    "check model.x0 against the states' min and max; give the constraint that cannot be met a soft: weight "
    "(controller.constraints[i].soft); lengthen controller.horizon so that a terminal constraint can be "
    "reached; widen an input's min or max")
_ITERATIONS = Words(
    "the solver stopped at its iteration limit ({max_iter}) before it converged: the input applied is its "
    "last iterate, which need not keep the constraints",
    "raise {settings}.max_iter (now {max_iter}); keep controller.warm_start: true so later steps start from "
    "the previous solution; give variables of very different sizes a scale: (model.states.<name>.scale)")
_RESTORATION = Words(
    "IPOPT's feasibility restoration could not reduce the violation of the constraints: most often the "
    "constraints cannot be met from this state (a locally infeasible problem), or they are badly scaled",
    "check model.x0 against the states' min and max; soften the constraint that cannot be met (soft:); "
    "give variables of very different sizes a scale:; try {settings}.name: ipopt with mu_strategy: adaptive")
_SMALL_STEP = Words(
    "the solver's steps became too small to make progress: the point is often optimal to the precision the "
    "numbers allow but not to tol ({tol}), or the problem is badly scaled",
    "loosen {settings}.tol (now {tol}); give variables of very different sizes a scale:; check that every "
    "input has a weight in the cost (a flat cost leaves the solution undetermined)")
_NUMBERS = Words(
    "the model, a cost or a constraint evaluated to NaN or infinity at an iterate (a division by zero, sqrt "
    "or log of a negative number, an overflowing exp), or an integrator inside the step failed",
    "bound the variables that enter such functions (min, max), guard the expressions (sqrt(x^2 + 1e-9), "
    "a small constant in a denominator), and start from a state where they are defined")
_DIVERGING = Words(
    "the iterates grew without bound: the cost can fall forever (unbounded below) or a variable has no bound",
    "give every input a weight or a bound, and states that the cost pulls away a bound or a reference")
_DOF = Words(
    "more equality constraints than free variables: the terminal equalities and the model fix every variable",
    "use fewer terminal equalities, a longer controller.control_horizon, or inequalities (x >= a) in their place")
_ACCEPTABLE = Words(
    "converged only to IPOPT's looser acceptable level (acceptable_tol), not to tol ({tol})",
    "usually harmless; raise {settings}.max_iter or give variables a scale: for the full tolerance", ok=True)
_QP_INFEASIBLE = Words(
    "the QP of this step has no solution within the bounds: the state and input bounds (and the set point) "
    "contradict each other from the current state, or the state is too far out for the inputs to bring it "
    "back within the horizon",
    "check model.x0 against the states' min and max; widen an input's min or max; lengthen "
    "controller.horizon")
_QP_ITERATIONS = Words(
    "the QP solver ({solver}) stopped at its iteration limit before it converged",
    "raise its iteration limit in controller.solver.options ({solver}.max_iter or the like), or use daqp, "
    "an exact active-set method")
_QP_UNBOUNDED = Words(
    "the QP is unbounded: its cost can fall forever, a weight is missing or not positive definite",
    "give every input a positive weight (R positive definite) and Q positive semidefinite")
_QP_NUMBERS = Words(
    "the QP solver met a number that is not finite, or its factorization broke down",
    "check Q, R and the model's matrices for NaN, huge or tiny entries; scale the variables")
_CYCLING = Words(
    "the active-set QP solver ({solver}) cycled between working sets: typically degenerate or nearly "
    "infeasible constraints",
    "widen bounds that nearly touch, or switch controller.solver.name to osqp or qpoases")
_QP_DIRECTION = Words(
    "the QP solver qrqp could not compute a search direction: the (linearized) constraints of this step "
    "contradict each other (most often an infeasible step) or are singular",
    "check model.x0 against the states' min and max; soften the constraint that cannot be met (soft:); try "
    "another solver ({settings}.name: ipopt for NMPC, daqp for linear MPC), which says more")
_NOT_FINITE = Words(
    "the controller returned an input that is not finite (NaN or infinity)",
    "check the law's inputs stay within the range it was trained on; bound the states")
_SOLVER_ERROR = Words(
    "CasADi stopped the solve with an error (a NaN, a failed integrator or rootfinder inside the step)",
    "see the message; bound the variables that reach undefined regions, or use an explicit discretization "
    "(model.discretization.method: rk4)")
_NO_STATUS = Words(
    "the SQP method ended without a status (its QP failed in a way CasADi does not report)",
    "try {settings}.name: ipopt for this problem, or qpsol: qpoases")
_KKT = Words(
    "the compiled SQP step did not reach the KKT tolerance ({tol}) within max_iter ({max_iter}) iterations",
    "raise {settings}.max_iter or loosen {settings}.tol; give variables a scale:")
_RTI_BOUNDS = Words(
    "the one QP of the real-time iteration gave a step outside the bounds (its QP failed)",
    "start closer to a solution (a smaller first move in the set point), or drop real_time_iteration")
_LIMIT_TIME = Words("the solver hit its time limit before it converged",
                    "raise the time limit in {settings}.options, or make the problem smaller (horizon)")
_INTERNAL = Words("the solver failed inside (memory, an exception of its own or of its linear solver)",
                  "try another solver ({settings}.name), a shorter horizon, or report it with the spec")

# the status texts themselves (IPOPT's and the SQP method's return_status, qrqp's, OSQP's, hilo's)
BY_STATUS: dict[str, Words] = {
    "Solve_Succeeded": SOLVED,
    "Real_Time_Iteration": Words("one SQP iteration per sample (real_time_iteration): its QP was solved",
                                 ok=True),
    "Solved_To_Acceptable_Level": _ACCEPTABLE,
    "Feasible_Point_Found": Words("IPOPT found a feasible point (no optimality asked)", ok=True),
    "Infeasible_Problem_Detected": _INFEASIBLE,
    "Maximum_Iterations_Exceeded": _ITERATIONS,
    "Restoration_Failed": _RESTORATION,
    "Search_Direction_Becomes_Too_Small": _SMALL_STEP,
    "Invalid_Number_Detected": _NUMBERS,
    "Diverging_Iterates": _DIVERGING,
    "Not_Enough_Degrees_Of_Freedom": _DOF,
    "Error_In_Step_Computation": Words(
        "IPOPT could not compute a step (a singular or ill-conditioned KKT system)",
        "give variables a scale:, remove redundant constraints (two rows saying the same), or try "
        "{settings}.name: sqpmethod"),
    "Maximum_CpuTime_Exceeded": _LIMIT_TIME,
    "Maximum_WallTime_Exceeded": _LIMIT_TIME,
    "User_Requested_Stop": Words("the solve was stopped from outside (Ctrl-C)"),
    "Invalid_Problem_Definition": _INTERNAL,
    "Invalid_Option": Words("IPOPT refused an option", "check {settings}.options against IPOPT's options"),
    "Insufficient_Memory": _INTERNAL,
    "Internal_Error": _INTERNAL,
    "Unrecoverable_Exception": _INTERNAL,
    "NonIpopt_Exception_Thrown": _SOLVER_ERROR,
    "KKT_Tolerance_Not_Met": _KKT,
    "Bounds_Violated": _RTI_BOUNDS,
    "no status from the solver": _NO_STATUS,
    # qrqp (linear MPC's qrqp, or the QP inside sqpmethod)
    "success": SOLVED,
    "Maximum number of iterations reached": _QP_ITERATIONS,
    "Failed to calculate search direction": _QP_DIRECTION,
    # OSQP
    "solved": SOLVED,
    "solved inaccurate": Words("OSQP stopped at a looser accuracy than asked",
                               "raise osqp.max_iter, or use daqp for an exact solution", ok=True),
    "maximum iterations reached": _QP_ITERATIONS,
    "primal infeasible": _QP_INFEASIBLE,
    "primal infeasible inaccurate": _QP_INFEASIBLE,
    "dual infeasible": _QP_UNBOUNDED,
    "dual infeasible inaccurate": _QP_UNBOUNDED,
    "problem non convex": _QP_UNBOUNDED,
    "run time limit reached": _LIMIT_TIME,
    # qpOASES' success message; its failures are matched by phrase
    "Successful return.": SOLVED,
    # hilo's generated solver (embedded/binding.py), a learned law, PID and LQR
    "iteration limit": _QP_ITERATIONS,
    "infeasible": _QP_INFEASIBLE,
    "not finite": _NOT_FINITE,
    "ok": Words("the control law gave its input", ok=True),
    "learned": Words("the learned law gave a finite input", ok=True),
}

# numbered statuses, by solver: DAQP's exit flags, fatrop's return codes
BY_CODE: dict[tuple[str, str], Words] = {
    ("daqp", "1"): SOLVED,
    ("daqp", "2"): Words("DAQP solved the QP with soft constraints relaxed", ok=True),
    ("daqp", "-1"): _QP_INFEASIBLE,
    ("daqp", "-2"): _CYCLING,
    ("daqp", "-3"): _QP_UNBOUNDED,
    ("daqp", "-4"): _QP_ITERATIONS,
    ("daqp", "-5"): _QP_UNBOUNDED,
    ("daqp", "-6"): _QP_NUMBERS,
    ("fatrop", "0"): SOLVED,
}

_FATROP = Words(
    "fatrop stopped without converging (it reports its iteration limit ({max_iter}), an infeasible step and a "
    "failed restoration with the same code)",
    "check model.x0 against the states' min and max; raise {settings}.max_iter; solve the spec once with "
    "{settings}.name: ipopt, which names the reason (the same NLP, without fatrop's structure)")

# a numbered status of a solver that BY_CODE does not list
OTHER_CODES: dict[str, Words] = {"fatrop": _FATROP, "daqp": _QP_NUMBERS}

# phrases of free texts (qpOASES' messages, CasADi's errors), first match wins
BY_PHRASE: list[tuple[str, Words]] = [
    ("solver error", _SOLVER_ERROR),
    ("infeasib", _QP_INFEASIBLE),
    ("unbounded", _QP_UNBOUNDED),
    ("maximum number", _QP_ITERATIONS),
    ("iteration", _QP_ITERATIONS),
    ("cycling", _CYCLING),
    ("not finite", _NOT_FINITE),
    ("nan", _QP_NUMBERS),
]


def solver_of(spec) -> str | None:
    """The solver a spec's controller names (nmpc: ipopt, fatrop, sqpmethod, auto; lmpc: daqp, osqp, ...)."""
    solver = getattr(spec.controller, "solver", None) if spec.controller is not None else None
    return getattr(solver, "name", None)


def lookup(status: str, solver: str | None = None) -> Words | None:
    """The words of a status (None for a status the table does not know)."""
    text = str(status).strip()
    head = text.split(" (", 1)[0].strip()
    for key in ((solver, text), (solver, head)):
        if key in BY_CODE:
            return BY_CODE[key]
    if solver in OTHER_CODES and text.lstrip("-").isdigit():
        return OTHER_CODES[solver]
    if text in BY_STATUS:
        return BY_STATUS[text]
    if head in BY_STATUS:
        return BY_STATUS[head]
    low = text.lower()
    for phrase, words in BY_PHRASE:
        if phrase in low:
            return words
    return None


class _Keep(dict):
    def __missing__(self, key):
        return "{" + key + "}"


def context(spec) -> dict:
    """The spec's own settings the templates name (an iteration limit or tolerance among the solver's options
    wins over the key of the same name, as it does in the solver)."""
    solver = getattr(spec.controller, "solver", None) if spec.controller is not None else None
    name = getattr(solver, "name", "the solver")
    options = getattr(solver, "options", None) or {}

    def setting(key: str, default):
        return options.get(f"{name}.{key}", options.get(key, getattr(solver, key, default)))

    return {"solver": name, "max_iter": setting("max_iter", "its limit"), "tol": setting("tol", "its tolerance"),
            "settings": "controller.solver"}


def explain(status: str, spec) -> dict:
    """{meaning, try, ok} of a status for this spec; a status the table lacks says so."""
    words = lookup(status, solver_of(spec))
    if words is None:
        return {"meaning": f"a status hilo has no words for ({status})", "try": "see the solver's documentation "
                "for this status", "ok": False}
    ctx = _Keep(context(spec))
    return {"meaning": words.meaning.format_map(ctx), "try": words.remedy.format_map(ctx) or None, "ok": words.ok}
