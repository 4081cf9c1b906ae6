"""NMPC side by side: hilo against HILO-MPC, do-mpc and rockit (IPOPT and fatrop) on the bike set-point
("box") problem and on path following, in one run on one machine.

    python3 -m venv bench/.venv && bench/.venv/bin/pip install -e . -r bench/requirements.txt
    bench/.venv/bin/python bench/nmpc_peers.py [--only bike|path|cstr|cstr_robust|cartpole] [--tools hilo,rockit,...]
                                                [--rounds N]

Every tool's controller runs the same closed loop against the same CVODES plant, ``--rounds`` times (default
3), the tools taking turns. Per problem and tool it prints the setup time of the first round (with an empty
compile cache: generating and compiling C included, where a mode compiles) and of the later ones, the median over
the rounds of the median wall time of a closed-loop step (the whole call that turns x into u, Python
included), the rounds' medians (their spread: the shared 2-core machine moves a tool's time by up to 1.6x
between runs), the max, the solver iterations, the steps whose solve failed (where the tool tells), the
closed-loop cost (set point: sum of 10 (v - 2)^2; path:
the same path-following stage cost, evaluated with each tool's own path variable where it has one, and the
largest distance to the path) and the worst input-bound violation, then hilo's speed ratio to each peer.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent / "peers"))
import tools  # noqa: E402

from problems import BIKE, PATH, Plant  # noqa: E402

HILO_CONFIGS = {
    # the shipped spec (the set point: collocation; path following: rk4) under the default solver (auto: compiled
    # SQP at 100 steps and more, IPOPT on a failed step), and under IPOPT
    "hilo auto (shipped spec)": ["controller.solver.name=auto"],
    "hilo (shipped spec, ipopt)": ["controller.solver.name=ipopt"],
    "hilo ipopt rk4": ["model.discretization.method=rk4", "controller.solver.name=ipopt"],
    "hilo fatrop rk4": ["model.discretization.method=rk4", "controller.solver.name=fatrop"],
    "hilo sqp rk4": ["model.discretization.method=rk4", "controller.solver.name=sqpmethod"],
    "hilo sqp rk4 compiled": ["model.discretization.method=rk4", "controller.solver.name=sqpmethod",
                              "controller.solver.compile=true"],
    "hilo RTI rk4 compiled": ["model.discretization.method=rk4", "controller.solver.name=sqpmethod",
                              "controller.solver.compile=true", "controller.solver.real_time_iteration=true"],
    "hilo sqp rk4 single shooting compiled": ["model.discretization.method=rk4", "controller.solver.name=sqpmethod",
                                              "controller.transcription=single_shooting",
                                              "controller.solver.compile=true"],
    "hilo RTI rk4 single shooting compiled": ["model.discretization.method=rk4", "controller.solver.name=sqpmethod",
                                              "controller.transcription=single_shooting",
                                              "controller.solver.compile=true",
                                              "controller.solver.real_time_iteration=true"],
    # the exact Hessian, not convexified: faster where the QPs stay convex (the set point), unsafe elsewhere
    "hilo sqp rk4 compiled, exact Hessian": ["model.discretization.method=rk4", "controller.solver.name=sqpmethod",
                                             "controller.solver.compile=true",
                                             "controller.solver.options={convexify_strategy: none}"],
    "hilo RTI rk4 compiled, exact Hessian": ["model.discretization.method=rk4", "controller.solver.name=sqpmethod",
                                             "controller.solver.compile=true",
                                             "controller.solver.real_time_iteration=true",
                                             "controller.solver.options={convexify_strategy: none}"],
}


def peers(prob):
    out = {name: (lambda o=o: tools.HiloTool(prob, o)) for name, o in HILO_CONFIGS.items()}
    out.update({
        "HILO-MPC rk4": lambda: tools.HiloMpcTool(prob, "rk4"),
        "HILO-MPC collocation": lambda: tools.HiloMpcTool(prob, "collocation"),
        "do-mpc rk4": lambda: tools.DoMpcTool(prob, "rk4"),
        "do-mpc collocation": lambda: tools.DoMpcTool(prob, "collocation"),
        "rockit ipopt": lambda: tools.RockitTool(prob, "ipopt"),
        "rockit fatrop": lambda: tools.RockitTool(prob, "fatrop"),
        # path following: the path variable's plan shifted with the rest (the late local minimum)
        "rockit fatrop, path variable shifted": lambda: tools.RockitTool(prob, "fatrop", shift_path=True),
    })
    return out


def path_distance(px, py):
    th = np.linspace(0, 2 * np.pi, 20001)
    cx, cy = 30 - 14 * np.cos(th), 30 - 16 * np.sin(th)
    return np.array([np.min(np.hypot(cx - a, cy - b)) for a, b in zip(px, py)])


def common_steps(Xa, Xb, tol: float = 1e-6) -> int:
    """The steps two closed loops share: those before the first state that differs by more than tol (relative
    to the state's range along the loops)."""
    scale = np.maximum(np.ptp(np.vstack([Xa, Xb]), axis=0), 1e-9)
    apart = np.flatnonzero(np.max(np.abs(Xa - Xb) / scale, axis=1) > tol)
    return int(apart[0]) if len(apart) else len(Xa)


def interleaved(prob, makers: dict, rounds: int) -> dict:
    """Each tool's loop ``rounds`` times, the tools taking turns (so that a slow spell of the shared machine hits
    all of them); per tool the last round's result with "median" the median of the rounds' medians, "rounds"
    those medians and "all_times" every round's step times. A tool that fails is reported and dropped."""
    out: dict = {}
    for _ in range(max(rounds, 1)):
        for name, make in makers.items():
            if name in out and out[name] is None:
                continue
            try:
                r = run(prob, make)
            except Exception as e:  # a peer that cannot do the problem is reported, not fatal
                print(f"{name:40s} failed: {str(e).splitlines()[0][:100]}")
                out[name] = None
                continue
            prev = out.get(name)
            r["rounds"] = (prev["rounds"] if prev else []) + [r["median"]]
            r["all_times"] = (prev["all_times"] if prev else []) + [r["times"]]
            r["setups"] = (prev["setups"] if prev else []) + [r["setup"]]
            out[name] = r
    for r in out.values():
        if r is not None:
            r["median"] = statistics.median(r["rounds"])
            r["first_setup"] = r["setups"][0]  # with an empty compile cache: compiling included
            r["setup"] = statistics.median(r["setups"][1:] or r["setups"])
    return {k: v for k, v in out.items() if v is not None}


def run(prob, make):
    t0 = time.perf_counter()
    ctrl = make()
    setup = time.perf_counter() - t0
    plant = Plant(prob.dt)
    x = prob.x0.copy()
    X, U, times, iters, failed = [x], [], [], [], 0
    for _ in range(prob.steps):
        t = time.perf_counter()
        u = ctrl.step(x)
        times.append(time.perf_counter() - t)
        iters.append(ctrl.iterations())
        failed += ctrl.ok() is False
        x = plant.step(x, u)
        U.append(u)
        X.append(x)
    X, U = np.array(X), np.array(U)
    viol = float(np.max(np.maximum(np.maximum(prob.u_lb - U, U - prob.u_ub), 0.0)))
    if prob.path is None:
        cost = float(np.sum(10 * (X[:-1, 2] - 2) ** 2 + 1e-6 * U[:, 1] ** 2))
        quality = f"v_end {X[-1, 2]:.6f}"
    else:
        d = path_distance(X[:, 0], X[:, 1])
        cost = float(np.sum(10 * d[:-1] ** 2 + 1e-3 * (U[:, 0] ** 2 + U[:, 1] ** 2)))
        quality = f"max dist {d[20:].max():.3f} m, end dist {np.hypot(X[-1, 0] - 16, X[-1, 1] - 30):.3f} m"
    its = [i for i in iters if i >= 0]
    known = ctrl.ok() is not None
    return {"setup": setup, "median": statistics.median(times), "max": max(times), "X": X, "times": times,
            "iters": (sum(its) if its else None), "cost": cost, "viol": viol, "quality": quality,
            "failed": failed if known else None}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--only", choices=["bike", "path", "cstr", "cstr_robust", "cartpole"])
    ap.add_argument("--rounds", type=int, default=3, help="rounds of each problem (the tools interleaved)")
    ap.add_argument("--tools", help="comma-separated name prefixes, e.g. hilo,rockit")
    args = ap.parse_args()
    warnings.filterwarnings("ignore")
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    iterating = [args.only] if args.only in ("cstr", "cstr_robust", "cartpole") else [] if args.only else \
        ["cstr", "cstr_robust", "cartpole"]
    for name in iterating:  # bench/peers/iterating.py: the NLP must iterate; interleaved rounds
        import iterating as it

        only = [t.strip() for t in args.tools.split(",")] if args.tools else None
        print("\n" + "\n".join(it.report(name, it.run_problem(name, args.rounds, only))), flush=True)
    if iterating and args.only:
        return
    for prob in ([BIKE] if args.only == "bike" else [PATH] if args.only == "path" else [BIKE, PATH]):
        print(f"\n== {prob.name}: N {prob.N}, dt {prob.dt}, {prob.steps} steps ==")
        print(f"{'tool':40s} {'first-run s':>11s} {'setup s':>8s} {'med ms':>8s} {'rounds ms':>13s} {'max ms':>8s} "
              f"{'iters':>6s} {'fails':>5s} {'cost':>12s} {'viol':>8s}  outcome")
        makers = {name: make for name, make in peers(prob).items()
                  if not args.tools or any(name.lower().startswith(t.strip().lower()) for t in args.tools.split(","))}
        os.environ["HILO_CACHE_DIR"] = tempfile.mkdtemp(prefix="hilo-bench-cache-")  # the first round compiles
        results = interleaved(prob, makers, args.rounds)
        for name, r in results.items():
            its = "-" if r["iters"] is None else str(r["iters"])
            fails = "?" if r["failed"] is None else str(r["failed"])
            spread = f"{min(r['rounds']) * 1e3:.3f}-{max(r['rounds']) * 1e3:.3f}"
            print(f"{name:40s} {r['first_setup']:11.2f} {r['setup']:8.2f} {r['median'] * 1e3:8.3f} {spread:>13s} "
                  f"{r['max'] * 1e3:8.3f} {its:>6s} {fails:>5s} {r['cost']:12.6g} {r['viol']:8.1e}  {r['quality']}",
                  flush=True)
        # only hilo configurations that solved every step count; converged ones and real-time iterations
        # (one QP per sample, not converged) are compared separately
        for label, pick in (("converged", lambda k: "RTI" not in k), ("real-time iteration", lambda k: "RTI" in k)):
            hilo = {k: v for k, v in results.items() if k.startswith("hilo") and v["failed"] == 0 and pick(k)}
            others = {k: v for k, v in results.items() if not k.startswith("hilo")}
            if not hilo or not others:
                continue
            best = min(hilo, key=lambda k: hilo[k]["median"])
            print(f"\n{label}: '{best}' is the fastest hilo configuration without a failed step; "
                  "peer median / its median:")
            for k, v in others.items():  # the same closed loop: the same cost within 1e-3 relative
                rel = abs(v["cost"] - hilo[best]["cost"]) / max(abs(hilo[best]["cost"]), 1e-12)
                same = "same closed loop" if rel <= 1e-3 else "NOT the same closed loop"
                print(f"  {k:38s} {v['median'] / hilo[best]['median']:7.1f}x   cost rel. {rel:.1e} ({same})")
                n = common_steps(v["X"], hilo[best]["X"])
                if rel > 1e-3 and n >= 10:  # where the loops part, the speed over the steps they share
                    ratio = statistics.median(statistics.median(t[:n]) for t in v["all_times"]) / \
                        statistics.median(statistics.median(t[:n]) for t in hilo[best]["all_times"])
                    print(f"  {'':38s} {ratio:7.1f}x"
                          f"   over the first {n} steps, where both loops are the same (states within 1e-6)")


if __name__ == "__main__":
    main()
