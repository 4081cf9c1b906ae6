"""do-mpc's CSTR example (Klatt and Engell's van de Vusse reactor), robust and nominal, as a hilo peer.

Run in the bench venv:  bench/.venv/bin/python bench/peers/cstr_dompc.py   (writes bench/results/cstr_dompc_*.csv)

The facts below were read from do-mpc's repository (do-mpc/do-mpc, examples/CSTR at commit 85237f2, the
``mpc.settings`` API of do-mpc 5.x; template_model.py at ad830a6, the same equations) and from the installed
do_mpc 5.1.2 (bench/.venv/.../do_mpc/controller/_mpc.py, optimizer.py, controller/_controllersettings.py).
The code here is written from those facts, not copied.

Model (template_model.py), time in hours, continuous:
  states C_a, C_b [mol/l], T_R, T_K [deg C]; inputs F [1/h] (feed per volume), Q_dot [kW]; uncertain alpha, beta.
  K_1 = beta*K0_ab*exp(-E_A_ab/(T_R + 273.15)), K_2 = K0_bc*exp(-E_A_bc/(T_R + 273.15)),
  K_3 = K0_ad*exp(-alpha*E_A_ad/(T_R + 273.15))
  dC_a/dt = F*(C_A0 - C_a) - K_1*C_a - K_3*C_a^2
  dC_b/dt = -F*C_b + K_1*C_a - K_2*C_b
  dT_R/dt = (K_1*C_a*H_R_ab + K_2*C_b*H_R_bc + K_3*C_a^2*H_R_ad)/(-Rou*Cp) + F*(T_in - T_R)
            + K_w*A_R*(T_K - T_R)/(Rou*Cp*V_R)
  dT_K/dt = (Q_dot + K_w*A_R*(T_R - T_K))/(m_k*Cp_k)
  K0_ab = K0_bc = 1.287e12, K0_ad = 9.043e9, E_A_ab = E_A_bc = 9758.3, E_A_ad = 8560, H_R_ab = 4.2,
  H_R_bc = -11, H_R_ad = -41.85, Rou = 0.9342, Cp = 3.01, Cp_k = 2, A_R = 0.215, V_R = 10.01, m_k = 5,
  T_in = 130, K_w = 4032, C_A0 = (5.7 + 4.5)/2 = 5.1.

Controller (template_mpc.py): N 20, t_step 0.005 h, n_robust 1, open_loop 0, collocation radau degree 2 with
  1 finite element per step; scaling T_R 100, T_K 100, Q_dot 2000, F 100 (C_a, C_b 1); lterm = mterm =
  (C_b - 0.6)^2; set_rterm(F=0.1, Q_dot=1e-3); bounds 0.1 <= C_a, C_b <= 2, 50 <= T_R, 50 <= T_K <= 140,
  5 <= F <= 100, -8500 <= Q_dot <= 0; set_nl_cons('T_R', T_R, ub=140, soft_constraint=True,
  penalty_term_cons=1e2); uncertainty alpha in {1, 1.05, 0.95}, beta in {1, 1.1, 0.9} (itertools.product:
  9 combinations, alpha the outer loop). mpc.u0 is never set: it is zero (F 0, Q_dot 0), the u_prev of the
  first step and the initial guess of the inputs; the states' guess is x0 everywhere.
Simulator (template_simulator.py): cvodes, abstol = reltol = 1e-10, t_step 0.005; the truth alpha = 1, beta = 1.
main.py: x0 = (C_a 0.8, C_b 0.5, T_R 134.14, T_K 130.0) for mpc and simulator, state feedback, 50 steps,
  make_step timed with do_mpc.tools.Timer.

How do-mpc 5.1.2 builds the NLP (controller/_mpc.py, _prepare_nlp):
- Scaling: the decision variables are value/scale; the costs, model and constraints see the unscaled
  values. The rterm is the exception: rterm_factor' (u_k/s - u_{k-1}/s)^2 on the *scaled* inputs (u_{-1} =
  u_prev/s), so in physical units the weights are 0.1/100^2 = 1e-5 on F and 1e-3/2000^2 = 2.5e-10 on Q_dot.
- Stages: lterm at (x_k, u_k) for k = 0..N-1, mterm at x_N, the rterm for k = 0..N-1 (k = 0 against u_prev).
- Scenarios: the tree branches into the 9 combinations at k = 0 only (n_robust 1); u_0 is shared, every
  scenario has its own u_1..u_{N-1} and keeps its parameters. Each term is added once per branch with
  weight omega_k = 1/n_scenarios[k+1] (= 1/9 for every k here), so the objective is the plain mean of the
  9 scenario costs (at k = 0 the 9 branches times 1/9 give the shared stage weight 1).
- Soft constraint: one slack per stage k = 0..N-1 and per scenario (nl_cons_single_slack False), eps >= 0
  (no maximum), T_R - eps <= 140 at the start of each interval, x_k for k = 0..N-1 (never x_N; not at the
  collocation points, nl_cons_check_colloc_points False); penalty linear, 100*eps, added once per branch and
  NOT weighted by omega: in the robust problem each scenario's slack costs 100 against a stage cost of
  weight 1/9 (900 relative to a scenario's own cost), at k = 0 the one slack is counted 9 times (x_0 is
  fixed, so it is a constant).
- State bounds (cons_check_colloc_points True): on every collocation point and node of x_1..x_{N-1}
  (casadi slice 1:N), not on x_N nor on the last interval's collocation points (use_terminal_bounds False).

Against hilo (problems/cstr_nominal.yaml, cstr_robust.yaml): hilo's soft row holds at k = 1..N and its bounds
at the nodes x_1..x_N; on these loops that moves nothing beyond the solver's tolerance. hilo refuses a
model.u0 outside the inputs' bounds, so the specs start from F = 5 and CASES has do-mpc runs from there too.
The robust NLP is nearly flat in Q_dot: at IPOPT's default tol 1e-8 do-mpc's robust loop ends with T_R max
136.11, solved to 1e-12 with 136.28 (hilo: 136.27 at its defaults).
"""

from __future__ import annotations

import csv
import sys
import time
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parents[1] / "results"
X0 = np.array([0.8, 0.5, 134.14, 130.0])
STATES = ("C_a", "C_b", "T_R", "T_K")
INPUTS = ("F", "Q_dot")
STEPS, DT, N = 50, 0.005, 20
RTERM = {"F": 0.1, "Q_dot": 1e-3}
SCALE = {"T_R": 100.0, "T_K": 100.0, "F": 100.0, "Q_dot": 2000.0}
ALPHA, BETA = [1.0, 1.05, 0.95], [1.0, 1.1, 0.9]

PAR = dict(K0_ab=1.287e12, K0_bc=1.287e12, K0_ad=9.043e9, E_A_ab=9758.3, E_A_bc=9758.3, E_A_ad=8560.0,
           H_R_ab=4.2, H_R_bc=-11.0, H_R_ad=-41.85, Rou=0.9342, Cp=3.01, Cp_k=2.0, A_R=0.215, V_R=10.01,
           m_k=5.0, T_in=130.0, K_w=4032.0, C_A0=(5.7 + 4.5) / 2.0)


def cstr_rhs(x, u, alpha, beta, exp):
    """The reactor's right-hand side; exp is casadi's or numpy's."""
    p = PAR
    C_a, C_b, T_R, T_K = x
    F, Q_dot = u
    K_1 = beta * p["K0_ab"] * exp(-p["E_A_ab"] / (T_R + 273.15))
    K_2 = p["K0_bc"] * exp(-p["E_A_bc"] / (T_R + 273.15))
    K_3 = p["K0_ad"] * exp(-alpha * p["E_A_ad"] / (T_R + 273.15))
    heat = (K_1 * C_a * p["H_R_ab"] + K_2 * C_b * p["H_R_bc"] + K_3 * C_a ** 2 * p["H_R_ad"]) / (-p["Rou"] * p["Cp"])
    return [F * (p["C_A0"] - C_a) - K_1 * C_a - K_3 * C_a ** 2,
            -F * C_b + K_1 * C_a - K_2 * C_b,
            heat + F * (p["T_in"] - T_R) + p["K_w"] * p["A_R"] * (T_K - T_R) / (p["Rou"] * p["Cp"] * p["V_R"]),
            (Q_dot + p["K_w"] * p["A_R"] * (T_R - T_K)) / (p["m_k"] * p["Cp_k"])]


def build_model():
    import casadi as ca
    import do_mpc

    model = do_mpc.model.Model("continuous", "SX")
    x = [model.set_variable("_x", n) for n in STATES]
    u = [model.set_variable("_u", n) for n in INPUTS]
    alpha = model.set_variable("_p", "alpha")
    beta = model.set_variable("_p", "beta")
    for name, rhs in zip(STATES, cstr_rhs(x, u, alpha, beta, ca.exp)):
        model.set_rhs(name, rhs)
    model.setup()
    return model


def collocation_settings(mpc, horizon: int, t_step: float, robust: bool, elements: int,
                         tol: float | None = None) -> None:
    """The settings do-mpc's examples share (this one and the batch bioreactor's): Radau collocation of degree 2
    with ``elements`` finite elements a step, n_robust 1 where robust, IPOPT silent (``tol``: its tol)."""
    s = mpc.settings
    s.n_horizon, s.t_step, s.n_robust, s.open_loop = horizon, t_step, (1 if robust else 0), False
    s.state_discretization, s.collocation_type, s.collocation_deg = "collocation", "radau", 2
    s.collocation_ni = elements
    s.store_full_solution = False
    s.nlpsol_opts = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": 0}
    if tol is not None:
        s.nlpsol_opts["ipopt.tol"] = tol


def build_mpc(model, robust: bool, tol: float | None = None):
    import do_mpc

    mpc = do_mpc.controller.MPC(model)
    collocation_settings(mpc, N, DT, robust, 1, tol)
    for name, val in SCALE.items():
        mpc.scaling["_x" if name in STATES else "_u", name] = val
    cost = (model.x["C_b"] - 0.6) ** 2
    mpc.set_objective(lterm=cost, mterm=cost)
    mpc.set_rterm(**RTERM)
    for name, lo, hi in (("C_a", 0.1, 2.0), ("C_b", 0.1, 2.0), ("T_R", 50.0, None), ("T_K", 50.0, 140.0)):
        mpc.bounds["lower", "_x", name] = lo
        if hi is not None:
            mpc.bounds["upper", "_x", name] = hi
    mpc.bounds["lower", "_u", "F"], mpc.bounds["upper", "_u", "F"] = 5.0, 100.0
    mpc.bounds["lower", "_u", "Q_dot"], mpc.bounds["upper", "_u", "Q_dot"] = -8500.0, 0.0
    mpc.set_nl_cons("T_R", model.x["T_R"], ub=140, soft_constraint=True, penalty_term_cons=1e2)
    if robust:
        mpc.set_uncertainty_values(alpha=np.array(ALPHA), beta=np.array(BETA))
    else:
        mpc.set_uncertainty_values(alpha=np.array([1.0]), beta=np.array([1.0]))
    mpc.setup()
    return mpc


def build_simulator(model, alpha: float = 1.0, beta: float = 1.0):
    import do_mpc

    sim = do_mpc.simulator.Simulator(model)
    sim.set_param(integration_tool="cvodes", abstol=1e-10, reltol=1e-10, t_step=DT)
    p_num = sim.get_p_template()
    p_num["alpha"], p_num["beta"] = alpha, beta
    sim.set_p_fun(lambda t: p_num)
    sim.setup()
    return sim


def closed_loop_costs(X: np.ndarray, U: np.ndarray, u0=None) -> dict:
    """The closed-loop cost as hilo's summary.json counts it: the stage cost (C_b - 0.6)^2 at k = 0..steps-1
    plus do-mpc's rate term on its scaled inputs along the loop (u_{-1} = u0, do-mpc's default 0); the two
    parts, and the hottest reactor temperature."""
    stage = float(np.sum((X[:-1, 1] - 0.6) ** 2))
    prev = np.vstack([np.zeros((1, 2)) if u0 is None else np.reshape(u0, (1, 2)), U[:-1]])
    s = np.array([SCALE["F"], SCALE["Q_dot"]])
    rate = float(np.sum(np.array([RTERM["F"], RTERM["Q_dot"]]) * ((U - prev) / s) ** 2))
    return {"cost": stage + rate, "stage_cost": stage, "rate_cost": rate, "T_R_max": float(np.max(X[:, 2]))}


def run_dompc(robust: bool, steps: int = STEPS, alpha: float = 1.0, beta: float = 1.0, u0=None,
              tol: float | None = None) -> dict:
    """The example's closed loop: t, X (steps+1 x 4), U (steps x 2), step_ms (mpc.make_step), success.
    u0: mpc.u0 (the u_prev of the first step and the inputs' first guess); None is the example's zero.
    tol: IPOPT's tol (None: its default 1e-8, as the example)."""
    model = build_model()
    mpc = build_mpc(model, robust, tol)
    sim = build_simulator(model, alpha, beta)
    x = X0.reshape(-1, 1)
    mpc.x0, sim.x0 = x, x
    if u0 is not None:
        mpc.u0 = np.asarray(u0, dtype=float).reshape(-1, 1)
    mpc.set_initial_guess()
    sim.set_initial_guess()
    X, U, ms, ok, it = [X0.copy()], [], [], [], []
    for _ in range(steps):
        t0 = time.perf_counter()
        u = mpc.make_step(x)
        ms.append(1e3 * (time.perf_counter() - t0))
        ok.append(bool(mpc.solver_stats.get("success", False)))
        it.append(int(mpc.solver_stats.get("iter_count", -1)))
        x = sim.make_step(u)
        X.append(np.array(x).ravel())
        U.append(np.array(u).ravel())
    X, U = np.array(X), np.array(U)
    out = {"t": DT * np.arange(steps + 1), "X": X, "U": U, "step_ms": np.array(ms), "success": np.array(ok),
           "iterations": np.array(it)}
    out.update(closed_loop_costs(X, U, u0))
    return out


def save_csv(res: dict, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t", *STATES, *INPUTS, "step_ms"])
        n = len(res["U"])
        for k in range(n + 1):
            u = res["U"][k] if k < n else [float("nan")] * 2
            ms = res["step_ms"][k] if k < n else float("nan")
            w.writerow([f"{res['t'][k]:.6g}", *(f"{v:.12g}" for v in res["X"][k]), *(f"{v:.12g}" for v in u),
                        f"{ms:.4g}"])


def summary_row(name: str, res: dict) -> str:
    ms = res["step_ms"]
    return (f"{name:<18} {np.median(ms):9.1f} {np.max(ms):9.1f} {res['cost']:12.8f} {res['rate_cost']:10.4g} "
            f"{res['T_R_max']:9.3f} {res['X'][-1, 1]:8.4f} {int(np.sum(~res['success'])):5d}")


# the cases of __main__ (robust, u0, tol): do-mpc's example robust and nominal as it ships (u0 never set, so
# its first rate term starts from zero), the runs hilo's closed loops are compared with
# (tests/test_peer_benchmarks.py); and the robust one solved to IPOPT tol 1e-12: the robust NLP is nearly flat
# (in Q_dot above all), so at the default tol 1e-8 do-mpc's closed loop drifts from the converged one
CASES = {"robust": (True, None, None), "nominal": (False, None, None), "robust_tol12": (True, None, 1e-12)}

if __name__ == "__main__":
    cases = [a for a in sys.argv[1:]] or list(CASES)
    print(f"{'do-mpc CSTR':<18} {'med ms':>9} {'max ms':>9} {'cost':>12} {'rate':>10} {'T_R max':>9} "
          f"{'C_b end':>8} {'fail':>5}")
    for case in cases:
        robust, u0, tol = CASES[case]
        res = run_dompc(robust=robust, u0=u0, tol=tol)
        save_csv(res, RESULTS / f"cstr_dompc_{case}.csv")
        print(summary_row(case, res), flush=True)
