"""do-mpc's batch bioreactor example (fed-batch penicillin production), nominal and robust, as a hilo peer.

Run in the bench venv:  bench/.venv/bin/python bench/peers/batch_dompc.py [nominal] [robust]
(writes bench/results/batch_dompc_<case>.csv and prints do-mpc's and hilo's step times side by side)

The facts below were read from do-mpc's repository (do-mpc/do-mpc, examples/batch_reactor: template_model.py,
template_mpc.py, template_simulator.py, main.py, as also copied into do_mpc/opcua_wrapper/Bio-test.py) and
written here from those facts, with the ``mpc.settings`` API of do-mpc 5.1.2 (as bench/peers/cstr_dompc.py).

Model, time in hours, continuous: states X_s (biomass), S_s (substrate), P_s (product), V_s (volume); input inp
  (feed flow); certain mu_m = 0.02, K_m = 0.05, K_i = 5, v_par = 0.004, Y_p = 1.2; uncertain Y_x, S_in.
  mu_S = mu_m*S_s/(K_m + S_s + S_s^2/K_i)
  dX_s/dt = mu_S*X_s - inp/V_s*X_s
  dS_s/dt = -mu_S*X_s/Y_x - v_par*X_s/Y_p + inp/V_s*(S_in - S_s)
  dP_s/dt = v_par*X_s - inp/V_s*P_s
  dV_s/dt = inp
Controller: N 20, t_step 1.0, n_robust 1, open_loop 0, Radau collocation of degree 2 with 2 finite elements
  per step; mterm = lterm = -P_s; set_rterm(inp=1.0); no scaling; bounds X_s >= 0, S_s >= -0.01, P_s >= 0,
  V_s >= 0, X_s <= 3.7, P_s <= 3.0, 0 <= inp <= 0.2; uncertainty Y_x in {0.5, 0.4, 0.3}, S_in in {200, 220,
  180} (9 combinations). mpc.u0 is not set: zero.
Simulator: t_step 1.0, the true Y_x = 0.5, S_in = 200 (here CVODES at 1e-10, as the CSTR's peer).
main.py: x0 = (X_s 1.0, S_s 0.5, P_s 0, V_s 120) for mpc and simulator, state feedback; here 100 steps.

Against hilo (problems/batch_bioreactor.yaml, batch_bioreactor_robust.yaml): do-mpc's state bounds hold at the
collocation points of x_1..x_{N-1} as well and not at x_N, hilo's at the nodes x_1..x_N; the biomass rides on
its bound X_s <= 3.7 from about step 60, so the loops may differ there by the solvers' tolerance and that.
"""

from __future__ import annotations

import csv
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import cstr_dompc  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "bench" / "results"
X0 = np.array([1.0, 0.5, 0.0, 120.0])
STATES, INPUTS = ("X_s", "S_s", "P_s", "V_s"), ("inp",)
STEPS, DT, N = 100, 1.0, 20
Y_X, S_IN = [0.5, 0.4, 0.3], [200.0, 220.0, 180.0]
CERTAIN = dict(mu_m=0.02, K_m=0.05, K_i=5.0, v_par=0.004, Y_p=1.2)


def build_model():
    import do_mpc

    model = do_mpc.model.Model("continuous", "SX")
    X_s, S_s, P_s, V_s = (model.set_variable("_x", n) for n in STATES)
    inp = model.set_variable("_u", "inp")
    Y_x, S_in = model.set_variable("_p", "Y_x"), model.set_variable("_p", "S_in")
    c = CERTAIN
    mu_S = c["mu_m"] * S_s / (c["K_m"] + S_s + S_s ** 2 / c["K_i"])
    model.set_rhs("X_s", mu_S * X_s - inp / V_s * X_s)
    model.set_rhs("S_s", -mu_S * X_s / Y_x - c["v_par"] * X_s / c["Y_p"] + inp / V_s * (S_in - S_s))
    model.set_rhs("P_s", c["v_par"] * X_s - inp / V_s * P_s)
    model.set_rhs("V_s", inp)
    model.setup()
    return model


def build_mpc(model, robust: bool):
    import do_mpc

    mpc = do_mpc.controller.MPC(model)
    cstr_dompc.collocation_settings(mpc, N, DT, robust, 2)
    mpc.set_objective(mterm=-model.x["P_s"], lterm=-model.x["P_s"])
    mpc.set_rterm(inp=1.0)
    for name, lo in (("X_s", 0.0), ("S_s", -0.01), ("P_s", 0.0), ("V_s", 0.0)):
        mpc.bounds["lower", "_x", name] = lo
    mpc.bounds["upper", "_x", "X_s"], mpc.bounds["upper", "_x", "P_s"] = 3.7, 3.0
    mpc.bounds["lower", "_u", "inp"], mpc.bounds["upper", "_u", "inp"] = 0.0, 0.2
    if robust:
        mpc.set_uncertainty_values(Y_x=np.array(Y_X), S_in=np.array(S_IN))
    else:
        mpc.set_uncertainty_values(Y_x=np.array(Y_X[:1]), S_in=np.array(S_IN[:1]))
    mpc.setup()
    return mpc


def build_simulator(model):
    import do_mpc

    sim = do_mpc.simulator.Simulator(model)
    sim.set_param(integration_tool="cvodes", abstol=1e-10, reltol=1e-10, t_step=DT)
    p_num = sim.get_p_template()
    p_num["Y_x"], p_num["S_in"] = Y_X[0], S_IN[0]
    sim.set_p_fun(lambda t: p_num)
    sim.setup()
    return sim


def run_dompc(robust: bool, steps: int = STEPS) -> dict:
    """The example's closed loop: t, X (steps+1 x 4), U (steps x 1), step_ms (mpc.make_step), success."""
    model = build_model()
    mpc, sim = build_mpc(model, robust), build_simulator(model)
    x = X0.reshape(-1, 1)
    mpc.x0, sim.x0 = x, x
    mpc.set_initial_guess()
    sim.set_initial_guess()
    X, U, ms, ok = [X0.copy()], [], [], []
    for _ in range(steps):
        t0 = time.perf_counter()
        u = mpc.make_step(x)
        ms.append(1e3 * (time.perf_counter() - t0))
        ok.append(bool(mpc.solver_stats.get("success", False)))
        x = sim.make_step(u)
        X.append(np.array(x).ravel())
        U.append(np.array(u).ravel())
    return {"t": DT * np.arange(steps + 1), "X": np.array(X), "U": np.array(U), "step_ms": np.array(ms),
            "success": np.array(ok)}


def save_csv(res: dict, path: Path) -> None:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t", *STATES, *INPUTS, "step_ms"])
        n = len(res["U"])
        for k in range(n + 1):
            u = res["U"][k] if k < n else [float("nan")]
            ms = res["step_ms"][k] if k < n else float("nan")
            w.writerow([f"{res['t'][k]:.6g}", *(f"{v:.12g}" for v in res["X"][k]), *(f"{v:.12g}" for v in u),
                        f"{ms:.4g}"])


def hilo_median_ms(spec: str) -> tuple[float, str]:
    """hilo's median step (summary.json's solve_time_s) and mode for the shipped spec as `hilo run` runs it
    (its 100 steps reach auto's compile threshold: the first run compiles, later ones load the cache)."""
    import json
    import tempfile

    out = Path(tempfile.mkdtemp())
    subprocess.run([str(Path(sys.executable).parent / "hilo"), "run", str(ROOT / "problems" / f"{spec}.yaml"),
                    "--out", str(out), "--no-plots", "--quiet"], check=True, cwd=ROOT)
    s = json.loads((out / "summary.json").read_text())
    return 1e3 * s["solve_time_s"]["median"], s["solver_mode"]


if __name__ == "__main__":
    cases = sys.argv[1:] or ["nominal", "robust"]
    print(f"{'batch bioreactor':<10} {'do-mpc med ms':>14} {'hilo med ms':>12} {'ratio':>7} {'P_s end':>9} "
          f"{'fail':>5}  hilo's mode")
    for case in cases:
        res = run_dompc(robust=case == "robust")
        save_csv(res, RESULTS / f"batch_dompc_{case}.csv")
        ms, mode = hilo_median_ms("batch_bioreactor" + ("_robust" if case == "robust" else ""))
        med = float(np.median(res["step_ms"]))
        print(f"{case:<10} {med:14.2f} {ms:12.2f} {med / ms:6.1f}x {res['X'][-1, 2]:9.5f} "
              f"{int(np.sum(~res['success'])):5d}  {mode}", flush=True)
