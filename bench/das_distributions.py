"""The dual active-set solver (single precision, problems/lateral_car_hil.yaml) on the emulated Cortex-M4F over
several state distributions: cold-start instructions per solve (median / max) on random feasible states drawn
uniformly from boxes around the benchmark's box [-0.5, 0.5] x [-0.1, 0.1] x [-1.5, 1.5] (scaled, and stretched
on one coordinate), several seeds each; and, on the host, how often states infeasible by a known margin are
reported infeasible (status 2), single and double precision, cold and warm.

The hilo it measures is the one Python imports (the project's .venv, or PYTHONPATH for another checkout):

    .venv/bin/python bench/das_distributions.py [--states 1000] [--seeds 2026 1 2] [--json out.json]
    .venv/bin/python bench/das_distributions.py --no-board --infeasible   # the detection counts only

Instructions = SysTick ticks x 40 under QEMU -icount shift=0 (mps2-an386), the firmware of `make firmware`
(arm-none-eabi-gcc -O2 -ffp-contract=fast), a board reset (RESET) before each state: a cold start.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))
from embedded import exact_solver  # noqa: E402 - bench/embedded.py, beside this file

BASE = np.array([0.5, 0.1, 1.5])  # half-widths of bench/embedded.py's box
BOXES = {"0.5x": BASE * 0.5, "1x": BASE, "1.25x": BASE * 1.25, "1.5x": BASE * 1.5, "1.75x": BASE * 1.75,
         "2x": BASE * 2.0, "p_y x1.5": BASE * [1.5, 1, 1],
         "p_y x2": BASE * [2, 1, 1], "psi x2": BASE * [1, 2, 1], "omega x2": BASE * [1, 1, 2],
         "p_y x0.25": BASE * [0.25, 1, 1], "psi x0.25": BASE * [1, 0.25, 1], "omega x0.25": BASE * [1, 1, 0.25]}
MARGINS = (1e-4, 1e-3, 1e-2, 1e-1)


def load_qp():
    from hilo_cli.control.condensing import condense_controller
    from hilo_cli.loop.problem import load_problem

    return condense_controller(load_problem(ROOT / "problems" / "lateral_car_hil.yaml"))


def feasible_states(qp, exact, half, seed, n):
    """n states uniform in the box [-half, half] that the exact QP solves (as float32, what the board gets)."""
    rng = np.random.default_rng(seed)
    out, opt, drawn = [], [], 0
    while len(out) < n:
        x0 = rng.uniform(-half, half).astype(np.float32).astype(float)
        drawn += 1
        U, ok = exact(x0)
        if ok:
            out.append(x0)
            opt.append(U)
    return np.array(out), opt, drawn


def relaxation(qp):
    """eps*(x): the least uniform relaxation of every constraint (input box and state rows) that makes the QP at
    x feasible, an LP; negative when the QP is feasible with that much to spare. Convex and piecewise linear
    along any ray, so the state where it equals a given margin is found by bisection."""
    from scipy.optimize import linprog

    nv = qp.H.shape[0]
    C = np.vstack([np.eye(nv), qp.E])
    m = C.shape[0]
    A = np.block([[C, -np.ones((m, 1))], [-C, -np.ones((m, 1))]])
    cost = np.zeros(nv + 1)
    cost[-1] = 1.0

    def eps(x):
        lb, ub = qp.bounds(x)
        b = np.concatenate([qp.u_ub, ub, -qp.u_lb, -lb])
        r = linprog(cost, A_ub=A, b_ub=b, bounds=[(None, None)] * (nv + 1), method="highs")
        assert r.status == 0, r.message
        return float(r.x[-1])

    return eps


def state_at_margin(eps, d, margin, steps=40):
    """x = t d with eps*(x) = margin (eps*(0) < margin assumed; d must reach infeasibility: a ray along which
    eps* stays below the margin, p_y alone, say, raises ValueError)."""
    lo, hi = 0.0, 1.0
    while eps(hi * d) < margin:
        lo, hi = hi, 2.0 * hi
        if hi > 1e6:
            raise ValueError(f"eps* stays below {margin:g} along {d}")
    for _ in range(steps):
        t = 0.5 * (lo + hi)
        lo, hi = (t, hi) if eps(t * d) < margin else (lo, t)
    return hi * d, lo * d  # just outside (eps* >= margin), just inside


def build_firmware(folder: Path):
    from hilo_cli.embedded.c_project import render_project
    from hilo_cli.embedded.codegen import Settings, write
    from hilo_cli.hil.boards import make

    write(render_project(load_qp(), "bench", "spec 'lateral_car_hil'", Settings(precision="single")), folder)
    make(folder, "firmware")
    out = make(folder, "size")
    line = next(ln for ln in out.splitlines() if ln.strip().endswith("bench.m4f.o") and ln.split()[0].isdigit())
    text, data, bss = (int(v) for v in line.split()[:3])
    return {"text": text, "data": data, "bss": bss}


def board_runs(folder: Path, state_sets):
    """Cold-start instructions and status per state on the emulated board, one QEMU for all sets."""
    from hilo_cli.hil.boards import INSTRUCTIONS_PER_TICK, QemuBoard, open_port
    from hilo_cli.hil.link import Link

    out = []
    with QemuBoard(folder / "firmware" / "bench.elf") as board:
        port = open_port(board.url)
        link = Link(port, timeout=5.0)
        link.hello(reset=True)
        k = 0
        for states in state_sets:
            ins, st = [], []
            for x in states:
                link.hello(reset=True)
                k += 1
                a = link.solve(k, x)
                ins.append(a.ticks * INSTRUCTIONS_PER_TICK)
                st.append(a.status)
            out.append((np.array(ins), np.array(st)))
        port.close()
    return out


def host_accuracy(qp, precision, states, optima):
    from hilo_cli.embedded.binding import load_generated
    from hilo_cli.embedded.codegen import Settings

    s = load_generated(qp, "acc_" + precision, Settings(precision=precision))
    worst_v = worst_gap = 0.0
    bad = 0
    for x0, Us in zip(states, optima):
        s.init()
        U, status, _ = s.solve(x0)
        bad += status != 0
        lb, ub = qp.bounds(x0)
        EU = qp.E @ U
        worst_v = max(worst_v, np.max(EU - ub), np.max(lb - EU), np.max(U - qp.u_ub), np.max(qp.u_lb - U))
        Js = qp.cost(Us, x0)
        worst_gap = max(worst_gap, abs(qp.cost(U, x0) - Js) / abs(Js))
    return {"not_solved": int(bad), "violation": float(worst_v), "gap": float(worst_gap)}


def detection(qp, n_dirs, seed=7):
    """Per precision and margin: status counts of states infeasible by that margin (cold, and warm after a
    feasible solve just inside the same ray), and of the states just inside (eps* <= 0, cold)."""
    from hilo_cli.embedded.binding import load_generated
    from hilo_cli.embedded.codegen import Settings

    eps = relaxation(qp)
    rng = np.random.default_rng(seed)
    dirs = [rng.normal(size=3) * BASE for _ in range(n_dirs)]
    cases = {m: [state_at_margin(eps, d, m) for d in dirs] for m in MARGINS}
    inside = [state_at_margin(eps, d, 0.0)[1] for d in dirs]
    res = {}
    for precision in ("single", "double"):
        s = load_generated(qp, "det_" + precision, Settings(precision=precision))
        r = res[precision] = {}
        for m in MARGINS:
            cold, warm = {}, {}
            for (out, inn), x_in in zip(cases[m], inside):
                s.init()
                st = s.solve(out)[1]
                cold[st] = cold.get(st, 0) + 1
                s.init()
                s.solve(x_in * 0.9)  # feasible: the warm start it leaves
                st = s.solve(out)[1]
                warm[st] = warm.get(st, 0) + 1
            r[f"{m:g}"] = {"cold": cold, "warm": warm}
        ins = {}
        for x_in in inside:
            s.init()
            st = s.solve(x_in)[1]
            ins[st] = ins.get(st, 0) + 1
        r["inside"] = ins
    return res


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--states", type=int, default=1000)
    ap.add_argument("--seeds", type=int, nargs="+", default=[2026, 1, 2])
    ap.add_argument("--boxes", nargs="+", default=list(BOXES))
    ap.add_argument("--no-board", action="store_true")
    ap.add_argument("--no-accuracy", action="store_true")
    ap.add_argument("--infeasible", action="store_true", help="the detection counts (host)")
    ap.add_argument("--dirs", type=int, default=50)
    ap.add_argument("--json", type=Path)
    ap.add_argument("--cache", type=Path, help="an .npz of the states (made on the first run, read after)")
    args = ap.parse_args()
    import hilo_cli

    print(f"hilo from {Path(hilo_cli.__file__).parent}", file=sys.stderr)
    qp = load_qp()
    result = {"hilo": str(Path(hilo_cli.__file__).parent)}
    if not args.no_board:
        exact = exact_solver(qp)
        folder = Path(tempfile.mkdtemp(prefix="das-dist-"))
        result["size"] = build_firmware(folder)
        keys, sets, opts, drawn = [], [], [], []
        stored = dict(np.load(args.cache)) if args.cache is not None and args.cache.exists() else {}
        for box in args.boxes:
            for seed in args.seeds:
                name = f"{box}|{seed}|{args.states}"
                if name + "|x" in stored:
                    st, op, n = stored[name + "|x"], list(stored[name + "|u"]), int(stored[name + "|n"])
                else:
                    st, op, n = feasible_states(qp, exact, BOXES[box], seed, args.states)
                    stored.update({name + "|x": st, name + "|u": np.array(op), name + "|n": np.array(n)})
                keys.append((box, seed))
                sets.append(st)
                opts.append(op)
                drawn.append(n)
        if args.cache is not None:
            np.savez(args.cache, **stored)
        t0 = time.time()
        runs = board_runs(folder, sets)
        print(f"board: {time.time() - t0:.0f} s", file=sys.stderr)
        rows = []
        for (box, seed), st, op, n, (ins, status) in zip(keys, sets, opts, drawn, runs):
            row = {"box": box, "half": BOXES[box].tolist(), "seed": seed, "feasible": len(st), "drawn": n,
                   "median": float(np.median(ins)), "p90": float(np.percentile(ins, 90)), "max": float(ins.max()),
                   "not_solved_on_board": int(np.sum(status != 0))}
            if not args.no_accuracy:
                row["single"] = host_accuracy(qp, "single", st, op)
            rows.append(row)
            print(f"{box:12s} {seed:5d} {len(st):5d}/{n:<5d} median {row['median']:8.0f} p90 {row['p90']:8.0f} "
                  f"max {row['max']:8.0f} not solved {row['not_solved_on_board']}"
                  + (f" | host single: viol {row['single']['violation']:.2e} gap {row['single']['gap']:.2e}"
                     if "single" in row else ""), flush=True)
        result["rows"] = rows
        worst = max(rows, key=lambda r: r["median"])
        print(f"worst median {worst['median']:.0f} ({worst['box']}, seed {worst['seed']}); solver text {result['size']}")
    if args.infeasible:
        result["detection"] = detection(qp, args.dirs)
        for precision, r in result["detection"].items():
            for m, v in r.items():
                print(f"{precision:6s} margin {m:>6s}: {v}")
    if args.json:
        args.json.write_text(json.dumps(result, indent=1, default=str))


if __name__ == "__main__":
    main()
