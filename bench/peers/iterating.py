"""NMPC problems whose NLP must iterate (bench/nmpc_peers.py --only cstr|cstr_robust|cartpole): hilo's modes
against do-mpc on its own CSTR example (nominal and multi-stage robust), against rockit (IPOPT, FATROP) on the
nominal CSTR (bench/peers/cstr_rockit.py; rockit has no scenario tree, and FATROP's stage structure is a chain,
not a tree) and against do-mpc and rockit on a cart-pole swing-up, interleaved and repeated.

Every contender runs the same closed loop on one plant per problem (do-mpc's CVODES simulator for the CSTR,
the cart-pole module's CVODES plant), timed as the whole call that turns x into u (Python included). A round
runs each contender's whole closed loop once, in turn; the rounds repeat and the reported step time is the
median over rounds of each round's median step. The first round of each hilo mode runs with an empty compile
cache: its setup time is the first-run column (generation and compilation included where the mode compiles);
later rounds set up from the cache. Costs are each loop's closed-loop cost as hilo's summary counts it; a
contender whose cost differs from the reference's (do-mpc on the CSTR, rockit-fatrop on the cart-pole) by more
than 1e-3 relative is marked, and its speed ratio is not counted as the same closed loop.
"""

from __future__ import annotations

import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
ROOT = Path(__file__).resolve().parents[2]

import cartpole  # noqa: E402
import cstr_dompc  # noqa: E402
import cstr_rockit  # noqa: E402


class HiloStep:
    """hilo's controller of a shipped spec, with overrides: step(x) -> u."""

    def __init__(self, spec: str, overrides=()):
        sys.path.insert(0, str(ROOT))
        from hilo_cli.control.base import build_controller
        from hilo_cli.loop.problem import load_problem

        self.c = build_controller(load_problem(ROOT / spec, list(overrides)))
        self.ok = True
        self.mode = getattr(self.c, "mode", None) or getattr(getattr(self.c, "plan", None), "label", None)

    def step(self, x):
        u, info = self.c.solve(np.asarray(x, dtype=float))
        self.ok = bool(info.success)
        return np.asarray(u, dtype=float).ravel()


class DoMpcCstr:
    """do-mpc's CSTR example controller (bench/peers/cstr_dompc.py)."""

    def __init__(self, robust: bool):
        model = cstr_dompc.build_model()
        self.mpc = cstr_dompc.build_mpc(model, robust)
        self.mpc.x0 = cstr_dompc.X0.reshape(-1, 1)
        self.mpc.set_initial_guess()
        self.ok = True

    def step(self, x):
        u = self.mpc.make_step(np.asarray(x).reshape(-1, 1))
        self.ok = bool(self.mpc.solver_stats.get("success", False))
        return np.array(u).ravel()


def cstr_loop(tool) -> dict:
    sim = cstr_dompc.build_simulator(cstr_dompc.build_model())
    x = cstr_dompc.X0.reshape(-1, 1)
    sim.x0 = x
    sim.set_initial_guess()
    X, U, ms, fails = [cstr_dompc.X0.copy()], [], [], 0
    for _ in range(cstr_dompc.STEPS):
        t0 = time.perf_counter()
        u = tool.step(np.array(x).ravel())
        ms.append(1e3 * (time.perf_counter() - t0))
        fails += not tool.ok
        x = sim.make_step(u.reshape(-1, 1))
        X.append(np.array(x).ravel())
        U.append(u)
    X, U = np.array(X), np.array(U)
    return {"X": X, "U": U, "step_ms": np.array(ms), "fails": fails,
            "cost": cstr_dompc.closed_loop_costs(X, U)["cost"], "quality": f"T_R max {X[:, 2].max():.3f}"}


def cartpole_loop(tool) -> dict:
    r = cartpole.closed_loop(tool)
    return {"X": r["X"], "U": r["U"], "step_ms": r["step_ms"], "cost": r["cost"],
            "fails": int(np.sum([o is False for o in r["success"]])),
            "quality": f"upright from step {r['upright_step']}"}


HILO_MODES = {  # name -> overrides (the spec's own settings otherwise: solver auto, the default)
    "hilo auto (default)": [],
    # 50-step runs stay uncompiled by default (solver_auto.COMPILE_STEPS); compiled, a collocation NLP runs the
    # SQP with its collocation values eliminated (control/eliminated_sqp.py)
    "hilo auto compiled": ["controller.solver.compile=true"],
    "hilo ipopt": ["controller.solver.name=ipopt"],
    "hilo sqp exact Hessian": ["controller.solver.name=sqpmethod",
                               "controller.solver.options={convexify_strategy: none}"],
    "hilo fatrop": ["controller.solver.name=fatrop"],
}

PROBLEMS = {
    "cstr": dict(spec="problems/cstr_nominal.yaml", loop=cstr_loop, reference="do-mpc",
                 peers={"do-mpc": lambda: DoMpcCstr(False), "rockit ipopt": lambda: cstr_rockit.RockitCstr("ipopt"),
                        "rockit fatrop": lambda: cstr_rockit.RockitCstr("fatrop")}, skip=("hilo fatrop",)),
    "cstr_robust": dict(spec="problems/cstr_robust.yaml", loop=cstr_loop, reference="do-mpc",
                        peers={"do-mpc": lambda: DoMpcCstr(True)}, skip=("hilo fatrop",)),
    "cartpole": dict(spec="problems/cartpole_swingup.yaml", loop=cartpole_loop, reference="rockit fatrop",
                     peers={"do-mpc": cartpole.DoMpc, "rockit ipopt": lambda: cartpole.Rockit("ipopt"),
                            "rockit fatrop": lambda: cartpole.Rockit("fatrop")}, skip=()),
}


def contenders(prob: dict) -> dict:
    out = {name: (lambda o=o: HiloStep(prob["spec"], o)) for name, o in HILO_MODES.items()
           if name not in prob["skip"]}
    out.update(prob["peers"])
    return out


def run_problem(name: str, rounds: int = 3, only=None) -> dict:
    prob = PROBLEMS[name]
    makers = {k: v for k, v in contenders(prob).items() if not only or any(k.startswith(o) for o in only)}
    medians = {k: [] for k in makers}
    first_setup, setups, last = {}, {k: [] for k in makers}, {}
    cache = tempfile.mkdtemp(prefix="hilo-bench-cache-")
    os.environ["HILO_CACHE_DIR"] = cache  # the first round compiles from nothing
    for r in range(rounds):
        for k, make in makers.items():
            t0 = time.perf_counter()
            try:
                tool = make()
            except Exception as e:  # a contender that cannot build the problem is reported, not fatal
                print(f"  {k}: failed to build: {str(e).splitlines()[0][:100]}")
                medians.pop(k, None)
                continue
            setup = time.perf_counter() - t0
            first_setup.setdefault(k, setup)
            setups[k].append(setup)
            res = prob["loop"](tool)
            res["mode"] = getattr(tool, "mode", None)
            medians[k].append(float(np.median(res["step_ms"])))
            last[k] = res
    return {"medians": {k: statistics.median(v) for k, v in medians.items() if v}, "first_setup": first_setup,
            "setup": {k: statistics.median(v) for k, v in setups.items() if v}, "last": last,
            "reference": prob["reference"]}


def report(name: str, out: dict) -> list[str]:
    ref = out["last"].get(out["reference"])
    lines = [f"== {name}: {PROBLEMS[name]['spec']} ==",
             f"{'tool':30s} {'first-run s':>11s} {'setup s':>8s} {'med ms':>9s} {'max ms':>9s} {'fails':>5s} "
             f"{'cost':>13s} {'rel. to ref':>11s}  outcome"]
    same = {}
    for k, med in out["medians"].items():
        r = out["last"][k]
        rel = abs(r["cost"] - ref["cost"]) / abs(ref["cost"]) if ref is not None else float("nan")
        same[k] = rel <= 1e-3
        mode = f" [{r['mode']}]" if r.get("mode") else ""
        lines.append(f"{k:30s} {out['first_setup'][k]:11.2f} {out['setup'][k]:8.2f} {med:9.3f} "
                     f"{np.max(r['step_ms']):9.3f} {r['fails']:5d} {r['cost']:13.8g} {rel:11.1e}"
                     f"{'' if same[k] else ' (!)'}  {r['quality']}{mode}")
    hilo = {k: v for k, v in out["medians"].items() if k.startswith("hilo") and same[k]
            and out["last"][k]["fails"] == 0}
    peers = {k: v for k, v in out["medians"].items() if not k.startswith("hilo")}
    picks = (["hilo auto (default)"] if "hilo auto (default)" in hilo else []) + ([min(hilo, key=hilo.get)] if hilo
                                                                                 else [])
    for h in dict.fromkeys(picks):
        lines.append(f"  '{h}' (same closed loop, no failed step): peer median / its median")
        for p, v in peers.items():
            lines.append(f"    {p:28s} {v / hilo[h]:7.1f}x{'' if same[p] else '  (another closed loop)'}")
    return lines
