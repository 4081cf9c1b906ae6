"""How the generated dual active-set solver grows with the problem: the chain of masses (bench/chain_spec.py) for
n_x = 4, 8, 12, 16 (2, 4, 6, 8 masses) and N = 10, 20, 40, single precision, the spec's codegen defaults.
For each: hilo codegen's flash and RAM estimate (embedded/footprint.py) against arm-none-eabi-size of the solver
(-O2, Cortex-M4F: flash text + data, static RAM data + bss; the estimate's RAM adds the stack), whether it fits
the default target (256 kB flash, 64 kB RAM), and the instructions per solve on the emulated board (QEMU
mps2-an386, SysTick under -icount shift=0, 4 MB flash / 256 kB RAM) along the host's closed loop from x0: the
first solve (cold) and the warm-started ones (median, max).

    .venv/bin/python bench/embedded_scaling.py [--steps 20] [--out bench/results/embedded_scaling.txt]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))
sys.path.insert(0, str(ROOT / "tests"))

from chain_spec import chain_spec  # noqa: E402

ARM = ["-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard", "-O2", "-ffp-contract=fast"]
AN386_RAM = 256 * 1024  # the emulated board's RAM (templates/firmware/mps2_an386.ld)


def measured_size(folder: Path, name: str) -> tuple[int, int]:
    obj = folder / f"{name}.m4f.o"
    subprocess.run(["arm-none-eabi-gcc", "-std=c99", *ARM, "-c", str(folder / f"{name}.c"), "-o", str(obj)],
                   check=True, capture_output=True)
    out = subprocess.run(["arm-none-eabi-size", str(obj)], capture_output=True, text=True, check=True).stdout
    text, data, bss = (int(v) for v in out.splitlines()[1].split()[:3])
    return text + data, data + bss


def instructions(elf: Path, states: list[np.ndarray]) -> np.ndarray:
    from hilo_cli.hil.boards import INSTRUCTIONS_PER_TICK, QemuBoard, open_port
    from hilo_cli.hil.link import Link

    out = []
    with QemuBoard(elf) as board:
        port = open_port(board.url)
        link = Link(port, timeout=20.0)
        link.hello(reset=True)
        for k, x in enumerate(states):
            out.append(link.solve(k + 1, x).ticks * INSTRUCTIONS_PER_TICK)
        port.close()
    return np.array(out)


def one(masses: int, horizon: int, steps: int, work: Path) -> dict:
    from hilo_cli.control.generated import GeneratedMPC
    from hilo_cli.embedded.codegen import write
    from hilo_cli.embedded.footprint import footprint, sizes_context
    from hilo_cli.hil.boards import build_firmware
    from hilo_cli.loop.closed_loop import run_closed_loop

    from helpers import problem_from_text

    text = chain_spec(masses, horizon, solver="generated", steps=steps).replace("simulation:", "codegen:\n  target: "
                                                                                "null\nsimulation:")
    problem = problem_from_text(text)
    kind, host = GeneratedMPC, GeneratedMPC(problem)
    fp = footprint(sizes_context(host.qp, host.settings))
    folder = work / f"m{masses}_n{horizon}"
    name, files, _ = kind.project(problem)
    write(files, folder)
    flash, ram = measured_size(folder, name)
    row = {"nx": 2 * masses, "nu": problem.model.nu, "N": horizon, "nv": horizon * problem.model.nu,
           "rows": int(host.qp.E.shape[0]), "est_flash": fp.flash_bytes, "est_ram": fp.ram_bytes,
           "flash": flash, "ram": ram, "fits": fp.flash_bytes <= 256 * 1024 and fp.ram_bytes <= 64 * 1024}
    if fp.ram_bytes > AN386_RAM:
        row["ins"] = None
        return row
    res = run_closed_loop(problem)  # the host build of the same float code: the board's states
    xr = kind.board_set_point(problem)[0]
    states = [(x - xr).astype(np.float32).astype(float) for x in res.X[:-1]]
    ins = instructions(build_firmware(folder, name), states)
    row["ins"] = (ins[0], float(np.median(ins[1:])), float(np.max(ins[1:])))
    return row


def report(rows: list[dict], steps: int) -> str:
    import platform

    lines = ["# The generated dual active-set solver (single precision) on the chain of masses: size and",
             f"# instructions per solve. bench/embedded_scaling.py, {time.strftime('%Y-%m-%d')}, {platform.machine()}.",
             "# flash/RAM est: hilo codegen's estimate (footprint.json; RAM with the stack); measured:",
             "# arm-none-eabi-size of the solver object at -O2 (flash text+data, RAM data+bss, no stack).",
             f"# instructions on QEMU mps2-an386 over the host's closed loop from x0 ({steps} solves): the first",
             "# (cold) and the warm-started rest; '-' where the solver's RAM exceeds the emulated board's 256 kB.",
             "",
             f"{'nx':>3} {'nu':>3} {'N':>3} {'N nu':>5} {'rows':>5} {'flash est kB':>12} {'flash kB':>9} "
             f"{'RAM est kB':>10} {'RAM kB':>7} {'M4 256/64':>9} {'cold ins':>10} {'warm median':>12} "
             f"{'warm max':>10}"]
    for r in rows:
        ins = ("-", "-", "-") if r["ins"] is None else tuple(f"{v:,.0f}" for v in r["ins"])
        lines.append(f"{r['nx']:>3} {r['nu']:>3} {r['N']:>3} {r['nv']:>5} {r['rows']:>5} "
                     f"{r['est_flash'] / 1024:>12.1f} {r['flash'] / 1024:>9.1f} {r['est_ram'] / 1024:>10.1f} "
                     f"{r['ram'] / 1024:>7.1f} {'yes' if r['fits'] else 'no':>9} {ins[0]:>10} {ins[1]:>12} "
                     f"{ins[2]:>10}")
    return "\n".join(lines) + "\n"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--masses", default="2,4,6,8")
    ap.add_argument("--horizons", default="10,20,40")
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "embedded_scaling.txt")
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="hilo-embedded-scaling-"))
    rows = []
    for m in (int(v) for v in args.masses.split(",")):
        for n in (int(v) for v in args.horizons.split(",")):
            t0 = time.time()
            rows.append(one(m, n, args.steps, work))
            print(f"nx {2 * m} N {n}: {time.time() - t0:.0f} s", file=sys.stderr, flush=True)
    text = report(rows, args.steps)
    args.out.write_text(text)
    print(text)


if __name__ == "__main__":
    main()
