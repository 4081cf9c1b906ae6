"""The options of NMPC's NLP solver (IPOPT, fatrop or CasADi's SQP method) from the spec's solver section:
hilo's defaults, the warm-start settings, and the user's options laid over them."""

from __future__ import annotations

from hilo_cli.control.qp_options import qp_options
from hilo_cli.ocp.transcription import Transcription
from hilo_cli.spec.solver_options import CASADI_NLP


def solver_options(ctrl, tr: Transcription, warm: bool, plan=None) -> tuple[str, dict]:
    """The plugin's name and nlpsol's options; ``warm``: for solves that start from a previous solution;
    ``plan``: auto's choice (control/solver_auto.py), which names the solver, its iterations and its Hessian."""
    s = ctrl.solver
    if plan is not None:
        s = s.model_copy(update={"name": plan.name, "max_iter": plan.max_iter})
    opts: dict = {"print_time": False, "expand": s.expand and not tr.uses_rootfinder, "error_on_fail": False}
    plugin: dict = {}
    if s.name == "ipopt":
        plugin = {"print_level": 0, "sb": "yes", "tol": s.tol, "max_iter": s.max_iter, "bound_relax_factor": 0.0}
        if warm:
            # the barrier starts at 1e-8: against 1e-5, iterations fell from 914 to 536 on the robust CSTR, 479 to
            # 211 on the bike set point, 364 to 275 on the cart-pole, with the same closed loops and no failure
            plugin.update({"warm_start_init_point": "yes", "warm_start_bound_push": 1e-9,
                           "warm_start_mult_bound_push": 1e-9, "mu_init": 1e-8})
    elif s.name == "fatrop":
        opts.update({"structure_detection": "auto", "equality": tr.equality})
        plugin = {"print_level": 0, "tol": s.tol, "max_iter": s.max_iter}
    else:
        opts.update({"qpsol": s.qpsol, "qpsol_options": qp_options(s.qpsol, min(s.tol, 1e-10), sparse=True),
                     "print_header": False, "print_iteration": False, "print_status": False,
                     "tol_pr": s.tol, "tol_du": s.tol, "max_iter": 1 if s.real_time_iteration else s.max_iter,
                     # an indefinite Hessian (any nonconvex problem) makes the QP nonconvex, which qrqp cannot
                     # solve: clip its negative eigenvalues (block by block, cheap on small problems). On the
                     # dense Hessian of single shooting CasADi's convexification broke the solve (no status)
                     "convexify_strategy": plan.convexify if plan is not None else
                     "none" if tr.single else "eigen-clip"})
    for key, val in s.options.items():  # checked against spec/solver_options.py's allow-lists
        if key in CASADI_NLP or s.name == "sqpmethod":
            opts[key] = val
        else:
            plugin[key.removeprefix(s.name + ".")] = val
    if plugin:
        opts[s.name] = plugin
    return s.name, opts
