"""Each tool's controller for the benchmark problems: step(x) -> u, with the iterations of the last solve.

Path following keeps its own path variable inside each controller (as hilo and HILO-MPC do); for do-mpc
and rockit the model is augmented by hand with theta' = u_pf, exactly as hilo does it, and theta at stage 0
is the previous prediction's theta at stage 1. HILO-MPC's own formulation differs in one point: it fixes
only the plant's states at stage 0, so theta_0 is a decision variable (theta >= 0 at every stage). Warm
starts: do-mpc and HILO-MPC start from the previous solution unshifted, rockit (here) and hilo shift it by
one stage (hilo keeps the path variable unshifted; see hilo_cli/ocp/path_following.py).
"""

from __future__ import annotations

import sys
from pathlib import Path

import casadi as ca
import numpy as np

from problems import Problem, bike_rhs, rk4, rk4_step

ROOT = Path(__file__).resolve().parents[2]


class HiloTool:
    def __init__(self, prob: Problem, overrides: list[str]):
        sys.path.insert(0, str(ROOT))
        from hilo_cli.control.base import build_controller
        from hilo_cli.loop.problem import load_problem

        self.c = build_controller(load_problem(ROOT / prob.spec, prob.overrides + overrides))
        self.last = None

    def step(self, x):
        u, info = self.c.solve(x)
        self.last = info
        return u

    def iterations(self):
        return self.last.iterations

    def ok(self):
        return self.last.success


class HiloMpcTool:
    def __init__(self, prob: Problem, method: str):
        from hilo_mpc import NMPC, Model

        model = Model(name="bike")
        model.set_equations(equations=f"""
dpx/dt = v(t)*cos(phi(t) + beta)
dpy/dt = v(t)*sin(phi(t) + beta)
dv/dt = a(k)
dphi/dt = v(t)/{1.4}*sin(beta)
beta = arctan({1.4}/({1.4} + {1.8})*tan(delta(k)))
""")
        model.setup(dt=prob.dt)
        model.set_initial_conditions(x0=list(prob.x0))
        nmpc = NMPC(model)
        nmpc.horizon = prob.N
        if prob.path is None:
            nmpc.quad_stage_cost.add_states(names=["v"], ref=2, weights=10)
            nmpc.quad_terminal_cost.add_states(names=["v"], ref=2, weights=10)
            nmpc.quad_stage_cost.add_inputs(names=["delta"], weights=1e-6)
        else:
            pf = prob.path
            theta = nmpc.create_path_variable(u_pf_lb=pf["min"], u_pf_ub=pf["max"], u_pf_ref=pf["ref"],
                                              u_pf_weight=pf["weight"])
            th = ca.fmin(theta, pf["end"])
            refs = [30 - 14 * ca.cos(th), 30 - 16 * ca.sin(th)]
            nmpc.quad_stage_cost.add_states(names=["px", "py"], ref=refs, weights=[10, 10], path_following=True)
            nmpc.quad_terminal_cost.add_states(names=["px", "py"], ref=refs, weights=[10, 10], path_following=True)
            nmpc.quad_stage_cost.add_inputs(names=["a", "delta"], weights=[1e-3, 1e-3])
        # HILO-MPC orders the inputs as it meets them in the equations: map to and from (a, delta)
        self.order = [model.input_names.index(n) for n in ("a", "delta")]
        lb, ub = np.zeros(2), np.zeros(2)
        lb[self.order], ub[self.order] = prob.u_lb, prob.u_ub
        nmpc.set_box_constraints(u_lb=list(lb), u_ub=list(ub))
        nmpc.setup(options={"integration_method": method, "objective_function": "discrete", "print_level": 0},
                   solver_options={"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes"})
        self.nmpc = nmpc

    def step(self, x):
        return np.array(self.nmpc.optimize(x)).ravel()[self.order]

    def iterations(self):
        return int(self.nmpc._solver.stats().get("iter_count", -1))

    def ok(self):
        return bool(self.nmpc._solver.stats().get("success", False))


class DoMpcTool:
    def __init__(self, prob: Problem, discretization: str):
        import do_mpc

        model = do_mpc.model.Model("discrete" if discretization == "rk4" else "continuous")
        x = model.set_variable("_x", "x", (4, 1))
        u = model.set_variable("_u", "u", (2, 1))
        pathf = prob.path is not None
        if pathf:
            theta = model.set_variable("_x", "theta")
            upf = model.set_variable("_u", "upf")
        if discretization == "rk4":
            model.set_rhs("x", rk4_step(prob.dt)(x, u))
            if pathf:
                model.set_rhs("theta", theta + prob.dt * upf)
        else:
            model.set_rhs("x", bike_rhs(x, u))
            if pathf:
                model.set_rhs("theta", upf)
        if pathf:
            model.set_expression("l", prob.stage_cost(x, u, theta, upf))
            model.set_expression("e", prob.terminal_cost(x, theta))
        else:
            model.set_expression("l", prob.stage_cost(x, u))
            model.set_expression("e", prob.terminal_cost(x))
        model.setup()
        mpc = do_mpc.controller.MPC(model)
        mpc.settings.n_horizon = prob.N
        mpc.settings.t_step = prob.dt
        mpc.settings.store_full_solution = False
        mpc.settings.nlpsol_opts = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": 0}
        if discretization == "collocation":
            mpc.settings.state_discretization = "collocation"
            mpc.settings.collocation_deg = 3
        mpc.set_objective(lterm=model.aux["l"], mterm=model.aux["e"])
        mpc.set_rterm(u=0.0)
        mpc.bounds["lower", "_u", "u"] = prob.u_lb
        mpc.bounds["upper", "_u", "u"] = prob.u_ub
        if pathf:
            mpc.bounds["lower", "_u", "upf"] = prob.path["min"]
            mpc.bounds["upper", "_u", "upf"] = prob.path["max"]
        mpc.setup()
        self.mpc, self.pathf, self.theta = mpc, pathf, 0.0
        mpc.x0 = np.append(prob.x0, 0.0) if pathf else prob.x0
        mpc.set_initial_guess()

    def step(self, x):
        xx = np.append(x, self.theta) if self.pathf else x
        u = np.array(self.mpc.make_step(xx.reshape(-1, 1))).ravel()
        if self.pathf:
            self.theta = float(self.mpc.opt_x_num["_x", 1, 0, -1, "theta"])
            return u[:2]
        return u

    def iterations(self):
        return int(self.mpc.solver_stats.get("iter_count", -1))

    def ok(self):
        return bool(self.mpc.solver_stats.get("success", False))


def rockit_solver(ocp, solver: str) -> None:
    """The NLP solver of a rockit OCP, quiet: fatrop with its structure detection, or IPOPT."""
    if solver == "fatrop":
        ocp.solver("fatrop", {"structure_detection": "auto", "expand": True, "print_time": False,
                              "fatrop": {"print_level": 0}})
    else:
        ocp.solver("ipopt", {"expand": True, "print_time": False, "ipopt": {"print_level": 0, "sb": "yes"}})


class RockitTool:
    def __init__(self, prob: Problem, solver: str, shift_path: bool = False):
        from rockit import MultipleShooting, Ocp

        N, dt = prob.N, prob.dt
        ocp = Ocp(T=N * dt)
        x = ocp.state(4)
        u = ocp.control(2)
        pathf = prob.path is not None
        ocp.set_der(x, bike_rhs(x, u))
        if pathf:
            theta = ocp.state()
            upf = ocp.control()
            ocp.set_der(theta, upf)
            ocp.subject_to(prob.path["min"] <= (upf <= prob.path["max"]))
            ocp.add_objective(ocp.sum(prob.stage_cost(x, u, theta, upf)) + ocp.at_tf(prob.terminal_cost(x, theta)))
            X0 = ocp.parameter(5)
            ocp.set_value(X0, np.append(prob.x0, 0.0))
            ocp.subject_to(ocp.at_t0(ca.vertcat(x, theta)) == X0)
        else:
            ocp.add_objective(ocp.sum(prob.stage_cost(x, u)) + ocp.at_tf(prob.terminal_cost(x)))
            X0 = ocp.parameter(4)
            ocp.set_value(X0, prob.x0)
            ocp.subject_to(ocp.at_t0(x) == X0)
        ocp.subject_to(prob.u_lb[0] <= (u[0] <= prob.u_ub[0]))
        ocp.subject_to(prob.u_lb[1] <= (u[1] <= prob.u_ub[1]))
        rockit_solver(ocp, solver)
        ocp.method(MultipleShooting(N=N, M=1, intg="rk"))
        xs = ocp.sample(ca.vertcat(x, theta) if pathf else x, grid="control")[1]
        us = ocp.sample(ca.vertcat(u, upf) if pathf else u, grid="control-")[1]
        self.fn = ocp.to_function("mpc", [X0, xs, us], [us, xs])
        self.nx = 5 if pathf else 4
        self.xs = np.tile(np.append(prob.x0, 0.0) if pathf else prob.x0, (N + 1, 1)).T
        self.us = np.zeros((3 if pathf else 2, N))
        self.pathf, self.theta, self.shift_path = pathf, 0.0, shift_path
        self.end = prob.path["end"] if pathf else np.inf
        rhs = (lambda x, u: ca.vertcat(bike_rhs(x[:4], u[:2]), u[2])) if pathf else bike_rhs
        self.tail = rk4(rhs, self.nx, 3 if pathf else 2, dt)
        self._iters = -1
        self.ocp = ocp

    def step(self, x):
        xx = np.append(x, self.theta) if self.pathf else x
        us, xs = self.fn(xx, self.xs, self.us)
        us, xs = np.array(us), np.array(xs)
        # warm start as hilo's (ocp/warm_start.py): the solution shifted by one interval, x_N simulated from the
        # shifted x_{N-1} and u_{N-1}; the path variable's plan held where it was once it reaches the path's end
        # (shifted there, it leads the loop into the late local minimum). RockitTool(..., shift_path=True) shifts
        # everything and keeps x_N, as this wrapper did before 2026-12-22 (cost 7.91, 0.137 m from the path)
        held = xs[4].copy() if self.pathf and not self.shift_path and xs[4, -1] >= self.end else None
        self.xs = np.hstack([xs[:, 1:], xs[:, -1:]])
        if held is not None:
            self.xs[4] = held
        if not self.shift_path:
            self.xs[:, -1] = np.array(self.tail(self.xs[:, -2], us[:, -1])).ravel()
        self.us = np.hstack([us[:, 1:], us[:, -1:]])
        if self.pathf:
            self.theta = float(xs[4, 1])
        return us[:2, 0]

    def iterations(self):
        return -1  # a rockit to_function hides its solver's statistics

    def ok(self):
        return None
