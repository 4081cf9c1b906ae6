"""`controller.solver.name: auto`: which solver mode runs a problem, and when its steps go to IPOPT.

The mode (measured on the shipped problems, docs/control.md's table): CasADi's SQP method with qrqp, on the
transcription and discretization the spec names (auto never changes the NLP, so a converged step solves the
same problem IPOPT does), compiled into one C function when the run is long enough (``COMPILE_STEPS``) and a C
compiler is found, else uncompiled. On a collocation NLP, compiled or not, each iteration's QP has the
collocation values eliminated (control/eliminated_sqp.py: the same steps from a third of the QP). The QP's
Hessian is the exact one with collocation (eigen-clipping it made qrqp fail on the bike set point) and
eigen-clipped with explicit steps (the exact one failed on the cart-pole and the race car). Its iterations stop
at ``FAST_MAX_ITER``: a step that needs more, or whose point fails the KKT check, is solved again by IPOPT from
the same start (a fallback, counted in summary.json). When the fast mode fails ``DEMOTE_FAILURES`` times within
``DEMOTE_WINDOW`` of its steps, IPOPT runs the rest of the loop (the race car: the SQP method needs ~70
iterations a step there). free_dt problems go to IPOPT at once (the SQP method failed the time-optimal double
integrator at every convexification tried), and so do NLPs whose QPs would have more than
``MAX_SQP_VARIABLES`` variables (``MAX_ESQP_VARIABLES`` after the elimination; qrqp's dense-ish
factorizations). Real-time iteration is never chosen: it does not solve the NLP to the tolerance.
"""

from __future__ import annotations

import os
from collections import deque
from dataclasses import dataclass

COMPILE_STEPS = 100  # shorter runs (tests, quick looks) never wait for a compiler (2-15 s a problem)
# HILO_COMPILE=0 in the environment: auto never compiles (the test suite's setting: a cold compile cache would
# cost it minutes; compiled and uncompiled runs take the same SQP iterations)
FAST_MAX_ITER = 50  # the shipped problems' SQP steps took 1-10 iterations where the SQP method suits them
DEMOTE_FAILURES, DEMOTE_WINDOW = 3, 10
# qrqp refactors the whole KKT matrix: on the robust CSTR (~2900 variables) a cold step took 5 s against IPOPT's 0.1
MAX_SQP_VARIABLES = 1500
# the elimination's QPs (control/eliminated_sqp.py): the robust CSTR's 3026 variables leave 1586, whose warm
# steps took 13-15 ms compiled and 17 uncompiled against IPOPT's 65-95 (its cold first step goes to IPOPT: 2.4 s
# in qrqp)
MAX_ESQP_VARIABLES = 2000


@dataclass
class Plan:
    """What auto runs: ``name`` the first solver of each step; ``label`` says so in summary.json."""

    name: str  # "sqpmethod", "esqp" (control/eliminated_sqp.py), "qp" (control/nlp_qp.py) or "ipopt"
    compile: bool
    convexify: str  # sqpmethod's convexify_strategy
    max_iter: int
    shooting: str  # "multiple shooting" or "single shooting"
    note: str = ""  # why not compiled, or why IPOPT alone

    @property
    def label(self) -> str:
        if self.name == "ipopt":
            return "ipopt" + (f" ({self.note})" if self.note else "")
        if self.name == "qp":  # control/nlp_qp.py: the note is the route's own label
            return self.note
        how = "compiled" if self.compile else "uncompiled"
        if self.name == "esqp":  # control/eliminated_sqp.py
            return f"SQP {how}, collocation values eliminated ({self.shooting}" + \
                (f"; {self.note}" if self.note else "") + ")"
        return f"sqpmethod {how} ({self.shooting}" + (f"; {self.note}" if self.note else "") + ")"

    def not_compiled(self, why: str) -> "Plan":
        return Plan(self.name, False, self.convexify, self.max_iter, self.shooting, f"not compiled: {why}")

    def noted(self, why: str) -> "Plan":
        """The same plan, ``why`` added to its note."""
        return Plan(self.name, self.compile, self.convexify, self.max_iter, self.shooting,
                    "; ".join(n for n in (self.note, why) if n))


def ipopt_alone(ctrl) -> bool:
    """Whether auto goes to IPOPT before any NLP is built (then x_0 stays a variable, which IPOPT needs on
    the minimum-time problem)."""
    return ctrl.free_dt is not None


def plan(ctrl, model, steps: int | None, variables: int, reduced: int | None = None) -> Plan:
    """The mode auto runs for this controller section and model over ``steps`` samples, on an NLP of
    ``variables`` variables, ``reduced`` of them left in each QP once the collocation values are eliminated
    (control/eliminated_sqp.py; None where they cannot be)."""
    s = ctrl.solver
    single = ctrl.transcription == "single_shooting"
    shooting = "single shooting" if single else "multiple shooting"
    if ctrl.free_dt is not None:
        return Plan("ipopt", False, "", s.max_iter, shooting, "free_dt: the SQP method fails time-optimal problems")
    colloc = model.time == "continuous" and model.discretization.method == "collocation"
    convexify = "none" if (single or colloc) else "eigen-clip"
    fast = _compiled(Plan("sqpmethod", True, convexify, min(s.max_iter, FAST_MAX_ITER), shooting), ctrl, model,
                     steps)
    # the QP each iteration solves: the reduced one where the elimination runs
    size, limit = (reduced, MAX_ESQP_VARIABLES) if reduced is not None else (variables, MAX_SQP_VARIABLES)
    if size > limit:
        return Plan("ipopt", False, "", s.max_iter, shooting, f"{variables} variables: qrqp's QPs are slow there")
    return fast


def _compiled(fast: Plan, ctrl, model, steps: int | None) -> Plan:
    """``fast``, or why it runs uncompiled."""
    s = ctrl.solver
    colloc = model.time == "continuous" and model.discretization.method == "collocation"
    if s.compile is False:
        return fast.not_compiled("compile: false")
    if s.qpsol != "qrqp":
        return fast.not_compiled("qpsol qpoases has no C")
    if model.nz and not colloc:  # as ocp/transcription.py decides
        return fast.not_compiled("the algebraic equations' rootfinder has no C")
    if s.compile is None and os.environ.get("HILO_COMPILE", "1") == "0":
        return fast.not_compiled("HILO_COMPILE=0")
    if s.compile is None and (steps or 0) < COMPILE_STEPS:
        return fast.not_compiled(f"a run of {steps} steps, under {COMPILE_STEPS}")
    from hilo_cli.embedded.toolchain import c_compiler
    from hilo_cli.errors import ToolchainError

    try:
        c_compiler()
    except ToolchainError as e:
        return fast.not_compiled(f"no C compiler ({e})")
    return fast


def ipopt_twin(ctrl):
    """The controller section with IPOPT pinned (the fallback's and a demoted loop's settings)."""
    return ctrl.model_copy(update={"solver": ctrl.solver.model_copy(update={
        "name": "ipopt", "compile": None, "real_time_iteration": False, "options": {}})})


class Demotion:
    """The fast mode's record: ``failed(ok)`` after each of its steps; True once IPOPT should take over."""

    def __init__(self):
        self.recent: deque = deque(maxlen=DEMOTE_WINDOW)
        self.steps = 0
        self.at_step: int | None = None  # the first step IPOPT runs alone

    def failed(self, ok: bool) -> bool:
        self.recent.append(not ok)
        self.steps += 1
        if self.at_step is None and sum(self.recent) >= DEMOTE_FAILURES:
            self.at_step = self.steps
            return True
        return False


def first_line(e: Exception) -> str:
    return (str(e).strip().splitlines() or [type(e).__name__])[0][:120]


def why_uncompiled(e: Exception) -> str:
    """Why auto runs uncompiled after ``e``: C too large to wait for, or the compiler's first line."""
    from hilo_cli.errors import CodeTooLarge

    return str(e) if isinstance(e, CodeTooLarge) else f"compiling failed: {first_line(e)}"
