"""Runner side of NMPC: the NLP of ocp.py solved each sample by IPOPT, fatrop or CasADi's SQP method,
warm started from the previous solution shifted by one stage, optionally as one compiled C function."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from hilo_cli.dynamics import DynamicModel
from hilo_cli.objective import ControlObjective
from hilo_cli.ocp import Transcription

# nlpsol options that belong to CasADi itself rather than to the solver plugin
CASADI_OPTIONS = {"print_time", "expand", "jit", "jit_options", "compiler", "record_time", "bound_consistency",
                  "calc_lam_p", "calc_lam_x", "error_on_fail", "verbose_init"}


@dataclass
class SolveInfo:
    success: bool
    status: str
    iterations: int
    solve_time: float  # seconds, wall clock around the solver call
    cost: float
    dt: float | None = None  # the interval the plant should run for, when the controller chose it
    extra: dict = field(default_factory=dict)  # controller-internal values to record (path variable, slacks)


def _first_line(err: Exception) -> str:
    lines = [ln.strip() for ln in str(err).splitlines() if ln.strip()]
    return lines[-1][:200] if lines else type(err).__name__


def _qp_options(name: str, tol: float) -> dict:
    return {
        "qrqp": {"print_iter": False, "print_header": False, "print_info": False, "error_on_fail": False},
        "osqp": {"osqp": {"verbose": False, "eps_abs": tol, "eps_rel": tol, "polish": True},
                 "error_on_fail": False},
        "qpoases": {"printLevel": "none", "error_on_fail": False, "sparse": True},
        "hpipm": {"hpipm": {"res_g_max": tol, "res_b_max": tol, "res_d_max": tol, "res_m_max": tol},
                  "error_on_fail": False},
        "daqp": {"error_on_fail": False},
    }[name]


def solver_options(ctrl, tr: Transcription) -> tuple[str, dict]:
    s = ctrl.solver
    opts: dict = {"print_time": False, "expand": s.expand and not tr.uses_rootfinder, "error_on_fail": False}
    plugin: dict = {}
    if s.name == "ipopt":
        plugin = {"print_level": 0, "sb": "yes", "tol": s.tol, "max_iter": s.max_iter, "bound_relax_factor": 0.0}
        if ctrl.warm_start:
            plugin.update({"warm_start_init_point": "yes", "warm_start_bound_push": 1e-9,
                           "warm_start_mult_bound_push": 1e-9, "mu_init": 1e-5})
    elif s.name == "fatrop":
        opts.update({"structure_detection": "auto", "equality": tr.equality})
        plugin = {"print_level": 0, "tol": s.tol, "max_iter": s.max_iter}
    else:
        opts.update({"qpsol": s.qpsol, "qpsol_options": _qp_options(s.qpsol, min(s.tol, 1e-10)),
                     "print_header": False, "print_iteration": False, "print_status": False,
                     "tol_pr": s.tol, "tol_du": s.tol, "max_iter": 1 if s.real_time_iteration else s.max_iter,
                     # an indefinite Hessian (any nonconvex problem) makes the QP nonconvex, which qrqp cannot
                     # solve: clip its negative eigenvalues (block by block, cheap on small problems). On the
                     # dense Hessian of single shooting CasADi's convexification broke the solve (no status)
                     "convexify_strategy": "none" if tr.single else "eigen-clip"})
    for key, val in s.options.items():
        if key in CASADI_OPTIONS or s.name == "sqpmethod":
            opts[key] = val
        else:
            plugin[key.removeprefix(s.name + ".")] = val
    if plugin:
        opts[s.name] = plugin
    return s.name, opts


class NMPC:
    """solve(x, t) -> (u, SolveInfo) for the plant's x; a path variable, if any, is kept here."""

    def __init__(self, model: DynamicModel, objective: ControlObjective, ctrl, plant_nx: int | None = None,
                 plant_nu: int | None = None):
        self.model, self.ctrl = model, ctrl
        self.plant_nx = model.nx if plant_nx is None else plant_nx
        self.plant_nu = model.nu if plant_nu is None else plant_nu
        # x_0 as a parameter makes the SQP's QPs smaller; IPOPT and fatrop (structure detection) keep the variable
        self.tr = tr = Transcription(model, objective, ctrl, fix_x0=ctrl.solver.name == "sqpmethod")
        self.warm_start = ctrl.warm_start
        self._w_shift, self._g_shift = tr.w.shift_map(), tr.g.shift_map()
        name, opts = solver_options(ctrl, tr)
        self.solver_name = name
        self.solver = ca.nlpsol("nmpc", name, tr.nlp, opts)
        self._compiled = None
        self._kkt = None
        if name == "sqpmethod":
            from hilo_cli.compiled import kkt_residuals

            self._kkt = kkt_residuals(tr)
        if ctrl.solver.compile:
            from hilo_cli.compiled import compile_step

            self._compiled = compile_step(self.solver, tr, ctrl.solver.tol, ctrl.solver.real_time_iteration)
        self.prev = None
        self.last_solution = None
        self.internal = model.x0[self.plant_nx:].copy()  # the path variable's current value

    def _guess(self, xc: np.ndarray, z0: np.ndarray):
        if self.prev is not None and self.warm_start:
            w, lw, lg = self.prev
            w0 = w[self._w_shift]
            if not self.tr.fix_x0:
                w0[self.tr.x_idx[0]] = xc
            return w0, lw[self._w_shift], lg[self._g_shift]
        n, ng = len(self.tr.w.labels), len(self.tr.g.labels)
        return self.tr.initial_guess(xc, z0), np.zeros(n), np.zeros(ng)

    def _solve_compiled(self, xc: np.ndarray, t: float, z0: np.ndarray):
        """The warm start is shifted straight from the last result into the compiled function's inputs."""
        cs, m = self._compiled, self.model
        w0, lw0, lg0, p = cs.args
        if self.prev is not None and self.warm_start:
            np.take(cs.res[0], self._w_shift, out=w0)
            np.take(cs.res[1], self._w_shift, out=lw0)
            np.take(cs.res[2], self._g_shift, out=lg0)
            if not self.tr.fix_x0:
                w0[self.tr.x_idx[0]] = xc
        else:
            w0[:] = self.tr.initial_guess(xc, z0)
            lw0[:] = 0.0
            lg0[:] = 0.0
        nx = len(xc)
        p[:nx] = xc
        p[nx:-1] = m.p_values
        p[-1] = t
        w, lw, lg, f, ok, iters = cs.run()
        self.prev = (w, lw, lg)
        return w, lw, lg, f, ok, iters

    def solve(self, x: np.ndarray, t: float = 0.0, z0: np.ndarray | None = None) -> tuple[np.ndarray, SolveInfo]:
        m, tr = self.model, self.tr
        z0 = m.z0 if z0 is None else z0
        xc = np.concatenate([x, self.internal]) if len(self.internal) else np.asarray(x, dtype=float)
        self._x0, self._t0 = xc, t
        start = time.perf_counter()
        if self._compiled is not None:
            w, lw, lg, f, ok, iters = self._solve_compiled(xc, t, z0)
            rti = self.ctrl.solver.real_time_iteration
            status = ("Real_Time_Iteration" if rti else "Solve_Succeeded") if ok else \
                ("Bounds_Violated" if rti else "KKT_Tolerance_Not_Met")
        else:
            p = np.concatenate([xc, m.p_values, [t]])
            w0, lw0, lg0 = self._guess(xc, z0)
            try:
                sol = self.solver(x0=w0, lam_x0=lw0, lam_g0=lg0, p=p, lbx=tr.lbw, ubx=tr.ubw, lbg=tr.lbg,
                                  ubg=tr.ubg)
                w, lw, lg = (np.array(sol[k]).ravel() for k in ("x", "lam_x", "lam_g"))
                f = float(sol["f"])
            except RuntimeError as e:  # CasADi raises for evaluation errors (NaN, failed integrators)
                w, lw, lg, f = w0, lw0, lg0, float("nan")
                stats = {"success": False, "return_status": "solver error: " + _first_line(e)}
            else:
                try:
                    stats = self.solver.stats()
                except RuntimeError:  # seen with sqpmethod: a solve that ends without a status string
                    stats = {"success": False, "return_status": "no status from the solver"}
            ok = bool(stats.get("success", False))
            status, iters = str(stats.get("return_status", "unknown")), int(stats.get("iter_count", -1))
            if not ok and self._kkt is not None and status in ("Search_Direction_Becomes_Too_Small",
                                                               "no status from the solver"):
                # the SQP stalls on a tiny step; judge the point by the KKT conditions themselves
                du, pr, prx = (float(v) for v in self._kkt(w, p, lw, lg))
                if max(du, pr, prx) <= max(100 * self.ctrl.solver.tol, 1e-6):
                    ok, status = True, "Solve_Succeeded (KKT check)"
            if self.ctrl.solver.real_time_iteration:
                inside = bool(np.all(w >= tr.lbw - 1e-6) and np.all(w <= tr.ubw + 1e-6))
                ok = (status.startswith("Solve_Succeeded") or status == "Maximum_Iterations_Exceeded") and inside
                status = "Real_Time_Iteration" if ok else status
        elapsed = time.perf_counter() - start
        self.prev = (w, lw, lg)
        self.last_solution = w
        u_full = w[tr.u_idx[0]]
        extra = {}
        if self.plant_nx < m.nx:
            x1 = self.predicted_states()[1]
            self.internal = x1[self.plant_nx:]
            extra.update({n: float(v) for n, v in zip(m.states[self.plant_nx:], xc[self.plant_nx:])})
            extra.update({n: float(v) for n, v in zip(m.inputs[self.plant_nu:], u_full[self.plant_nu:])})
        if tr.slack_idx:
            extra["max_slack"] = float(max(np.max(w[i], initial=0.0) for i in tr.slack_idx))
        dt = float(w[tr.dt_idx[0]]) if len(tr.dt_idx) else None
        if dt is not None:
            extra["horizon_time"] = float(np.sum(w[tr.dt_idx]))
        return u_full[:self.plant_nu], SolveInfo(ok, status, iters, elapsed, f, dt, extra)

    def predicted_states(self) -> np.ndarray:
        """The states x_0..x_N of the last solution, (N + 1) x nx."""
        if self.tr.single:
            p = np.concatenate([self._x0, self.model.p_values, [self._t0]])
            return np.array(self.tr.states(self.last_solution, p)).T
        X = self.last_solution[self.tr.x_idx]
        return np.vstack([self._x0, X]) if self.tr.fix_x0 else X

    def predicted_inputs(self) -> np.ndarray:
        """The inputs over the horizon (held after the control horizon), N x nu."""
        u = self.last_solution[self.tr.u_idx]
        return np.vstack([u, np.repeat(u[-1:], self.tr.N - self.tr.Nc, axis=0)])

    def predicted_dt(self) -> np.ndarray:
        return self.last_solution[self.tr.dt_idx] if len(self.tr.dt_idx) else np.full(self.tr.N, self.model.dt)
