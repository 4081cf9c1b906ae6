"""The options hilo gives CasADi's QP solvers (silent, no exception on failure, tight tolerances), for
linear MPC's QP and for the QPs inside NMPC's SQP method; user options are laid over them."""

from __future__ import annotations


def qp_options(name: str, tol: float = 1e-9, sparse: bool = False, user: dict | None = None) -> dict:
    """``tol`` is the accuracy asked of OSQP (the others are exact active-set or interior-point methods with
    their own tight defaults); ``sparse`` makes qpOASES use its sparse linear algebra."""
    base = {
        "qrqp": {"print_iter": False, "print_header": False, "print_info": False, "error_on_fail": False},
        "qpoases": {"printLevel": "none", "error_on_fail": False, **({"sparse": True} if sparse else {})},
        "osqp": {"osqp": {"verbose": False, "eps_abs": tol, "eps_rel": tol, "polish": True, "max_iter": 20000},
                 "error_on_fail": False},
        "daqp": {"error_on_fail": False},
        "hpipm": {"hpipm": {"iter_max": 200, "res_g_max": 1e-6, "res_b_max": 1e-6, "res_d_max": 1e-6,
                            "res_m_max": 1e-6}, "error_on_fail": False},
    }[name]
    for key, value in (user or {}).items():  # checked against spec/solver_options.py's allow-lists
        if key.startswith(name + "."):  # osqp.eps_abs: a setting of the solver itself
            base.setdefault(name, {})[key.split(".", 1)[1]] = value
        else:
            base[key] = value
    return base
