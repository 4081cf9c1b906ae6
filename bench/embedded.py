"""Embedded benchmark on problems/lateral_car_hil.yaml, side by side in one run: hilo's generated solvers
(dual active set and fgm, float and double), muAO-MPC (augmented Lagrangian + fast gradient, 2 x 10
iterations, float) and OSQP's generated code (eps 1e-3, float), each on the same random feasible states
(cold start) and on the closed loop from x0 (warm start): microseconds per solve on this host, instructions
per solve on the emulated Cortex-M4F (QEMU mps2-an386, SysTick under -icount shift=0), flash and RAM of the
solver (arm-none-eabi-size), worst constraint violation and cost gap to the exact QP (qpOASES).

    python3 -m venv bench/.venv && bench/.venv/bin/pip install -e . -r bench/requirements.txt
    bench/.venv/bin/python bench/embedded.py [--states 1000] [--out bench/results/embedded.txt]
"""

from __future__ import annotations

import argparse
import ctypes
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))

ARM = ["-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard"]
ARM_OPT = ["-O2", "-ffp-contract=fast", "-ffunction-sections", "-fdata-sections"]
TIMED = """#define _POSIX_C_SOURCE 199309L
#include <time.h>
#include "bench.h"
long long bench_timed_solve(const bench_real *x, bench_real *u, int *status)
{
    struct timespec a, b;
    clock_gettime(CLOCK_MONOTONIC, &a);
    *status = bench_solve(x, u);
    clock_gettime(CLOCK_MONOTONIC, &b);
    return (long long)(b.tv_sec - a.tv_sec) * 1000000000LL + (b.tv_nsec - a.tv_nsec);
}
"""


def variants():
    from hilo_cli.embedded.codegen import Settings

    return [("hilo dual active set, float", "hilo", Settings(precision="single")),
            ("hilo dual active set, double", "hilo", Settings(precision="double")),
            ("hilo fgm 2x10, float", "hilo", Settings(method="fgm", precision="single")),
            ("hilo fgm 2x10, double", "hilo", Settings(method="fgm", precision="double")),
            ("muAO-MPC 2x10, float", "muaompc", Settings(method="fgm", precision="single")),
            ("OSQP codegen eps 1e-3, float", "osqp", Settings(method="fgm", precision="single"))]


class Variant:
    def __init__(self, label, kind, settings, qp, mpc, folder: Path):
        from hilo_cli.embedded.c_project import render_project
        from hilo_cli.embedded.codegen import write

        self.label, self.kind, self.precision = label, kind, settings.precision
        folder.mkdir(parents=True, exist_ok=True)
        files = render_project(qp, "bench", "problems/lateral_car_hil.yaml", settings)
        write(files, folder)
        self.includes = [folder]
        if kind == "hilo":
            self.sources = [folder / "bench.c"]
        elif kind == "muaompc":
            from peers.embedded import muaompc_sources

            self.sources, inc = muaompc_sources(mpc, qp, folder / "peer", "bench")
            self.includes += inc
        else:
            from peers.embedded import osqp_sources

            self.sources, inc = osqp_sources(qp, folder / "peer", "bench")
            self.includes += inc
        (folder / "timed.c").write_text(TIMED)
        inc = [f"-I{p}" for p in self.includes]
        lib = folder / "libbench.so"
        subprocess.run(["gcc", "-O2", "-fPIC", "-shared", *inc, str(folder / "timed.c"), *map(str, self.sources), "-o",
                        str(lib), "-lm"], check=True, capture_output=True)
        self.so = ctypes.CDLL(str(lib))
        self.real = ctypes.c_double if self.precision == "double" else ctypes.c_float
        self.so.bench_timed_solve.restype = ctypes.c_longlong
        self.nv, self.nx = qp.H.shape[0], qp.F.shape[1]
        # firmware: hilo's startup, main and link protocol around the solver; flash/RAM of the solver alone
        self.elf = folder / "bench.elf"
        subprocess.run(["arm-none-eabi-gcc", "-std=gnu99", *ARM_OPT, *ARM, *inc, str(folder / "firmware" / "startup.c"),
                        str(folder / "firmware" / "main.c"), str(folder / "bench_link.c"), *map(str, self.sources),
                        "-nostartfiles", "--specs=nano.specs", "-T", str(folder / "firmware" / "mps2_an386.ld"),
                        "-Wl,--gc-sections", "-o", str(self.elf), "-lm"], check=True, capture_output=True)
        self.flash = self.ram = 0
        for src in self.sources:
            obj = folder / (src.stem + ".m4f.o")
            subprocess.run(["arm-none-eabi-gcc", "-std=gnu99", *ARM_OPT, *ARM, *inc, "-c", str(src), "-o", str(obj)],
                           check=True, capture_output=True)
            text, data, bss = (int(v) for v in subprocess.run(["arm-none-eabi-size", str(obj)], capture_output=True,
                                                               text=True).stdout.splitlines()[1].split()[:3])
            self.flash += text + data
            self.ram += data + bss

    def init(self):
        self.so.bench_init()

    def solve(self, x):
        xs, us, st = (self.real * self.nx)(*x), (self.real * self.nv)(), ctypes.c_int()
        ns = self.so.bench_timed_solve(xs, us, ctypes.byref(st))
        return np.array(us[:]), st.value, ns * 1e-3


def exact_solver(qp):
    import casadi as ca

    s = ca.conic("exact", "qpoases", {"h": ca.DM(qp.H).sparsity(), "a": ca.DM(qp.E).sparsity()},
                 {"printLevel": "none", "error_on_fail": False})

    def solve(x0):
        lb, ub = qp.bounds(x0)
        sol = s(h=qp.H, g=qp.gradient(x0), a=qp.E, lbx=qp.u_lb, ubx=qp.u_ub, lba=lb, uba=ub)
        return np.array(sol["x"]).ravel(), bool(s.stats()["success"])

    return solve


def violation(qp, U, x0):
    lb, ub = qp.bounds(x0)
    EU = qp.E @ U
    return max(0.0, np.max(EU - ub), np.max(lb - EU), np.max(U - qp.u_ub), np.max(qp.u_lb - U))


def board_instructions(v: Variant, states, cold: bool):
    from hilo_cli.hil.boards import INSTRUCTIONS_PER_TICK, QemuBoard, open_port
    from hilo_cli.hil.link import Link

    out = []
    with QemuBoard(v.elf) as board:
        port = open_port(board.url)
        link = Link(port, timeout=5.0)
        link.hello(reset=True)
        for k, x in enumerate(states):
            if cold:
                link.hello(reset=True)
            out.append(link.solve(k + 1, x).ticks * INSTRUCTIONS_PER_TICK)
        port.close()
    return np.array(out)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--states", type=int, default=1000)
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "embedded.txt")
    args = ap.parse_args()
    from hilo_cli.control.condensing import condense_controller
    from hilo_cli.control.lmpc import linear_mpc_data
    from hilo_cli.loop.problem import load_problem

    problem = load_problem(ROOT / "problems" / "lateral_car_hil.yaml")
    qp = condense_controller(problem)
    mpc = linear_mpc_data(problem)
    exact = exact_solver(qp)
    rng = np.random.default_rng(2026)
    states, optima = [], []
    while len(states) < args.states:
        x0 = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.1, 0.1), rng.uniform(-1.5, 1.5)])
        Us, ok = exact(x0)
        if ok:
            states.append(x0.astype(np.float32).astype(float))  # what a float board receives
            optima.append(Us)
    work = Path(tempfile.mkdtemp(prefix="hilo-bench-embedded-"))
    rows = []
    for label, kind, settings in variants():
        t0 = time.time()
        v = Variant(label, kind, settings, qp, mpc, work / label.split(",")[0].replace(" ", "_") / settings.precision)
        us_r, viol_r, gap_r = [], [], []
        for x0, Us in zip(states, optima):
            v.init()
            U, _, us = v.solve(x0)
            us_r.append(us)
            viol_r.append(violation(qp, U, x0))
            Js = qp.cost(Us, x0)
            gap_r.append(abs(qp.cost(U, x0) - Js) / abs(Js))
        # closed loop from x0 on the sampled model (warm starts), as hilo run does with the generated solver
        v.init()
        x = problem.model.x0.copy()
        us_l, viol_l, loop_states, cost = [], [], [], 0.0
        for _ in range(problem.spec.simulation.steps):
            xs = x.astype(np.float32).astype(float) if v.precision == "single" else x
            U, _, us = v.solve(xs)
            loop_states.append(xs)
            us_l.append(us)
            viol_l.append(violation(qp, U, xs))
            u = np.clip(U[:1], -0.1, 0.1)
            cost += float(x @ mpc.Q @ x + u @ mpc.R @ u)
            x = mpc.A @ x + mpc.B @ u
        ins_r = board_instructions(v, states, cold=True)
        ins_l = board_instructions(v, loop_states, cold=False)
        rows.append({"label": label, "us_r": np.array(us_r), "us_l": np.array(us_l), "ins_r": ins_r, "ins_l": ins_l,
                     "flash": v.flash, "ram": v.ram, "viol_r": max(viol_r), "viol_l": max(viol_l),
                     "gap_r": max(gap_r), "gap_med": float(np.median(gap_r)), "cost": cost})
        print(f"{label}: done in {time.time() - t0:.0f} s", file=sys.stderr)
    report(rows, args, qp)


def report(rows, args, qp):
    import platform

    ref = next(r for r in rows if r["label"].startswith("muAO"))
    lines = [f"# bench/embedded.py on problems/lateral_car_hil.yaml (N 20, {qp.H.shape[0]} variables, "
             f"{qp.E.shape[0]} state rows), {args.states} random feasible states (cold) and the 200-step closed loop "
             f"from x0 (warm). Host: {platform.processor() or platform.machine()}, gcc -O2; board: QEMU mps2-an386 "
             f"(Cortex-M4F), arm-none-eabi-gcc -O2 -ffp-contract=fast.",
             "# instructions = SysTick ticks x 40 under -icount shift=0; flash = text+data, RAM = data+bss of the "
             "solver's objects; violation = worst predicted constraint violation; gap = |J - J*| / J*.",
             "", f"{'solver':32s} {'host us random':>16s} {'host us loop':>14s} {'M4F instr random':>20s} "
             f"{'M4F instr loop':>18s} {'x muAO':>7s} {'flash':>6s} {'RAM':>6s} {'viol random':>11s} "
             f"{'viol loop':>10s} {'gap max':>9s} {'gap med':>9s} {'loop cost':>9s}",
             f"{'':32s} {'median/max':>16s} {'median/max':>14s} {'median/max':>20s} {'median/max':>18s}"]
    for r in rows:
        lines.append(
            f"{r['label']:32s} {np.median(r['us_r']):7.1f}/{r['us_r'].max():<8.1f} {np.median(r['us_l']):6.1f}/"
            f"{r['us_l'].max():<7.1f} {np.median(r['ins_r']):9.0f}/{r['ins_r'].max():<10.0f} "
            f"{np.median(r['ins_l']):8.0f}/{r['ins_l'].max():<9.0f} "
            f"{np.median(ref['ins_r']) / np.median(r['ins_r']):7.2f} {r['flash']:6d} {r['ram']:6d} "
            f"{r['viol_r']:11.2e} {r['viol_l']:10.2e} {r['gap_r']:9.2e} {r['gap_med']:9.2e} {r['cost']:9.4f}")
    text = "\n".join(lines) + "\n"
    print(text)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)


if __name__ == "__main__":
    main()
