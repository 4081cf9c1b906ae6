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
        "hpipm": {"hpipm": {"print_level": 0}, "error_on_fail": False},
    }[name]
    base.update(user or {})
    return base
