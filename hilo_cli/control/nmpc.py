"""NMPC: the NLP of ocp/transcription.py solved each sample by IPOPT, fatrop or CasADi's SQP method, warm
started from the previous solution shifted by one stage, optionally as one compiled C function."""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

import hilo_cli.control.solver_auto as solver_auto
from hilo_cli.control.base import ControllerKind, Problem, Size, SolveInfo, solver_message
from hilo_cli.control.compiled_nmpc import SLOW_C_BYTES, compile_step, kkt_residuals
from hilo_cli.control.eliminated_sqp import EliminatedSQP, interval_groups
from hilo_cli.control.nlp_options import solver_options
from hilo_cli.control.nlp_qp import qp_route
from hilo_cli.control.solver_auto import DEMOTE_FAILURES, DEMOTE_WINDOW, Demotion, Plan, ipopt_alone, ipopt_twin
from hilo_cli.control.solver_auto import plan as auto_plan
from hilo_cli.errors import SpecError, ToolchainError
from hilo_cli.lang.functions import FunctionTable
from hilo_cli.load.data_files import DataFiles
from hilo_cli.load.source_map import SourceMap
from hilo_cli.model.dynamic_model import DynamicModel
from hilo_cli.ocp.objective import ControlObjective, build_objective
from hilo_cli.ocp.path_following import augment
from hilo_cli.ocp.transcription import Transcription
from hilo_cli.ocp.warm_start import WarmStart

MAX_NLP_VARIABLES = 20_000  # without --allow-large (loop/limits.py): setting up 18k took 3.5 s, 90k 18 s


class NMPC(ControllerKind):
    """solve(x, t) -> (u, SolveInfo) for the plant's x; a path variable, if any, is kept here.

    With IPOPT the first solve (and any without a previous solution) is a cold start with IPOPT's own
    initialization; later solves start from the shifted previous solution with IPOPT's warm-start options
    (a small barrier parameter, the point kept inside its bounds): two solver instances, since IPOPT's options
    are fixed when it is created. Applying the warm-start options to a cold start made IPOPT fail or crawl
    on long horizons."""

    def __init__(self, model: DynamicModel, objective: ControlObjective, ctrl, plant_nx: int | None = None,
                 plant_nu: int | None = None, compile_step_function: bool = True, steps: int | None = None):
        self.model, self.ctrl = model, ctrl
        self.plant_nx = model.nx if plant_nx is None else plant_nx
        self.plant_nu = model.nu if plant_nu is None else plant_nu
        # x_0 as a parameter makes the SQP's QPs smaller; IPOPT and fatrop (structure detection) keep the variable
        auto = ctrl.solver.name == "auto"
        sqp = ctrl.solver.name == "sqpmethod" or (auto and not ipopt_alone(ctrl))
        self.tr = tr = Transcription(model, objective, ctrl, fix_x0=sqp)
        # solver auto on an NLP that is a QP: its condensed QP (control/nlp_qp.py), else the mode of
        # control/solver_auto.py (None when the spec pins a solver)
        self.qp = qp_route(model, tr, model.p_values)[0] if auto and sqp and compile_step_function else None
        # collocation values to eliminate (check() builds no solver: it leaves them); the eliminated SQP's QPs are
        # qrqp's and DAQP's, so qpsol: qpoases keeps CasADi's sqpmethod on the whole NLP
        groups = interval_groups(tr)[0] if auto and sqp and not self.qp and compile_step_function and \
            ctrl.solver.qpsol == "qrqp" else []
        reduced = len(tr.w.labels) - sum(len(v) for v, _ in groups) if groups else None
        self.plan = plan = Plan("qp", False, "", 0, "multiple shooting", self.qp.label) if self.qp else \
            auto_plan(ctrl, model, steps, len(tr.w.labels), reduced) if auto else None
        if plan is not None and plan.name == "ipopt" and sqp:  # too large for qrqp: IPOPT's own NLP
            self.tr = tr = Transcription(model, objective, ctrl)
        self.warm_start = ctrl.warm_start
        self._warm = WarmStart(tr, self.plant_nx, getattr(ctrl.path, "end", None), ctrl.solver.real_time_iteration)
        self.esqp, self._ipopt_cold = None, False  # _ipopt_cold: IPOPT solves the cold steps (a large NLP)
        if plan is not None and plan.name == "sqpmethod":  # a collocation NLP: its values leave the QPs
            self.esqp, plan = self._eliminated(tr, plan, groups, compile_step_function)
            self.plan = plan
        name, self.cold_solver, self.solver = plan.name if plan else "qp", None, None
        if not self.qp and not self.esqp:  # the QP routes need no NLP solver of their own
            name, cold = solver_options(ctrl, tr, warm=False, plan=plan)
            _, warm = solver_options(ctrl, tr, warm=ctrl.warm_start, plan=plan)
            self.cold_solver = ca.nlpsol("nmpc", name, tr.nlp, cold)
            self.solver = self.cold_solver if warm == cold else ca.nlpsol("nmpc_warm", name, tr.nlp, warm)
        self.solver_name = name
        self._compiled = None
        self._kkt = kkt_residuals(tr) if name == "sqpmethod" else None
        if (plan.compile if plan else ctrl.solver.compile) and compile_step_function and not self.esqp:
            try:
                self._compiled = compile_step(self.solver, tr, ctrl.solver.tol, ctrl.solver.real_time_iteration,
                                              None if plan is None else SLOW_C_BYTES)
            except (ToolchainError, RuntimeError) as e:  # auto never fails for want of C: it runs uncompiled
                if plan is None:
                    raise
                self.plan = plan = plan.not_compiled(solver_auto.why_uncompiled(e))
        # a real-time iteration whose QP fails leaves a step that can lie far outside the bounds (qrqp on the
        # race car: 10 of 300 steps, up to 15 out): that sample is solved by IPOPT from the same start instead
        self._fallback = self._fallback_cold = None
        if ctrl.solver.real_time_iteration or (plan is not None and plan.name != "ipopt"):
            twin = ipopt_twin(ctrl)
            self._fallback_cold = ca.nlpsol("nmpc_fallback", "ipopt", tr.nlp, solver_options(twin, tr, False)[1])
            # auto: a warm step's fallback warm starts as the pinned IPOPT loop does (cold options from a warm
            # point failed the cart-pole at N = 10 where the pinned loop did not)
            self._fallback = self._fallback_cold if plan is None else ca.nlpsol(
                "nmpc_fallback_warm", "ipopt", tr.nlp, solver_options(twin, tr, twin.warm_start)[1])
        self.mode = plan.label if plan else name + (" compiled" if self._compiled is not None else "")
        self._demotion = Demotion()
        self.reset()

    def _eliminated(self, tr: Transcription, plan: Plan, groups, compile_step_function: bool):
        """auto's SQP with the collocation values eliminated from its QPs (control/eliminated_sqp.py), compiled
        where the plan is, and its plan; (None, plan) where the NLP has no such values. Uncompiled it is faster
        than CasADi's sqpmethod too (0.60 against 1.34 ms on the bike set point, 1.3 against 2.7 on the CSTR)."""
        if not groups:
            return None, plan
        # above qrqp's size for a cold start, IPOPT solves the first step (robust CSTR: 0.18 s against 2.4)
        self._ipopt_cold = cold = len(tr.w.labels) > solver_auto.MAX_SQP_VARIABLES
        es = None
        for compiled in (True, False) if plan.compile else (False,):  # uncompiled where compiling fails
            try:
                es = EliminatedSQP(tr, groups, self.ctrl.solver.tol, plan.max_iter, compiled,
                                   limited=self.ctrl.solver.compile is not True)
                break
            except (ToolchainError, RuntimeError) as e:  # auto never fails for want of C: it runs uncompiled
                plan = plan.not_compiled(solver_auto.why_uncompiled(e)) if compiled else \
                    plan.noted(f"the elimination failed: {solver_auto.first_line(e)}")
        if es is None:  # CasADi's own sqpmethod, or IPOPT above qrqp's size
            self._ipopt_cold = False
            return None, Plan("ipopt", False, "", plan.max_iter, plan.shooting, plan.note) if cold else plan
        note = "; ".join((["states condensed, QPs by DAQP, by qrqp where it fails"] if es.dense else []) +
                         (["cold steps by IPOPT"] if cold else []))
        return es, Plan("esqp", plan.compile, "none", plan.max_iter, plan.shooting, note).noted(plan.note)

    def reset(self) -> None:
        """Forget the previous solution and the path variable: the next solve starts cold, as the first."""
        self.prev = None
        self.last_solution = None
        self.internal = self.model.x0[self.plant_nx:].copy()  # the path variable's current value
        self.u_prev = self.model.u_before.copy()  # the input applied last, where rate terms start
        if self.qp is not None:
            self.qp.reset()

    @classmethod
    def prepare(cls, spec, smap: SourceMap, model: DynamicModel, files: DataFiles, functions: FunctionTable):
        """NMPC's model (the plant's, with the path variable of path following) and its objective."""
        ctrl = spec.controller
        if ctrl.free_dt is not None and model.time == "discrete":
            raise SpecError("free_dt needs a continuous-time model (a discrete model has its own step)",
                            smap.locate(("controller", "free_dt")), "controller.free_dt")
        if ctrl.transcription == "single_shooting":
            where = smap.locate(("controller", "transcription"))
            if model.nz:
                raise SpecError("single shooting needs a model without algebraic variables", where,
                                "controller.transcription", hint="use multiple_shooting for DAEs")
            if model.time == "continuous" and model.discretization.method == "collocation":
                raise SpecError("single shooting needs an explicit discretization (collocation states are "
                                "variables)", where, "controller.transcription",
                                hint="set model.discretization.method to rk4")
        if ctrl.scenarios is not None:
            for key, bad in (("free_dt", ctrl.free_dt is not None), ("transcription", ctrl.transcription !=
                                                                     "multiple_shooting")):
                if bad:
                    raise SpecError(f"scenarios need multiple shooting with a fixed dt ({key} is set)",
                                    smap.locate(("controller", key)), f"controller.{key}",
                                    hint=f"remove controller.{key}, or the scenarios")
        extra = clamp = None
        if ctrl.path is not None:
            model, extra, clamp = augment(model, ctrl.path, smap, functions.reserved())
        return model, build_objective(ctrl, model, smap, files, extra, clamp, functions)

    @classmethod
    def from_problem(cls, problem: Problem, compile_step_function: bool = True) -> "NMPC":
        m, ctrl = problem.model, problem.spec.controller
        try:
            return cls(problem.controller_model, problem.objective, ctrl, m.nx, m.nu, compile_step_function,
                       problem.spec.simulation.steps)
        except RuntimeError as e:  # CasADi refuses an option it does not know, or one of the wrong type
            raise SpecError(f"{ctrl.solver.name} refused its options: {solver_message(e)}",
                            problem.smap.locate(("controller", "solver", "options")), "controller.solver.options",
                            hint=f"see the options of CasADi's '{ctrl.solver.name}' plugin") from None

    @classmethod
    def sizes(cls, problem: Problem) -> list[Size]:
        """The NLP's variables: per stage the states, algebraic variables, inputs, collocation values, the
        interval and the slacks of soft rows."""
        ctrl, m = problem.spec.controller, problem.controller_model
        disc = m.discretization
        nv = disc.substeps * disc.degree * (m.nx + m.nz) if (m.time == "continuous" and
                                                              disc.method == "collocation") else 0
        soft = int(problem.objective.path.soft.sum()) if problem.objective is not None else 0
        per_stage = m.nx + m.nz + m.nu + nv + (ctrl.free_dt is not None) + soft
        tree = problem.objective.scenarios if problem.objective is not None else None
        # a tree has n^min(k, R) nodes at stage k
        nodes = [1] * (ctrl.horizon + 1) if tree is None else [tree.n ** min(k, tree.robust_horizon)
                                                                for k in range(ctrl.horizon + 1)]
        return [Size("the NLP's variables", sum(nodes[:-1]) * per_stage + nodes[-1] * (m.nx + m.nz),
                     MAX_NLP_VARIABLES, ("controller", "horizon"))]

    @classmethod
    def check(cls, problem: Problem) -> None:
        """The transcription and the solver instances, as a run sets them up, without compiling anything."""
        cls.from_problem(problem, compile_step_function=False)

    @staticmethod
    def loop_in_own_variables(problem: Problem, res) -> tuple[np.ndarray, np.ndarray]:
        """The closed loop's states x_0..x_{n-1} and inputs in the controller's variables: the plant's, with the
        path variable and its speed of path following (recorded per step in res.extra) appended."""
        cm, m, n = problem.controller_model, problem.model, res.steps
        X, U = res.X[:n], res.U
        if cm.nx > m.nx:
            X = np.column_stack([X] + [res.extra[name][:n] for name in cm.states[m.nx:]])
            U = np.column_stack([U] + [res.extra[name][:n] for name in cm.inputs[m.nu:]])
        return X, U

    @classmethod
    def stage_costs(cls, problem: Problem, res) -> np.ndarray:
        """The stage cost l along the closed loop."""
        X, U = cls.loop_in_own_variables(problem, res)
        cm, l, rates = problem.controller_model, problem.objective.stage, problem.objective.rates
        costs = np.array([float(l(res.t[k], X[k], res.Z[k], U[k], cm.p_values, res.dt[k])) for k in range(res.steps)])
        if rates is not None and np.any(rates.S):  # the rate term of each applied input, from model.u0 on
            dU = np.diff(np.vstack([cm.u_before, U[:res.steps]]), axis=0)
            costs = costs + np.einsum("ki,ij,kj->k", dU, rates.S, dU)
        return costs

    @classmethod
    def constraint_violation(cls, problem: Problem, res) -> float:
        """The hard path constraints at the closed loop's steps (those with inputs from k = 0, the others from
        k = 1, as in the transcription)."""
        c = problem.objective.path
        if not c.n:
            return 0.0
        X, U = cls.loop_in_own_variables(problem, res)
        p, worst = problem.controller_model.p_values, 0.0
        for k in range(res.steps):
            g = np.array(c.fn(res.t[k], X[k], res.Z[k], U[k], p, res.dt[k])).ravel()
            rows = (c.uses_input if k == 0 else np.ones(c.n, dtype=bool)) & ~c.soft
            worst = max(worst, float(np.max(np.maximum(np.maximum(c.lb[rows] - g[rows], g[rows] - c.ub[rows]), 0.0),
                                            initial=0.0)))
        return worst

    def _guess(self, xc: np.ndarray, z0: np.ndarray, p: np.ndarray):
        if self.prev is not None and self.warm_start:
            w, lw, lg = self.prev
            shift = self._warm.w_map(w)
            w0 = w[shift]
            if not self.tr.fix_x0:
                w0[self.tr.x_idx[0]] = xc / self.tr.w_scale[self.tr.x_idx[0]]
            self._warm.extend(w0, p)
            return w0, lw[shift], lg[self._warm.g_shift]
        n, ng = len(self.tr.w.labels), len(self.tr.g.labels)
        return self.tr.initial_guess(xc, z0), np.zeros(n), np.zeros(ng)

    def _solve_compiled(self, xc: np.ndarray, t: float, z0: np.ndarray):
        """The warm start is shifted straight from the last result into the compiled function's inputs."""
        cs, m = self._compiled, self.model
        w0, lw0, lg0, p = cs.args
        p[:] = self.tr.parameters(xc, m.p_values, t, self.u_prev)
        if self.prev is not None and self.warm_start:
            shift = self._warm.w_map(cs.res[0])
            np.take(cs.res[0], shift, out=w0)
            np.take(cs.res[1], shift, out=lw0)
            np.take(cs.res[2], self._warm.g_shift, out=lg0)
            if not self.tr.fix_x0:
                w0[self.tr.x_idx[0]] = xc / self.tr.w_scale[self.tr.x_idx[0]]
            self._warm.extend(w0, p)
        else:
            w0[:] = self.tr.initial_guess(xc, z0)
            lw0[:] = 0.0
            lg0[:] = 0.0
        w, lw, lg, f, ok, iters = cs.run()
        rti = self.ctrl.solver.real_time_iteration
        status = ("Real_Time_Iteration" if rti else "Solve_Succeeded") if ok else \
            ("Bounds_Violated" if rti else "KKT_Tolerance_Not_Met")
        return w, lw, lg, f, ok, status, iters

    def _solve_nlp(self, xc: np.ndarray, t: float, z0: np.ndarray):
        tr, m = self.tr, self.model
        p = tr.parameters(xc, m.p_values, t, self.u_prev)
        w0, lw0, lg0 = self._guess(xc, z0, p)
        solver = self.solver if self.prev is not None else self.cold_solver
        try:
            sol = solver(x0=w0, lam_x0=lw0, lam_g0=lg0, p=p, lbx=tr.lbw, ubx=tr.ubw, lbg=tr.lbg, ubg=tr.ubg)
            w, lw, lg = (np.array(sol[k]).ravel() for k in ("x", "lam_x", "lam_g"))
            f = float(sol["f"])
        except RuntimeError as e:  # CasADi raises for evaluation errors (NaN, failed integrators)
            w, lw, lg, f = w0, lw0, lg0, float("nan")
            stats = {"success": False, "return_status": "solver error: " + solver_message(e)}
        else:
            try:
                stats = solver.stats()
            except RuntimeError:  # seen with sqpmethod: a solve that ends without a status string
                stats = {"success": False, "return_status": "no status from the solver"}
        ok = bool(stats.get("success", False))
        status, iters = str(stats.get("return_status", "unknown")), int(stats.get("iter_count", -1))
        if not ok and self._kkt is not None and status in ("Search_Direction_Becomes_Too_Small",
                                                           "no status from the solver"):
            # the SQP stalls on a tiny step; judge the point by the KKT conditions themselves
            du, pr, prx, comp = (float(v) for v in self._kkt(w, p, lw, lg))
            if max(du, pr, prx, comp) <= max(100 * self.ctrl.solver.tol, 1e-6):
                ok, status = True, "Solve_Succeeded (KKT check)"
        if self.ctrl.solver.real_time_iteration:
            inside = bool(np.all(w >= tr.lbw - 1e-6) and np.all(w <= tr.ubw + 1e-6))
            ok = (status.startswith("Solve_Succeeded") or status == "Maximum_Iterations_Exceeded") and inside
            status = "Real_Time_Iteration" if ok else status
        return w, lw, lg, f, ok, status, iters

    def _solve_esqp(self, xc: np.ndarray, t: float, z0: np.ndarray):
        if (self.prev is None or not self.warm_start) and self._ipopt_cold:
            self._ipopt_ran = True  # its failure is IPOPT's own: no second IPOPT solve of the same start
            return self._solve_fallback(xc, t, z0, "a cold step of this size", failed=False)
        p = self.tr.parameters(xc, self.model.p_values, t, self.u_prev)
        w0, lw0, lg0 = self._guess(xc, z0, p)
        w, lw, lg, f, ok, status, iters = self.esqp.solve(w0, lw0, lg0, p)
        return w.copy(), lw.copy(), lg.copy(), f, ok, status, iters

    def _solve_qp(self, xc: np.ndarray, t: float, z0: np.ndarray):
        w, f, ok, status, iters = self.qp.solve(xc, self.u_prev)
        return w, np.zeros(len(w)), np.zeros(len(self.tr.g.labels)), f, ok, status, iters

    def _solve_fallback(self, xc: np.ndarray, t: float, z0: np.ndarray, why: str, failed: bool = True):
        tr, m = self.tr, self.model
        p = tr.parameters(xc, m.p_values, t, self.u_prev)
        # the same start the failed step had (the compiled step's inputs hold it; its outputs are the failure)
        w0, lw0, lg0 = (a.copy() for a in self._compiled.args[:3]) if self._compiled is not None else \
            self._guess(xc, z0, p)
        fallback = self._fallback if self.prev is not None else self._fallback_cold
        try:
            sol = fallback(x0=w0, lam_x0=lw0, lam_g0=lg0, p=p, lbx=tr.lbw, ubx=tr.ubw, lbg=tr.lbg, ubg=tr.ubg)
        except RuntimeError as e:  # an evaluation error (NaN): the failed iteration stands
            return w0, lw0, lg0, float("nan"), False, f"{why}; IPOPT after it: {solver_message(e)}", -1
        stats = fallback.stats()
        w, lw, lg = (np.array(sol[k]).ravel() for k in ("x", "lam_x", "lam_g"))
        if self.esqp is not None:  # the next SQP step's active set: IPOPT's multipliers of active constraints
            lw, lg = self.esqp.active_multipliers(w, lw, lg, p)
        what = "real-time iteration" if self.ctrl.solver.real_time_iteration else "step of " + self.mode
        status = f"{stats.get('return_status', 'unknown')} " + (f"(IPOPT, after a failed {what}: {why})" if failed
                                                                else f"(IPOPT: {why})")
        if self._compiled is not None:  # the next compiled step starts from IPOPT's solution
            for buf, val in zip(self._compiled.res, (w, lw, lg)):
                buf[:] = val
        return w, lw, lg, float(sol["f"]), bool(stats.get("success", False)), status, int(stats.get("iter_count", -1))

    def solve(self, x: np.ndarray, t: float = 0.0, z0: np.ndarray | None = None) -> tuple[np.ndarray, SolveInfo]:
        """One sample; solve_time covers the warm-start shift, the solver call and its status check."""
        m, tr = self.model, self.tr
        z0 = m.z0 if z0 is None else z0
        xc = np.concatenate([x, self.internal]) if len(self.internal) else np.asarray(x, dtype=float)
        self._x0, self._t0, self._u_prev0 = xc, t, self.u_prev
        start = time.perf_counter()
        run = self._solve_qp if self.qp is not None else self._solve_esqp if self.esqp is not None else \
            self._solve_compiled if self._compiled is not None else self._solve_nlp
        self._ipopt_ran = False
        w, lw, lg, f, ok, status, iters = run(xc, t, z0)
        mode, fell_back = self.mode, not ok and self._fallback is not None and not self._ipopt_ran
        if fell_back:
            w, lw, lg, f, ok, status, iters = self._solve_fallback(xc, t, z0, status)
        elapsed = time.perf_counter() - start
        if self.plan is not None and self._fallback is not None and self._demotion.failed(not fell_back):
            self._demote()
        self.prev = (w, lw, lg)
        self.last_solution = w
        u_full = w[tr.u_idx[0]] * tr.w_scale[tr.u_idx[0]]
        self.u_prev = u_full.copy()
        extra = {}
        if self.plant_nx < m.nx:
            x1 = self.predicted_states()[1]
            self.internal = x1[self.plant_nx:]
            extra.update({n: float(v) for n, v in zip(m.states[self.plant_nx:], xc[self.plant_nx:])})
            extra.update({n: float(v) for n, v in zip(m.inputs[self.plant_nu:], u_full[self.plant_nu:])})
        if tr.margin is not None:  # the worst scenario's closest approach to a path constraint's bound
            extra["worst_margin"] = float(tr.margin(w, tr.parameters(xc, m.p_values, t, self._u_prev0)))
        if tr.slack_idx:
            extra["max_slack"] = float(max(np.max(w[i], initial=0.0) for i in tr.slack_idx))
        dt = float(w[tr.dt_idx[0]]) if len(tr.dt_idx) else None
        if dt is not None:
            extra["horizon_time"] = float(np.sum(w[tr.dt_idx]))
        return u_full[:self.plant_nu], SolveInfo(ok, status, iters, elapsed, f, dt, extra, mode, fell_back)

    def _demote(self) -> None:
        """auto's fast mode failed too often: IPOPT (its own cold and warm instances) runs the rest of the loop."""
        twin, tr = ipopt_twin(self.ctrl), self.tr
        _, cold = solver_options(twin, tr, warm=False)
        _, warm = solver_options(twin, tr, warm=twin.warm_start)
        if self._compiled is not None:  # the last solution, out of the compiled step's buffers
            self.prev = tuple(np.array(b) for b in self._compiled.res[:3])
        self.cold_solver = ca.nlpsol("nmpc", "ipopt", tr.nlp, cold)
        self.solver = ca.nlpsol("nmpc_warm", "ipopt", tr.nlp, warm)
        fast = "the QP" if self.qp is not None else "the SQP method"
        self._compiled = self._fallback = self._fallback_cold = self._kkt = self.qp = self.esqp = None
        self.mode = f"ipopt (from step {self._demotion.at_step}: {fast} failed {DEMOTE_FAILURES} of " \
                    f"{DEMOTE_WINDOW} steps)"

    def last_parameters(self) -> np.ndarray:
        """The NLP's parameters at the last solve: its state, the model's parameters, its time and input before."""
        return self.tr.parameters(self._x0, self.model.p_values, self._t0, self._u_prev0)

    def predicted_states(self) -> np.ndarray:
        """The states x_0..x_N of the last solution, (N + 1) x nx."""
        if self.tr.single:
            return np.array(self.tr.states(self.last_solution, self.last_parameters())).T
        X = self.last_solution[self.tr.x_idx] * self.tr.w_scale[self.tr.x_idx]
        return np.vstack([self._x0, X]) if self.tr.fix_x0 else X

    def predicted_inputs(self) -> np.ndarray:
        """The inputs over the horizon (held after the control horizon), N x nu."""
        u = self.last_solution[self.tr.u_idx] * self.tr.w_scale[self.tr.u_idx]
        return np.vstack([u, np.repeat(u[-1:], self.tr.N - self.tr.Nc, axis=0)])
