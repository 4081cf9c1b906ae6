"""Small helpers shared by the tests: build a problem from spec text."""

from pathlib import Path

from hilo_cli.load.yaml_reader import parse_text
from hilo_cli.loop.problem import Problem, build_problem
from hilo_cli.spec import parse_spec

ROOT = Path(__file__).resolve().parent.parent
PROBLEMS = ROOT / "problems"


def problem_from_text(text: str, base_dir: Path = Path("."), name: str = "test.yaml") -> Problem:
    data, smap = parse_text(text, name)
    return build_problem(parse_spec(data, smap), smap, base_dir / name, "0" * 64)


# A three-state, two-input discrete linear system with coupled weights, shared by the LQ tests
LQ_A = [[1.0, 0.1, 0.0], [0.0, 1.0, 0.1], [0.05, -0.1, 0.95]]
LQ_B = [[0.0, 0.01], [0.1, 0.0], [0.02, 0.1]]
LQ_Q = [[2.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.5]]
LQ_R = [[0.3, 0.05], [0.05, 0.2]]


def linear_spec(controller: str, bounds: str = "") -> str:
    """A spec of the LQ test system with the given controller section; ``bounds`` go on the input u1."""
    return f"""hilo: 1
name: lin
model:
  time: discrete
  dt: 0.1
  states: {{x1: {{}}, x2: {{}}, x3: {{}}}}
  inputs: {{u1: {{{bounds}}}, u2: {{}}}}
  linear:
    A: {matrix_text(LQ_A)}
    B: {matrix_text(LQ_B)}
controller:
{controller}
"""


def matrix_text(M) -> str:
    """A matrix as a YAML flow list of rows, every float written so that it round-trips."""
    import numpy as np

    return "[" + ", ".join("[" + ", ".join(repr(float(v)) for v in r) + "]" for r in np.atleast_2d(M)) + "]"


def bvls_reference(A, B, Q, R, P, x0, N, lb, ub):
    """The finite-horizon linear-quadratic problem with input bounds, condensed to bounded linear least
    squares and solved exactly by scipy's BVLS: an independent reference for MPC solutions."""
    import numpy as np
    import scipy.linalg as sl
    from scipy.optimize import lsq_linear

    nx, nu = B.shape
    LQ, LR, LP = sl.cholesky(Q), sl.cholesky(R), sl.cholesky(P)
    Phi = [np.linalg.matrix_power(A, k) for k in range(N + 1)]  # x_k = A^k x0 + sum_j A^(k-1-j) B u_j
    M, rhs = [], []
    for k in range(N + 1):
        G = np.zeros((nx, N * nu))
        for j in range(k):
            G[:, j * nu:(j + 1) * nu] = Phi[k - 1 - j] @ B
        L = LP if k == N else LQ
        M.append(L @ G)
        rhs.append(-L @ Phi[k] @ x0)
    for j in range(N):
        G = np.zeros((nu, N * nu))
        G[:, j * nu:(j + 1) * nu] = LR
        M.append(G)
        rhs.append(np.zeros(nu))
    res = lsq_linear(np.vstack(M), np.concatenate(rhs), bounds=(np.tile(lb, N), np.tile(ub, N)), method="bvls",
                     tol=1e-14)
    return res.x.reshape(N, nu)


class ExactQP:
    """The condensed QP solved exactly by qpOASES (an independent reference for the generated solvers); the
    CasADi solver is built once and called per state: exact(x0) -> (U, success)."""

    def __init__(self, qp):
        import casadi as ca

        self.qp = qp
        self.solver = ca.conic("exact", "qpoases", {"h": ca.DM(qp.H).sparsity(), "a": ca.DM(qp.E).sparsity()},
                               {"printLevel": "none", "error_on_fail": False})

    def __call__(self, x0):
        import numpy as np

        qp = self.qp
        lb, ub = qp.bounds(x0)
        sol = self.solver(h=qp.H, g=qp.gradient(x0), a=qp.E, lbx=qp.u_lb, ubx=qp.u_ub, lba=lb, uba=ub)
        return np.array(sol["x"]).ravel(), bool(self.solver.stats()["success"])
