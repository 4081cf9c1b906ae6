"""Small helpers shared by the tests: build a problem from spec text, and independent references."""

import csv
import functools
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

    def root(M):  # L with L'L = M, for a positive semidefinite M too
        w, V = np.linalg.eigh(np.asarray(M, float))
        return np.diag(np.sqrt(np.clip(w, 0.0, None))) @ V.T

    nx, nu = B.shape
    LQ, LR, LP = root(Q), sl.cholesky(R), root(P)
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


def lateral_matrices():
    """The car of problems/lateral_car_hil.yaml: its continuous matrices written out by hand and sampled by
    scipy (not by hilo)."""
    import numpy as np
    import scipy.linalg as sl

    vx, Iz, lf, lr, Cf, Cr = 1.5, 27.8e-6, 0.029, 0.033, 0.5942, 0.7462
    Ac = np.array([[0, vx, 0], [0, 0, 1], [0, 0, -(lf * lf * Cf + lr * lr * Cr) / (vx * Iz)]])
    Bc = np.array([[0], [0], [lf * Cf / Iz]])
    M = sl.expm(np.block([[Ac, Bc], [np.zeros((1, 4))]]) * 0.015)
    return M[:3, :3], M[:3, 3:]


def sparse_solution(A, B, Q, R, P, N, x0, ulb, uub, xlb, xub, c=None, solver="daqp"):
    """The MPC with the states as variables and the dynamics x+ = A x + B u + c as equalities (a formulation of
    its own, not hilo's), solved by DAQP or qpOASES (qrqp reported success on this ill-conditioned sparse problem
    with a point that broke the psi bound by 0.08)."""
    import casadi as ca
    import numpy as np

    nx, nu = B.shape
    c = np.zeros(nx) if c is None else np.asarray(c, float)
    X = [ca.SX.sym(f"x{k}", nx) for k in range(N + 1)]
    U = [ca.SX.sym(f"u{k}", nu) for k in range(N)]
    J, g, lbg, ubg = 0, [X[0] - x0], [np.zeros(nx)], [np.zeros(nx)]
    for k in range(N):
        J += ca.bilin(ca.DM(Q), X[k], X[k]) + ca.bilin(ca.DM(R), U[k], U[k])
        g.append(X[k + 1] - ca.mtimes(ca.DM(A), X[k]) - ca.mtimes(ca.DM(B), U[k]) - c)
        lbg.append(np.zeros(nx))
        ubg.append(np.zeros(nx))
    J += ca.bilin(ca.DM(P), X[N], X[N])
    w = ca.vertcat(*[v for k in range(N) for v in (X[k], U[k])], X[N])
    lbw = np.concatenate([np.concatenate([np.full(nx, -np.inf) if k == 0 else xlb, ulb]) for k in range(N)] + [xlb])
    ubw = np.concatenate([np.concatenate([np.full(nx, np.inf) if k == 0 else xub, uub]) for k in range(N)] + [xub])
    opts = {"printLevel": "none"} if solver == "qpoases" else {}
    qp = ca.qpsol("sparse", solver, {"x": w, "f": J, "g": ca.vertcat(*g)}, opts)
    sol = qp(lbx=lbw, ubx=ubw, lbg=np.concatenate(lbg), ubg=np.concatenate(ubg))
    assert qp.stats()["success"]
    wv = np.array(sol["x"]).ravel()
    Us = np.concatenate([wv[k * (nx + nu) + nx:(k + 1) * (nx + nu)] for k in range(N)])
    return Us, float(sol["f"])


@functools.lru_cache(maxsize=None)
def lateral_reference_loop():
    """The closed loop of problems/lateral_car_hil.yaml computed without hilo: the hand-sampled model,
    DARE terminal weight from scipy, the sparse QP solved by qpOASES each step, 200 steps from x0.
    Returns X (201 x 3), U (200 x 1) and the stage-cost sum."""
    import numpy as np
    import scipy.linalg as sl

    A, B = lateral_matrices()
    Q, R = np.diag([10.0, 1.0, 0.01]), np.eye(1)
    P = sl.solve_discrete_are(A, B, Q, R)
    x, X, U = np.array([0.3, 0.0, 0.0]), [], []
    for _ in range(200):
        Us, _ = sparse_solution(A, B, Q, R, P, 20, x, np.array([-0.1]), np.array([0.1]),
                                np.array([-np.inf, -0.1, -np.inf]), np.array([np.inf, 0.1, np.inf]), solver="qpoases")
        X.append(x)
        U.append(Us[:1])
        x = A @ x + B @ Us[:1]
    X.append(x)
    X, U = np.array(X), np.array(U)
    cost = float(np.einsum("ki,ij,kj->", X[:-1], Q, X[:-1]) + np.einsum("ki,ij,kj->", U, R, U))
    return X, U, cost


def fgm_reference(qp, x0, outer, inner):
    """The method written out in NumPy from its definition (augmented Lagrangian on the rows E, Nesterov's
    fast gradient method with constant momentum on the input box inside), from a cold start."""
    import numpy as np

    H, E = qp.H, qp.E
    mu = np.linalg.eigvalsh(H)[-1] / np.linalg.eigvalsh(E.T @ E)[-1]
    L = np.linalg.eigvalsh(H + mu * E.T @ E)[-1]
    m = np.linalg.eigvalsh(H)[0]
    beta = (np.sqrt(L) - np.sqrt(m)) / (np.sqrt(L) + np.sqrt(m))
    g, (lb, ub) = qp.gradient(x0), qp.bounds(x0)
    U = np.clip(np.zeros(H.shape[0]), qp.u_lb, qp.u_ub)
    y = np.zeros(E.shape[0])

    def multipliers(V):  # the gradient of the penalty term with respect to E V, for the multipliers y
        s = E @ V + y / mu
        return mu * (s - np.clip(s, lb, ub))

    for _ in range(outer):
        z, prev = U.copy(), U.copy()
        for _ in range(inner):
            nxt = np.clip(z - (g + H @ z + E.T @ multipliers(z)) / L, qp.u_lb, qp.u_ub)
            z, prev = nxt + beta * (nxt - prev), nxt
        U = prev
        y = multipliers(U)
    return U


# HILO-MPC's CSTR of its estimator examples (Schaffner-Zeitz constants as in the estimation issue); the
# temperature-like state x2 is measured
CSTR = """hilo: 1
name: cstr
model:
  dt: 0.1
  states: {x1: {}, x2: {}}
  inputs: {u: {}}
  parameters: {a1: {value: 0.2674}, a2: {value: 1.815}, b1: {value: 1.05e14}, b2: {value: 4.92e13},
               g: {value: 1.5476}, E: {value: 34.2583}}
  equations: |
    dx1/dt = -a1*x1 + b1*exp(-E/(1 + x2))*(1 - x1)
    dx2/dt = -a2*x2 + b2*exp(-E/(1 + x2))*(1 - x1) + g*u
  outputs:
    y: {expr: x2}
  x0: {x1: 0.5, x2: 0}
  discretization: {method: rk4}
"""


SMD_MODEL = """hilo: 1
name: smd
model:
  dt: 0.015
  states: {x0: {}, x1: {}}
  inputs: {u: {min: -20, max: 15}}
  equations: |
    dx0/dt = x1
    dx1/dt = u - 2*x0 - 0.8*x1
  x0: {x0: 10, x1: 0}
"""  # the paper's spring-damper (problems/smd_learned_mpc.yaml's model)


def table(path):
    """A CSV file as columns of floats (an empty cell: NaN)."""
    import numpy as np

    with open(path) as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) if r[k] else np.nan for r in rows]) for k in rows[0]}
