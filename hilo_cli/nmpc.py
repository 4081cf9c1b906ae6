"""NMPC by multiple shooting: the NLP is built once, solved by IPOPT each step, warm started by a shift.

Decision variables, stage by stage: x_k, z_k (DAEs), u_k and, for collocation, the collocation values V_k;
then x_N (and z_N). Constraints: x_0 = x_hat, the discretization's gap (or collocation) equations, the
algebraic equations at the nodes, path constraints (with inputs at k = 0..N-1, without at k = 1..N) and
terminal constraints. The cost is sum_{k<N} l(t_k, x_k, z_k, u_k, p) + e(t_N, x_N, z_N, p).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from hilo_cli.discretization import Collocation, step_function
from hilo_cli.dynamics import DynamicModel
from hilo_cli.objective import ControlObjective

# nlpsol options that belong to CasADi itself rather than to IPOPT
CASADI_OPTIONS = {"print_time", "expand", "jit", "jit_options", "compiler", "record_time", "bound_consistency",
                  "calc_lam_p", "calc_lam_x", "error_on_fail", "verbose_init"}
IPOPT_DEFAULTS = {"print_level": 0, "sb": "yes", "tol": 1e-8, "bound_relax_factor": 0.0}


@dataclass
class SolveInfo:
    success: bool
    status: str
    iterations: int
    solve_time: float  # seconds, wall clock around the solver call
    cost: float


class _Layout:
    """Labels of the entries of a stacked vector, for slicing and for the warm-start shift."""

    def __init__(self):
        self.labels: list[tuple] = []
        self.parts: list = []

    def add(self, expr, k: int, name: str) -> slice:
        start = len(self.labels)
        n = expr.shape[0]
        self.labels.extend((k, name, j) for j in range(n))
        self.parts.append(expr)
        return slice(start, start + n)

    def shift_map(self) -> np.ndarray:
        """For each entry the index of the entry one stage later with the same name, else itself."""
        index = {lab: i for i, lab in enumerate(self.labels)}
        return np.array([index.get((k + 1, name, j), i) for i, (k, name, j) in enumerate(self.labels)], dtype=int)


class NMPC:
    def __init__(self, model: DynamicModel, objective: ControlObjective, ctrl):
        self.model, self.objective, self.N = model, objective, ctrl.horizon
        self.warm_start = ctrl.warm_start
        m, N, dt = model, ctrl.horizon, model.dt
        disc = m.discretization
        colloc = m.time == "continuous" and disc.method == "collocation"
        coll = Collocation(m, disc.degree, disc.scheme, disc.substeps, dt) if colloc else None
        step = None if colloc else step_function(m)
        x0p, pp, t0p = ca.MX.sym("x0", m.nx), ca.MX.sym("p", m.np_), ca.MX.sym("t0")
        X = [ca.MX.sym(f"x_{k}", m.nx) for k in range(N + 1)]
        Z = [ca.MX.sym(f"z_{k}", m.nz) for k in range(N + 1)]
        U = [ca.MX.sym(f"u_{k}", m.nu) for k in range(N)]
        V = [ca.MX.sym(f"v_{k}", coll.nv) for k in range(N)] if colloc else []
        w, g = _Layout(), _Layout()
        lbw, ubw, lbg, ubg = [], [], [], []
        galg = ca.Function("galg", [m.t, m.x, m.z, m.u, m.p], [m.g])
        path, final = objective.path, objective.final
        inf = np.full(m.nx, np.inf)

        def var(expr, k, name, lb, ub):
            w.add(expr, k, name)
            lbw.append(lb)
            ubw.append(ub)

        def con(expr, k, name, lb, ub):
            g.add(expr, k, name)
            lbg.append(np.broadcast_to(lb, (expr.shape[0],)))
            ubg.append(np.broadcast_to(ub, (expr.shape[0],)))

        J = 0
        self._u_slices = []
        for k in range(N):
            tk = t0p + k * dt
            var(X[k], k, "x", -inf if k == 0 else m.bounds["x"][0], inf if k == 0 else m.bounds["x"][1])
            if m.nz:
                var(Z[k], k, "z", *m.bounds["z"])
            self._u_slices.append(slice(len(w.labels), len(w.labels) + m.nu))
            var(U[k], k, "u", *m.bounds["u"])
            if colloc:
                var(V[k], k, "v", np.full(coll.nv, -np.inf), np.full(coll.nv, np.inf))
            if k == 0:
                con(X[0] - x0p, 0, "init", 0.0, 0.0)
            if m.nz:
                con(galg(tk, X[k], Z[k], U[k], pp), k, "alg", 0.0, 0.0)
            if path.n:
                rows = path.uses_input if k == 0 else np.ones(path.n, dtype=bool)
                if rows.any():
                    idx = np.flatnonzero(rows).tolist()
                    con(path.fn(tk, X[k], Z[k], U[k], pp)[idx], k, "path" + ("0" if k == 0 else ""),
                        path.lb[rows], path.ub[rows])
            if colloc:
                res, xf, _ = coll.equations(X[k], V[k], U[k], pp, tk)
                con(res, k, "coll", 0.0, 0.0)
            else:
                xf = step(X[k], Z[k], U[k], pp, tk)[0]
            con(X[k + 1] - xf, k, "gap", 0.0, 0.0)
            J = J + objective.stage(tk, X[k], Z[k], U[k], pp)
        tN = t0p + N * dt
        var(X[N], N, "x", *m.bounds["x"])
        if m.nz:
            var(Z[N], N, "z", *m.bounds["z"])
            con(galg(tN, X[N], Z[N], U[N - 1], pp), N, "alg", 0.0, 0.0)
        state_rows = ~path.uses_input if path.n else np.zeros(0, dtype=bool)
        if state_rows.any():
            idx = np.flatnonzero(state_rows).tolist()
            con(path.fn(tN, X[N], Z[N], U[N - 1], pp)[idx], N, "pathN", path.lb[state_rows], path.ub[state_rows])
        if final.n:
            con(final.fn(tN, X[N], Z[N], pp), N, "final", final.lb, final.ub)
        J = J + objective.terminal(tN, X[N], Z[N], pp)

        self.w_layout, self.g_layout = w, g
        self.lbw, self.ubw = np.concatenate(lbw), np.concatenate(ubw)
        self.lbg = np.concatenate(lbg) if lbg else np.zeros(0)
        self.ubg = np.concatenate(ubg) if ubg else np.zeros(0)
        self._w_shift, self._g_shift = w.shift_map(), g.shift_map()
        self._x_idx = np.array([i for i, (k, n, _) in enumerate(w.labels) if n == "x"]).reshape(N + 1, m.nx)
        self._coll = coll
        nlp = {"x": ca.vertcat(*w.parts), "p": ca.vertcat(x0p, pp, t0p), "f": J, "g": ca.vertcat(*g.parts)}
        # a rootfinder (explicit Runge-Kutta on a DAE) cannot be expanded to scalar form
        expand = ctrl.solver.expand and not (m.nz and not colloc)
        opts = {"print_time": False, "expand": expand}
        ipopt = dict(IPOPT_DEFAULTS)
        if self.warm_start:
            ipopt.update({"warm_start_init_point": "yes", "warm_start_bound_push": 1e-9,
                          "warm_start_mult_bound_push": 1e-9, "mu_init": 1e-5})
        for key, val in ctrl.solver.options.items():
            if key in CASADI_OPTIONS:
                opts[key] = val
            else:
                ipopt[key.removeprefix("ipopt.")] = val
        opts["ipopt"] = ipopt
        self._first_opts = dict(opts, ipopt={k: v for k, v in ipopt.items()
                                             if not k.startswith("warm_start") and k != "mu_init"})
        self.solver = ca.nlpsol("nmpc", "ipopt", nlp, opts)
        self._cold = ca.nlpsol("nmpc_cold", "ipopt", nlp, self._first_opts) if self.warm_start else self.solver
        self.prev = None
        self.last_solution = None

    def initial_guess(self, x0: np.ndarray, z0: np.ndarray) -> np.ndarray:
        m = self.model
        u0 = np.clip(np.zeros(m.nu), *m.bounds["u"])
        vals = {"x": x0, "z": z0, "u": u0}
        if self._coll is not None:
            vals["v"] = np.array(self._coll.guess(x0, z0)).ravel()
        out = np.empty(len(self.w_layout.labels))
        for i, (k, name, j) in enumerate(self.w_layout.labels):
            out[i] = vals[name][j]
        return out

    def solve(self, x0: np.ndarray, t0: float = 0.0, z0: np.ndarray | None = None) -> tuple[np.ndarray, SolveInfo]:
        m = self.model
        z0 = m.z0 if z0 is None else z0
        p = np.concatenate([x0, m.p_values, [t0]])
        args = dict(p=p, lbx=self.lbw, ubx=self.ubw, lbg=self.lbg, ubg=self.ubg)
        solver = self.solver
        if self.prev is not None and self.warm_start:
            px, plx, plg = self.prev
            w0 = px[self._w_shift]
            w0[self._x_idx[0]] = x0
            args.update(x0=w0, lam_x0=plx[self._w_shift], lam_g0=plg[self._g_shift])
        else:
            args["x0"] = self.initial_guess(x0, z0) if self.prev is None else self.prev[0]
            solver = self._cold
        start = time.perf_counter()
        sol = solver(**args)
        elapsed = time.perf_counter() - start
        stats = solver.stats()
        wopt = np.array(sol["x"]).ravel()
        self.prev = (wopt, np.array(sol["lam_x"]).ravel(), np.array(sol["lam_g"]).ravel())
        self.last_solution = wopt
        u = wopt[self._u_slices[0]]
        return u, SolveInfo(bool(stats.get("success", False)), str(stats.get("return_status", "unknown")),
                            int(stats.get("iter_count", -1)), elapsed, float(sol["f"]))

    def predicted_states(self) -> np.ndarray:
        """The states x_0..x_N of the last solution, (N + 1) x nx."""
        return self.last_solution[self._x_idx]

    def predicted_inputs(self) -> np.ndarray:
        return np.array([self.last_solution[s] for s in self._u_slices])
