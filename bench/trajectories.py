"""Runs every shipped problem (and the generated-solver variants of the linear-MPC ones) into a folder, or
compares two such folders: which closed loops are bit-equal, and by how much the others differ. For
refactors that must not change results ("bit-equal before and after") and for bug fixes that change them
on purpose.

    .venv/bin/python bench/trajectories.py run OUT_DIR        # hilo run of every problem, no plots
    .venv/bin/python bench/trajectories.py compare OLD NEW    # one line per problem

To get the OLD folder, run the same command on a checkout of the older commit (git worktree add).
"""

from __future__ import annotations

import argparse
import csv
import math
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
VARIANTS = {"lateral_car_hil_generated": ("lateral_car_hil", ["controller.solver.name=generated"]),
            "lmpc_double_integrator_generated": ("lmpc_double_integrator", ["controller.solver.name=generated"])}


def runs() -> dict[str, tuple[Path, list[str]]]:
    out = {p.stem: (p, []) for p in sorted((ROOT / "problems").glob("*.yaml"))}
    out.update({name: (ROOT / "problems" / f"{base}.yaml", sets) for name, (base, sets) in VARIANTS.items()})
    return out


def run(out: Path) -> None:
    for name, (spec, sets) in runs().items():
        cmd = [sys.executable, "-m", "hilo_cli", "run", str(spec), "--out", str(out / name), "--no-plots", "--quiet"]
        for s in sets:
            cmd += ["--set", s]
        rc = subprocess.run(cmd, cwd=ROOT).returncode
        print(f"{name}: exit {rc}")


def _rows(path: Path) -> tuple[list[str], list[list[float]]]:
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], [[float(v) if v else math.nan for v in r] for r in rows[1:]]


def compare(old: Path, new: Path) -> None:
    for name in runs():
        a, b = old / name / "trajectory.csv", new / name / "trajectory.csv"
        if not a.exists() or not b.exists():
            print(f"{name:36s} missing in {'old' if not a.exists() else 'new'}")
            continue
        if a.read_bytes() == b.read_bytes():
            print(f"{name:36s} bit-equal")
            continue
        (ha, ra), (hb, rb) = _rows(a), _rows(b)
        if ha != hb or len(ra) != len(rb):
            print(f"{name:36s} different columns or rows: {len(ra)} x {len(ha)} against {len(rb)} x {len(hb)}")
            continue
        worst, where = 0.0, ""
        for ia, ib in zip(ra, rb):
            for col, va, vb in zip(ha, ia, ib):
                d = 0.0 if (math.isnan(va) and math.isnan(vb)) else abs(va - vb)
                if d > worst:
                    worst, where = d, col
        print(f"{name:36s} max |difference| {worst:.3g} (column {where})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="what", required=True)
    sub.add_parser("run").add_argument("out", type=Path)
    c = sub.add_parser("compare")
    c.add_argument("old", type=Path)
    c.add_argument("new", type=Path)
    args = ap.parse_args()
    run(args.out) if args.what == "run" else compare(args.old, args.new)


if __name__ == "__main__":
    main()
