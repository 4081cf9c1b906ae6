"""Linear MPC on the chain of masses (bench/chain_spec.py): hilo's default (solver.name auto) against OSQP on
the same sparse QP (CasADi's osqp plugin, eps 1e-9, polished) in one run, at 8, 32 and 64 states (N 20), and
the routes' growth in N at 64 states (N 10, 20, 40, 80): median solve (warm), the first solve (cold), the
controller's setup (the first compile goes to the cache; run twice for the cached setup), the largest input
difference to OSQP along the same closed loop, and fitted exponents t ~ N^a.

    .venv/bin/python bench/lmpc_chain.py [--steps 20] [--out bench/results/lmpc_chain.txt]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))
sys.path.insert(0, str(ROOT / "tests"))

from chain_spec import chain_spec  # noqa: E402


def run(masses: int, horizon: int, steps: int, solver: str | None, route=None) -> dict:
    from hilo_cli.control.base import build_controller
    from hilo_cli.control.lmpc_auto import AutoController, build_route
    from hilo_cli.loop.closed_loop import run_closed_loop

    from helpers import problem_from_text

    p = problem_from_text(chain_spec(masses, horizon, solver=solver, steps=steps))
    t0 = time.perf_counter()
    c = build_controller(p) if route is None else AutoController(build_route(p, route), route)
    setup = time.perf_counter() - t0
    res = run_closed_loop(p, controller=c)
    t = np.array([i.solve_time for i in res.infos])
    return {"U": res.U, "ok": res.success, "setup": setup, "first": t[0], "median": float(np.median(t[1:])),
            "mode": res.infos[0].mode or solver}


def exponent(N, t) -> float:
    return float(np.polyfit(np.log(N), np.log(t), 1)[0])


def main():
    from hilo_cli.control.lmpc_auto import Route

    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "lmpc_chain.txt")
    args = ap.parse_args()
    lines = ["# hilo lmpc (solver.name auto, the default) against OSQP on the same sparse QP, chain of masses,",
             f"# {args.steps} closed-loop steps; times in ms (solve: the solver call alone), setup in s.", "",
             f"{'states':>6} {'N':>3} {'route':<44} {'setup s':>8} {'cold ms':>9} {'median ms':>10} "
             f"{'OSQP median':>12} {'speed-up':>9} {'max |du|':>9}"]
    for masses in (4, 16, 32):
        auto = run(masses, 20, args.steps, None)
        osqp = run(masses, 20, args.steps, "osqp")
        diff = float(np.abs(auto["U"] - osqp["U"]).max())
        lines.append(f"{2 * masses:>6} {20:>3} {auto['mode'][:44]:<44} {auto['setup']:>8.2f} "
                     f"{auto['first'] * 1e3:>9.3f} {auto['median'] * 1e3:>10.3f} {osqp['median'] * 1e3:>12.2f} "
                     f"{osqp['median'] / auto['median']:>8.0f}x {diff:>9.1e}")
        print(lines[-1], flush=True)
    lines += ["", "# growth in N at 64 states: each route (and the default), median ms; exponent of t ~ N^a", "",
              f"{'route':<34} " + " ".join(f"{'N ' + str(n):>9}" for n in (10, 20, 40, 80)) + f" {'exponent':>9}"]
    Ns = (10, 20, 40, 80)
    for label, route in (("default (auto)", None), ("sparse QP, hpipm", Route("sparse", "hpipm")),
                         ("condensed QP, daqp", Route("condensed", "daqp")),
                         ("generated C (N <= 40)", Route("generated", "generated"))):
        times = []
        for n in Ns:
            if route is not None and route.kind == "generated" and n > 40:
                break
            r = run(32, n, min(args.steps, 10), None, route)
            times.append(r["median"])
            if route is None:
                label_n = r["mode"].split(";")[0]
                print(f"  N {n}: {label_n}", flush=True)
        cells = " ".join(f"{t * 1e3:>9.3f}" for t in times) + " " * 10 * (len(Ns) - len(times))
        lines.append(f"{label:<34} {cells} {exponent(Ns[:len(times)], times):>9.2f}")
        print(lines[-1], flush=True)
    args.out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
