"""The solver options a spec may set: an allow-list per solver of numeric, boolean and enumerated options,
none of which can name a file, a library, a plugin or code to compile. An option that is not listed is an
error at its key; one that names a file, loads a library or compiles code is refused by name with why.

Keys: for IPOPT and fatrop a plain key is an option of the solver (``tol``) or, for the few listed under
CASADI_NLP, of CasADi's nlpsol; ``ipopt.tol`` says the solver's explicitly. sqpmethod's options are all
CasADi's. For linear MPC, qpOASES and qrqp take plain keys; OSQP, DAQP and HPIPM take their settings as
``osqp.eps_abs``, ``daqp.primal_tol``, ``hpipm.iter_max``.
"""

from __future__ import annotations

import math
from typing import Any

POSITIVE = ("float", 0.0, math.inf, False)  # (kind, lower, upper, lower included)
NONNEGATIVE = ("float", 0.0, math.inf, True)
ANY_FLOAT = ("float", -math.inf, math.inf, True)
COUNT = ("int", 0, 10_000_000)
ITERATIONS = ("int", 1, 10_000_000)
BOOL = ("bool",)
YES_NO = ("enum", ("yes", "no"))


def enum(*values: str) -> tuple:
    return ("enum", values)


IPOPT = {
    **{k: POSITIVE for k in ("tol", "acceptable_tol", "dual_inf_tol", "constr_viol_tol", "compl_inf_tol",
                             "acceptable_dual_inf_tol", "acceptable_constr_viol_tol", "acceptable_compl_inf_tol",
                             "acceptable_obj_change_tol", "max_cpu_time", "max_wall_time", "mu_init", "mu_min",
                             "mu_max", "barrier_tol_factor", "mu_linear_decrease_factor", "warm_start_bound_push",
                             "warm_start_bound_frac",
                             "warm_start_mult_bound_push", "warm_start_slack_bound_push",
                             "warm_start_slack_bound_frac", "bound_push", "bound_frac", "slack_bound_push",
                             "slack_bound_frac", "bound_mult_init_val", "constr_mult_init_max",
                             "nlp_scaling_max_gradient", "mumps_pivtol")},
    **{k: NONNEGATIVE for k in ("bound_relax_factor", "mu_target")},
    "mu_superlinear_decrease_power": ("float", 1.0, 2.0, False),
    **{k: ANY_FLOAT for k in ("obj_scaling_factor", "nlp_lower_bound_inf", "nlp_upper_bound_inf")},
    **{k: COUNT for k in ("max_iter", "acceptable_iter", "max_soc", "watchdog_shortened_iter_trigger",
                          "limited_memory_max_history", "mumps_mem_percent")},
    "print_level": ("int", 0, 12),
    **{k: YES_NO for k in ("sb", "warm_start_init_point", "honor_original_bounds", "expect_infeasible_problem",
                           "start_with_resto", "accept_every_trial_step", "recalc_y", "mehrotra_algorithm",
                           "print_timing_statistics")},
    "mu_strategy": enum("monotone", "adaptive"),
    "mu_oracle": enum("probing", "loqo", "quality-function"),
    "nlp_scaling_method": enum("none", "gradient-based"),
    "hessian_approximation": enum("exact", "limited-memory"),
    "fixed_variable_treatment": enum("make_parameter", "make_constraint", "relax_bounds"),
    "linear_solver": enum("mumps"),  # the others load HSL or Pardiso libraries
}
FATROP = {**{k: POSITIVE for k in ("tol", "acceptable_tol", "mu_init")},
          "max_iter": COUNT, "print_level": ("int", 0, 10)}
CASADI_NLP = {k: BOOL for k in ("bound_consistency", "calc_lam_x", "calc_lam_p")}  # nlpsol's own, any solver
SQPMETHOD = {
    **{k: POSITIVE for k in ("tol_pr", "tol_du", "min_step_size", "beta", "c1", "gamma_0", "gamma_max",
                             "gamma_1_min")},
    "convexify_margin": NONNEGATIVE,
    **{k: COUNT for k in ("max_iter", "max_iter_ls", "merit_memory", "lbfgs_memory", "max_iter_eig", "min_iter")},
    **{k: BOOL for k in ("print_header", "print_iteration", "print_status", "elastic_mode", "init_feasible",
                         "second_order_corrections")},
    "hessian_approximation": enum("exact", "limited-memory"),
    "convexify_strategy": enum("none", "regularize", "eigen-reflect", "eigen-clip"),
    **CASADI_NLP,
}
QPOASES = {
    "printLevel": enum("none", "low", "medium", "high", "tabular", "debug_iter"),
    "nWSR": COUNT, "max_schur": COUNT, "numRefinementSteps": COUNT, "numRegularisationSteps": COUNT,
    "enableDriftCorrection": COUNT, "enableCholeskyRefactorisation": COUNT,
    **{k: POSITIVE for k in ("CPUtime", "terminationTolerance", "boundTolerance", "boundRelaxation", "epsNum",
                             "epsDen", "epsRegularisation", "epsIterRef", "epsFlipping", "epsLITests",
                             "epsNZCTests", "initialRamping", "finalRamping", "initialFarBounds", "growFarBounds",
                             "maxPrimalJump", "maxDualJump")},
    **{k: BOOL for k in ("sparse", "schur", "enableRamping", "enableFarBounds", "enableFlippingBounds",
                         "enableRegularisation", "enableFullLITests", "enableNZCTests", "enableEqualities",
                         "enableInertiaCorrection")},
    "hessian_type": enum("unknown", "posdef", "semidef", "indef", "zero", "identity"),
}
QRQP = {"max_iter": COUNT, "constr_viol_tol": POSITIVE, "dual_inf_tol": POSITIVE, "min_lam": NONNEGATIVE,
        **{k: BOOL for k in ("print_header", "print_iter", "print_info", "print_lincomb")}}
OSQP = {  # as osqp.<name>
    **{k: POSITIVE for k in ("eps_abs", "eps_rel", "eps_prim_inf", "eps_dual_inf", "rho", "sigma", "alpha")},
    **{k: COUNT for k in ("max_iter", "polish_refine_iter", "adaptive_rho_interval", "check_termination", "scaling")},
    **{k: BOOL for k in ("polish", "adaptive_rho", "scaled_termination", "verbose")},
}
DAQP = {**{k: POSITIVE for k in ("primal_tol", "dual_tol", "zero_tol", "pivot_tol", "progress_tol", "fval_bound",
                                 "eps_prox", "eta_prox", "rho_soft", "rel_subopt", "abs_subopt")},
        **{k: COUNT for k in ("cycle_tol", "iter_limit")}}
HPIPM = {"mode": enum("speed_abs", "speed", "balance", "robust"), "iter_max": COUNT, "warm_start": COUNT,
         **{k: POSITIVE for k in ("alpha_min", "mu0", "res_g_max", "res_b_max", "res_d_max", "res_m_max",
                                  "reg_prim")},
         "pred_corr": COUNT}

# solver name -> (options by plain key, options by "<solver>.<key>", prefix)
NLP_SOLVERS = {"ipopt": (CASADI_NLP, IPOPT), "fatrop": (CASADI_NLP, FATROP), "sqpmethod": (SQPMETHOD, {})}
QP_SOLVERS = {"qpoases": (QPOASES, {}), "qrqp": (QRQP, {}), "osqp": ({}, OSQP), "daqp": ({}, DAQP),
              "hpipm": ({}, HPIPM), "generated": ({}, {}), "auto": ({}, {})}

# options that name files, load libraries or plugins, or compile code: refused by name, whatever the solver
_FILES = "names a file hilo would write or read outside the spec's folder"
_LIBRARY = "loads a shared library or plugin by name"
_COMPILE = "makes CasADi generate and compile code"
REFUSED = {
    "output_file": _FILES, "option_file_name": _FILES, "file_print_level": _FILES, "file_append": _FILES,
    "print_options_documentation": _FILES, "dump": _FILES, "dump_dir": _FILES, "dump_in": _FILES,
    "dump_out": _FILES, "dump_format": _FILES, "hsllib": _LIBRARY, "pardisolib": _LIBRARY,
    "linsol_plugin": _LIBRARY, "jit": _COMPILE, "jit_options": _COMPILE, "compiler": _COMPILE,
    "jit_name": _COMPILE, "jit_temp_suffix": _COMPILE, "jit_cleanup": _COMPILE, "jit_serialize": _COMPILE,
}


def _check_value(kind: tuple, value: Any) -> str | None:
    """None when ``value`` fits ``kind``, else what was expected."""
    is_number = isinstance(value, (int, float)) and not isinstance(value, bool)
    if kind[0] == "float":
        _, lo, hi, closed = kind
        if not is_number or not math.isfinite(value):
            return "a finite number"
        if value < lo or (value == lo and not closed) or value > hi:
            return f"a number {'>=' if closed else '>'} {lo:g}" + (f" and <= {hi:g}" if hi < math.inf else "")
        return None
    if kind[0] == "int":
        _, lo, hi = kind
        if not isinstance(value, int) or isinstance(value, bool) or not lo <= value <= hi:
            return f"a whole number from {lo} to {hi}"
        return None
    if kind[0] == "bool":
        return None if isinstance(value, bool) else "true or false"
    return None if value in kind[1] else "one of " + ", ".join(repr(v) for v in kind[1])


def option_problem(solver: str, key: str, value: Any, table: dict) -> str | None:
    """What is wrong with the option ``key: value`` for ``solver`` (table: NLP_SOLVERS or QP_SOLVERS), or
    None when it is allowed."""
    plain, prefixed = table[solver]
    name = key.split(".", 1)[1] if key.startswith(solver + ".") else key
    if name in REFUSED:
        return f"the option '{name}' {REFUSED[name]}, which a spec may not do"
    if key.startswith(solver + "."):
        allowed = prefixed if prefixed else plain
    else:
        allowed = {**plain, **(prefixed if table is NLP_SOLVERS else {})}
    if name not in allowed:
        import difflib

        close = difflib.get_close_matches(name, list(allowed), n=1, cutoff=0.6)
        form = f" (written {solver}.<name>)" if prefixed and table is QP_SOLVERS else ""
        return f"'{key}' is not an option hilo lets a spec set for {solver}{form}: " + \
            (f"did you mean '{close[0]}'?" if close else "docs/spec-reference.md lists those it does")
    expected = _check_value(allowed[name], value)
    return None if expected is None else f"option '{key}' expects {expected}, got {value!r}"
