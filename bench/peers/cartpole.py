"""Cart-pole swing-up NMPC (problems/cartpole_swingup.yaml) in hilo, do-mpc and rockit (IPOPT and FATROP).

Run in the bench venv:  bench/.venv/bin/python bench/peers/cartpole.py [hilo dompc rockit-ipopt rockit-fatrop]

The OCP, the same in every tool: states (p, theta, dp, dtheta), theta = 0 hanging down and pi upright; input
the force F, |F| <= 10 N; |p| <= 1.5 m at k = 1..N; M 1 kg, m 0.2 kg, l 0.5 m, g 9.81; N 50, dt 0.05 s, one RK4
step per interval (multiple shooting); stage cost 10 p^2 + 10 (theta - pi)^2 + 0.1 dp^2 + 0.1 dtheta^2 +
0.01 F^2 at k = 0..N-1, terminal 100 p^2 + 100 (theta - pi)^2 + 10 dp^2 + 10 dtheta^2. 80 closed-loop steps
(4 s) from rest hanging down, on one CVODES plant (tolerances 1e-10, hilo's own plant settings). Each tool
starts from its cold guess (x0 along the horizon, F = 0) and warm-starts from its previous solution.

The closed-loop cost is hilo's: the stage cost summed over k = 0..steps-1 at the plant's states and the
applied inputs. Step time: the wall time of the whole call that turns x into u (Python included).
"""

from __future__ import annotations

import csv
import math
import sys
import time
from pathlib import Path

import casadi as ca
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from tools import rockit_solver  # noqa: E402

from problems import rk4  # noqa: E402

DT, N, STEPS = 0.05, 50, 80
M, MP, L, G = 1.0, 0.2, 0.5, 9.81
F_MAX, P_MAX = 10.0, 1.5
X0 = np.zeros(4)
XREF = np.array([0.0, math.pi, 0.0, 0.0])
Q, R = np.array([10.0, 10.0, 0.1, 0.1]), 0.01
QN = np.array([100.0, 100.0, 10.0, 10.0])
SPEC = "problems/cartpole_swingup.yaml"
RESULTS = Path(__file__).resolve().parents[1] / "results"


def rhs(x, u):
    th, dp, dth = x[1], x[2], x[3]
    F = u[0]
    den = M + MP * ca.sin(th) ** 2
    ddp = (F + MP * ca.sin(th) * (L * dth ** 2 + G * ca.cos(th))) / den
    ddth = (-F * ca.cos(th) - MP * L * dth ** 2 * ca.cos(th) * ca.sin(th) - (M + MP) * G * ca.sin(th)) / (L * den)
    return ca.vertcat(dp, dth, ddp, ddth)


def stage_cost(x, u):
    e = x - XREF
    return sum(Q[i] * e[i] ** 2 for i in range(4)) + R * u[0] ** 2


def terminal_cost(x):
    e = x - XREF
    return sum(QN[i] * e[i] ** 2 for i in range(4))


def rk4_step() -> ca.Function:
    return rk4(rhs, 4, 1, DT)


class Plant:
    """The cart-pole integrated by CVODES over one sample (abstol = reltol = 1e-10)."""

    def __init__(self):
        x, u = ca.SX.sym("x", 4), ca.SX.sym("u", 1)
        self.F = ca.integrator("cartpole", "cvodes", {"x": x, "u": u, "ode": rhs(x, u)}, 0.0, DT,
                               {"abstol": 1e-10, "reltol": 1e-10})

    def step(self, x, u):
        return np.array(self.F(x0=x, u=u)["xf"]).ravel()


class Hilo:
    """hilo's controller built from the spec (the shipped settings unless overrides say otherwise)."""

    def __init__(self, overrides=()):
        root = Path(__file__).resolve().parents[2]
        sys.path.insert(0, str(root))
        from hilo_cli.control.base import build_controller
        from hilo_cli.loop.problem import load_problem

        self.c = build_controller(load_problem(root / SPEC, list(overrides)))
        self.ok = True

    def step(self, x):
        u, info = self.c.solve(x)
        self.ok = bool(info.success)
        return np.asarray(u, dtype=float).ravel()


class DoMpc:
    """do-mpc on a discrete model (the same RK4 step), terminal bounds on (use_terminal_bounds)."""

    def __init__(self):
        import do_mpc

        model = do_mpc.model.Model("discrete", "SX")
        x = model.set_variable("_x", "x", (4, 1))
        u = model.set_variable("_u", "u", (1, 1))
        model.set_rhs("x", rk4_step()(x, u))
        model.setup()
        mpc = do_mpc.controller.MPC(model)
        s = mpc.settings
        s.n_horizon, s.t_step, s.store_full_solution, s.use_terminal_bounds = N, DT, False, True
        s.nlpsol_opts = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": 0}
        mpc.set_objective(lterm=stage_cost(x, u), mterm=terminal_cost(x))
        mpc.set_rterm(u=0.0)
        mpc.bounds["lower", "_u", "u"], mpc.bounds["upper", "_u", "u"] = -F_MAX, F_MAX
        mpc.bounds["lower", "_x", "x"] = np.array([-P_MAX, -np.inf, -np.inf, -np.inf])
        mpc.bounds["upper", "_x", "x"] = np.array([P_MAX, np.inf, np.inf, np.inf])
        mpc.setup()
        mpc.x0 = X0
        mpc.set_initial_guess()
        self.mpc, self.ok = mpc, True

    def step(self, x):
        u = np.array(self.mpc.make_step(x.reshape(-1, 1))).ravel()
        self.ok = bool(self.mpc.solver_stats.get("success", False))
        return u


class Rockit:
    """rockit's multiple shooting with its RK4 integrator (M = 1), solved by IPOPT or FATROP, warm-started
    from the previous solution shifted by one interval."""

    def __init__(self, solver: str):
        from rockit import MultipleShooting, Ocp

        ocp = Ocp(T=N * DT)
        x = ocp.state(4)
        u = ocp.control()
        ocp.set_der(x, rhs(x, u))
        ocp.add_objective(ocp.sum(stage_cost(x, u)) + ocp.at_tf(terminal_cost(x)))
        X0p = ocp.parameter(4)
        ocp.set_value(X0p, X0)
        ocp.subject_to(ocp.at_t0(x) == X0p)
        ocp.subject_to(-F_MAX <= (u <= F_MAX))
        ocp.subject_to(-P_MAX <= (x[0] <= P_MAX), include_first=False)
        rockit_solver(ocp, solver)
        ocp.method(MultipleShooting(N=N, M=1, intg="rk"))
        xs = ocp.sample(x, grid="control")[1]
        us = ocp.sample(u, grid="control-")[1]
        self.fn = ocp.to_function("mpc", [X0p, xs, us], [us, xs])
        self.xs = np.tile(X0, (N + 1, 1)).T
        self.us = np.zeros((1, N))
        self.ok = None  # a rockit to_function hides its solver's status

    def step(self, x):
        us, xs = self.fn(x, self.xs, self.us)
        us, xs = np.array(us).reshape(1, -1), np.array(xs)
        self.xs = np.hstack([xs[:, 1:], xs[:, -1:]])
        self.us = np.hstack([us[:, 1:], us[:, -1:]])
        return us[:, 0]


def closed_loop(tool, steps: int = STEPS) -> dict:
    plant = Plant()
    x = X0.copy()
    X, U, ms, ok = [x], [], [], []
    for _ in range(steps):
        t0 = time.perf_counter()
        u = tool.step(x)
        ms.append(1e3 * (time.perf_counter() - t0))
        ok.append(tool.ok)
        x = plant.step(x, u)
        X.append(x)
        U.append(u)
    X, U = np.array(X), np.array(U)
    cost = float(sum(float(stage_cost(X[k], U[k])) for k in range(steps)))
    up = np.abs(np.mod(X[:, 1], 2 * math.pi) - math.pi)  # distance to upright
    near = np.nonzero(up < 0.1)[0]
    return {"t": DT * np.arange(steps + 1), "X": X, "U": U, "step_ms": np.array(ms), "success": np.array(ok),
            "cost": cost, "final_error": float(np.max(np.abs(X[-1] - XREF))),
            "p_max": float(np.max(np.abs(X[:, 0]))), "F_max": float(np.max(np.abs(U))),
            "upright_step": int(near[0]) if len(near) else -1}


def run_hilo(overrides=()) -> dict:
    t0 = time.perf_counter()
    tool = Hilo(overrides)
    setup = time.perf_counter() - t0
    return closed_loop(tool) | {"setup_s": setup}


def run_dompc() -> dict:
    t0 = time.perf_counter()
    tool = DoMpc()
    setup = time.perf_counter() - t0
    return closed_loop(tool) | {"setup_s": setup}


def run_rockit(solver: str = "ipopt") -> dict:
    t0 = time.perf_counter()
    tool = Rockit(solver)
    setup = time.perf_counter() - t0
    return closed_loop(tool) | {"setup_s": setup}


RUNS = {
    "hilo": run_hilo,
    "hilo-fatrop": lambda: run_hilo(["controller.solver.name=fatrop"]),
    "dompc": run_dompc,
    "rockit-ipopt": lambda: run_rockit("ipopt"),
    "rockit-fatrop": lambda: run_rockit("fatrop"),
}


def save_csv(r: dict, path: Path) -> None:
    """t, the states, F (empty on the last row) and the step's wall time in ms."""
    path.parent.mkdir(parents=True, exist_ok=True)
    n = len(r["U"])
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t", "p", "theta", "dp", "dtheta", "F", "step_ms"])
        for k in range(n + 1):
            tail = [f"{r['U'][k][0]:.12g}", f"{r['step_ms'][k]:.4g}"] if k < n else ["", ""]
            w.writerow([f"{r['t'][k]:.6g}", *(f"{v:.12g}" for v in r["X"][k]), *tail])


def row(name: str, r: dict) -> str:
    ms = r["step_ms"]
    fails = int(np.sum([o is False for o in r["success"]]))
    return (f"{name:<14} {r['setup_s']:7.2f} {np.median(ms):8.2f} {np.max(ms):8.1f} {r['cost']:11.4f} "
            f"{r['upright_step']:8d} {r['final_error']:9.2e} {r['p_max']:6.3f} {fails:5d}")


if __name__ == "__main__":
    names = sys.argv[1:] or list(RUNS)
    print(f"{'cart-pole':<14} {'setup s':>7} {'med ms':>8} {'max ms':>8} {'cost':>11} {'upright':>8} "
          f"{'end err':>9} {'|p|max':>6} {'fail':>5}")
    for name in names:
        res = RUNS[name]()
        if name != "hilo" and not name.startswith("hilo-"):
            save_csv(res, RESULTS / f"cartpole_{name.replace('-', '_')}.csv")
        print(row(name, res), flush=True)
