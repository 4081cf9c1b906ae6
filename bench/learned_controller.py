"""Learned controllers: the spring-damper's NMPC law learned by a network (the paper's third example), how
long hilo takes to sample its teacher and train, and how the law generalizes.

    bench/.venv/bin/python bench/learned_controller.py [--starts 100] [--out bench/results/learned_controller.txt]

1. problems/smd_learned_mpc.yaml (one teacher loop from (12.5, 0), 666 samples) and
   problems/smd_learned_mpc_random.yaml (60 teacher loops of 200 steps from random starts in the box
   x0 in [-5, 15], x1 in [-10, 10]): the time to ask the teacher (NMPC, IPOPT) and to train the 3 x 10 ReLU
   network (L-BFGS, 5 starts, patience 100), next to HILO-MPC's training of the same network size on the
   one-loop data (batch size 1, 2,000 epochs: 249 s measured by bench/learning.py on this machine, 228 s in
   the issue's measurement).
2. Generalization: from --starts random initial states in the same box (seed 123, other than the samples'),
   the learned law's closed loop and the teacher's, 666 steps each on the same plant, scored by the teacher's
   stage cost: the cost ratio (learned / teacher) per start, its mean, median and max, for both laws; and
   the share of loops that end within 1e-3 of the set point (1, 0).
"""

from __future__ import annotations

import argparse
import datetime
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

BOX = {"x0": (-5.0, 15.0), "x1": (-10.0, 10.0)}


def train(spec: Path, folder: Path):
    from hilo_cli.loop.learned import prepare
    from hilo_cli.loop.problem import load_problem, with_trained

    problem = load_problem(spec)
    start = time.perf_counter()
    trained = prepare(problem, None)
    total = time.perf_counter() - start
    law = trained["law"]
    return with_trained(problem, trained), trained, total, law.card.get("seconds", 0.0), law.card["rmse"]["u"]


def generalization(spec: Path, trained: dict, starts: np.ndarray) -> dict:
    from hilo_cli.loop.closed_loop import run_closed_loop
    from hilo_cli.loop.metrics import closed_loop_cost
    from hilo_cli.loop.problem import load_problem, with_trained

    ratios, settled, teacher_settled = [], 0, 0
    for x0, x1 in starts:
        problem = with_trained(load_problem(spec, [f"model.x0={{x0: {x0!r}, x1: {x1!r}}}"]), trained)
        learned = run_closed_loop(problem)
        teacher_problem = problem.teachers["law"]
        teacher = run_closed_loop(teacher_problem)
        ratios.append(closed_loop_cost(problem, learned) / closed_loop_cost(teacher_problem, teacher))
        settled += int(np.max(np.abs(learned.X[-1] - [1.0, 0.0])) < 1e-3)
        teacher_settled += int(np.max(np.abs(teacher.X[-1] - [1.0, 0.0])) < 1e-3)
    r = np.array(ratios)
    return {"mean": r.mean(), "median": np.median(r), "max": r.max(), "settled": settled,
            "teacher_settled": teacher_settled, "n": len(r)}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--starts", type=int, default=100)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    rng = np.random.default_rng(123)
    lo, hi = np.array([b[0] for b in BOX.values()]), np.array([b[1] for b in BOX.values()])
    starts = lo + (hi - lo) * rng.random((args.starts, 2))
    import casadi

    lines = [f"# bench/learned_controller.py: {datetime.date.today()}, {platform.python_version()}, casadi "
             f"{casadi.__version__}, 2 cores (shared with other work)", ""]
    lines.append(f"{'spec':34} {'teacher+train s':>15} {'train s':>8} {'rmse u':>9}   {'ratio mean':>10} "
                 f"{'median':>8} {'max':>8} {'settled':>9} {'teacher settled':>15}")
    with tempfile.TemporaryDirectory():
        for name in ("smd_learned_mpc", "smd_learned_mpc_random"):
            spec = ROOT / "problems" / f"{name}.yaml"
            _, trained, total, train_s, rmse = train(spec, Path("."))
            g = generalization(spec, trained, starts)
            lines.append(f"{name + '.yaml':34} {total:15.1f} {train_s:8.1f} {rmse:9.2e}   {g['mean']:10.4f} "
                         f"{g['median']:8.4f} {g['max']:8.4f} {g['settled']:>4}/{g['n']:<4} "
                         f"{g['teacher_settled']:>10}/{g['n']}")
            print(lines[-1], flush=True)
    lines += ["", "HILO-MPC trains the one-loop network (3 x 10 ReLU, batch size 1, 2,000 epochs) in 249 s on this "
              "machine (bench/results/learning.txt; 228 s in the issue's measurement).",
              f"ratio: the learned law's closed-loop cost over the teacher's (NMPC) from the same start, {args.starts} "
              "starts uniform in the box x0 in [-5, 15], x1 in [-10, 10] (seed 123), 666 steps each, the teacher's "
              "stage cost; settled: loops ending within 1e-3 of the set point (1, 0)."]
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        args.out.write_text(text)


if __name__ == "__main__":
    main()
