"""The chain of masses (bench/chain_spec.py) for the scaling benchmark: the plant, the QP and NLP peers, and
hilo built from the spec text; each controller offers step(x) -> u, reset() and ok().

The chain is rebuilt here from its physics, not from hilo: M unit masses between two walls, unit springs
between neighbours and to the walls, no damping, a force on masses 1, 3, 5, ...; x = (p_1..p_M, v_1..v_M).
Continuous dx/dt = Ac x + Bc u, sampled by a zero-order hold (scipy's expm of the augmented matrix) at dt 0.5;
the plant is that exact sampled system, the same for every tool. Q = I, R = I, P = the DARE solution of the
sampled system (scipy), |u| <= 0.5, |p| <= 4 at stages 1..N.

Peers:
  OsqpChain    OSQP on the sparse QP in (x_0..x_N, u_0..u_{N-1}), x_0 fixed by equality rows, warm started
  HpipmChain   HPIPM through CasADi's conic plugin, variables interleaved (x_0, u_0, x_1, ..., x_N) and the
               plugin's N/nx/nu/ng options given, so it needs no structure detection
  DoMpcChain   do-mpc on the continuous model, orthogonal collocation (Radau, degree 3), IPOPT
  RockitChain  rockit, multiple shooting with one RK4 step per interval, fatrop
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np
import scipy.linalg as sl
import scipy.sparse as sp

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "bench"))
from chain_spec import DT, P_MAX, U_MAX, actuated, chain_spec, initial_positions  # noqa: E402


class Chain:
    """The chain's matrices, weights, bounds and start, from the physics."""

    def __init__(self, masses: int, horizon: int):
        M = self.M = masses
        self.N = horizon
        self.nx, forced = 2 * M, actuated(M)
        self.nu = len(forced)
        K = -2.0 * np.eye(M) + np.eye(M, k=1) + np.eye(M, k=-1)  # springs: p_{i-1} - 2 p_i + p_{i+1}
        self.Ac = np.block([[np.zeros((M, M)), np.eye(M)], [K, np.zeros((M, M))]])
        self.Bc = np.zeros((self.nx, self.nu))
        for j, mass in enumerate(forced):
            self.Bc[M + mass - 1, j] = 1.0
        self.A, self.B = zoh(self.Ac, self.Bc, DT)
        self.Q, self.R = np.eye(self.nx), np.eye(self.nu)
        self.P = sl.solve_discrete_are(self.A, self.B, self.Q, self.R)
        self.x0 = np.concatenate([initial_positions(M), np.zeros(M)])
        self.x_lb = np.concatenate([-P_MAX * np.ones(M), -np.inf * np.ones(M)])
        self.x_ub = -self.x_lb
        self.u_lb, self.u_ub = -U_MAX * np.ones(self.nu), U_MAX * np.ones(self.nu)

    def plant(self, x, u):
        return self.A @ x + self.B @ u

    def stage_cost(self, x, u) -> float:
        return float(x @ self.Q @ x + u @ self.R @ u)


def zoh(Ac, Bc, dt):
    n, m = Bc.shape
    E = sl.expm(np.block([[Ac, Bc], [np.zeros((m, n + m))]]) * dt)
    return E[:n, :n], E[:n, n:]


class OsqpChain:
    def __init__(self, ch: Chain, eps: float = 1e-9):
        import osqp

        N, nx, nu = ch.N, ch.nx, ch.nu
        self.ch = ch
        Hx = sp.block_diag([sp.kron(sp.eye(N), ch.Q), ch.P])
        H = sp.block_diag([Hx, sp.kron(sp.eye(N), ch.R)], format="csc") * 2.0
        # x_{k+1} - A x_k - B u_k = 0 (k < N), x_0 = x_hat
        Ax = sp.kron(sp.eye(N + 1), -sp.eye(nx)) + sp.kron(sp.eye(N + 1, k=-1), ch.A)
        Bu = sp.kron(sp.vstack([sp.csc_matrix((1, N)), sp.eye(N)]), ch.B)
        Aeq = sp.hstack([Ax, Bu])
        Aineq = sp.eye((N + 1) * nx + N * nu)
        self.Acon = sp.vstack([Aeq, Aineq], format="csc")
        lx = np.concatenate([np.full(nx, -np.inf)] + [ch.x_lb] * N)
        ux = np.concatenate([np.full(nx, np.inf)] + [ch.x_ub] * N)
        self.l = np.concatenate([np.zeros((N + 1) * nx), lx, np.tile(ch.u_lb, N)])
        self.u = np.concatenate([np.zeros((N + 1) * nx), ux, np.tile(ch.u_ub, N)])
        self.n_w, self.nx_all = (N + 1) * nx + N * nu, (N + 1) * nx
        self.settings = dict(verbose=False, eps_abs=eps, eps_rel=eps, polish=True, max_iter=20000, warm_starting=True)
        self.H = H
        self.solver = osqp.OSQP()
        self.solver.setup(H, np.zeros(self.n_w), self.Acon, self.l, self.u, **self.settings)
        self.status = None

    def reset(self):
        self.solver.warm_start(x=np.zeros(self.n_w), y=np.zeros(self.Acon.shape[0]))

    def step(self, x):
        nx = self.ch.nx
        self.l[:nx] = -x
        self.u[:nx] = -x
        self.solver.update(l=self.l, u=self.u)
        res = self.solver.solve(raise_error=False)
        self.status = res.info.status
        return np.array(res.x[self.nx_all:self.nx_all + self.ch.nu])

    def ok(self):
        return self.status in ("solved",)


class HpipmChain:
    def __init__(self, ch: Chain, tol: float = 1e-8, inf: float = 1e3):
        N, nx, nu = ch.N, ch.nx, ch.nu
        self.ch = ch
        blk = nx + nu
        n_w = N * blk + nx
        H = np.zeros((n_w, n_w))
        A = np.zeros((N * nx, n_w))
        for k in range(N):
            o = k * blk
            H[o:o + nx, o:o + nx] = 2 * ch.Q
            H[o + nx:o + blk, o + nx:o + blk] = 2 * ch.R
            A[k * nx:(k + 1) * nx, o:o + nx] = ch.A
            A[k * nx:(k + 1) * nx, o + nx:o + blk] = ch.B
            A[k * nx:(k + 1) * nx, o + blk:o + blk + nx] = -np.eye(nx)
        H[N * blk:, N * blk:] = 2 * ch.P
        self.H, self.Acon = ca.DM(sp.csc_matrix(H)), ca.DM(sp.csc_matrix(A))
        opts = {"N": N, "nx": [nx] * (N + 1), "nu": [nu] * N + [0], "ng": [0] * (N + 1), "error_on_fail": False,
                "inf": inf,
                "hpipm": {"mode": "robust", "iter_max": 100, "res_g_max": tol, "res_b_max": tol, "res_d_max": tol,
                          "res_m_max": tol}}
        self.solver = ca.conic("chain_hpipm", "hpipm", {"h": self.H.sparsity(), "a": self.Acon.sparsity()}, opts)
        self.lbx = np.concatenate([np.concatenate([ch.x_lb, ch.u_lb])] * N + [ch.x_lb])
        self.ubx = np.concatenate([np.concatenate([ch.x_ub, ch.u_ub])] * N + [ch.x_ub])
        self.zeros = np.zeros(N * nx)
        self.g = np.zeros(n_w)
        self.n_w = n_w
        self.reset()

    def reset(self):
        self.w = np.zeros(self.n_w)

    def step(self, x):
        nx = self.ch.nx
        self.lbx[:nx] = x
        self.ubx[:nx] = x
        sol = self.solver(h=self.H, g=self.g, a=self.Acon, lbx=self.lbx, ubx=self.ubx, lba=self.zeros,
                          uba=self.zeros, x0=self.w)
        self.w = np.array(sol["x"]).ravel()
        return self.w[nx:nx + self.ch.nu].copy()

    def ok(self):
        return bool(self.solver.stats().get("success", False))


class DoMpcChain:
    def __init__(self, ch: Chain):
        import do_mpc

        self.ch = ch
        model = do_mpc.model.Model("continuous", "SX")
        x = model.set_variable("_x", "x", (ch.nx, 1))
        u = model.set_variable("_u", "u", (ch.nu, 1))
        model.set_rhs("x", ca.mtimes(ca.DM(ch.Ac), x) + ca.mtimes(ca.DM(ch.Bc), u))
        model.setup()
        mpc = do_mpc.controller.MPC(model)
        s = mpc.settings
        s.n_horizon, s.t_step, s.store_full_solution = ch.N, DT, False
        s.state_discretization, s.collocation_type, s.collocation_deg, s.collocation_ni = "collocation", "radau", 3, 1
        s.nlpsol_opts = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": 0}
        mpc.set_objective(lterm=ca.sumsqr(x) + ca.sumsqr(u), mterm=ca.bilin(ca.DM(ch.P), x, x))
        mpc.set_rterm(u=0.0)
        mpc.bounds["lower", "_u", "u"], mpc.bounds["upper", "_u", "u"] = ch.u_lb, ch.u_ub
        mpc.bounds["lower", "_x", "x"], mpc.bounds["upper", "_x", "x"] = ch.x_lb, ch.x_ub
        mpc.setup()
        self.mpc = mpc
        self.reset()

    def reset(self):
        mpc = self.mpc
        mpc.reset_history()
        mpc.x0 = self.ch.x0
        mpc.u0 = np.zeros(self.ch.nu)
        mpc.set_initial_guess()
        mpc.flags["initial_run"] = False  # do-mpc's flag: the next solve starts without the previous multipliers

    def step(self, x):
        return np.array(self.mpc.make_step(np.asarray(x).reshape(-1, 1))).ravel()

    def ok(self):
        return bool(self.mpc.solver_stats.get("success", False))


class RockitChain:
    def __init__(self, ch: Chain):
        from rockit import MultipleShooting, Ocp

        self.ch = ch
        N, M = ch.N, ch.M
        ocp = Ocp(T=N * DT)
        x = ocp.state(ch.nx)
        u = ocp.control(ch.nu)
        ocp.set_der(x, ca.mtimes(ca.DM(ch.Ac), x) + ca.mtimes(ca.DM(ch.Bc), u))
        ocp.add_objective(ocp.sum(ca.sumsqr(x) + ca.sumsqr(u)) + ocp.at_tf(ca.bilin(ca.DM(ch.P), x, x)))
        X0 = ocp.parameter(ch.nx)
        ocp.set_value(X0, ch.x0)
        ocp.subject_to(ocp.at_t0(x) == X0)
        ocp.subject_to(-U_MAX <= (u <= U_MAX))
        ocp.subject_to(-P_MAX <= (x[:M] <= P_MAX), include_first=False)
        ocp.solver("fatrop", {"structure_detection": "auto", "expand": True, "print_time": False,
                              "fatrop": {"print_level": 0}})
        ocp.method(MultipleShooting(N=N, M=1, intg="rk"))
        xs = ocp.sample(x, grid="control")[1]
        us = ocp.sample(u, grid="control-")[1]
        self.fn = ocp.to_function("chain", [X0, xs, us], [us, xs])
        self.reset()

    def reset(self):
        self.xs = np.tile(self.ch.x0, (self.ch.N + 1, 1)).T
        self.us = np.zeros((self.ch.nu, self.ch.N))

    def step(self, x):
        us, xs = self.fn(x, self.xs, self.us)
        us, xs = np.array(us).reshape(self.ch.nu, -1), np.array(xs).reshape(self.ch.nx, -1)
        self.xs = np.hstack([xs[:, 1:], xs[:, -1:]])  # warm start: the solution shifted by one interval
        self.us = np.hstack([us[:, 1:], us[:, -1:]])
        return us[:, 0].copy()

    def ok(self):
        return None  # a rockit to_function hides its solver's statistics


class HiloChain:
    """hilo's controller of chain_spec(masses, horizon, controller) with --set overrides (sizes beyond hilo's
    limits allowed, as with --allow-large)."""

    def __init__(self, ch: Chain, controller: str, overrides: list[str], steps: int):
        sys.path.insert(0, str(ROOT))
        from hilo_cli.control.base import build_controller
        from hilo_cli.loop.problem import load_problem

        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / f"chain_{ch.M}_{controller}.yaml"
            path.write_text(chain_spec(ch.M, ch.N, controller, steps=steps))
            self.problem = load_problem(path, list(overrides), allow_large=True)
        self.c = build_controller(self.problem)
        self.last = None

    def reset(self):
        if hasattr(self.c, "reset"):
            self.c.reset()

    def step(self, x):
        u, info = self.c.solve(np.asarray(x, float))
        self.last = info
        return np.asarray(u, float).ravel()

    def ok(self):
        return bool(self.last.success)

    def mode(self):
        return getattr(self.last, "mode", "") or getattr(self.c, "mode", "")
