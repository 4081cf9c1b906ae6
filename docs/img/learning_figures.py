"""Draws the figures of docs/learning.md from runs of the shipped problems:

    .venv/bin/python docs/img/learning_figures.py

race_car_paths.png: the three race cars on the track (nominal, learned drag, true drag) and the obstacle;
robot_reference.png: the follower robots against the leader's true path, with the GP's 3-sigma band.
"""

from __future__ import annotations

import csv
import subprocess
import sys
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent


def run(spec: str, out: Path, *sets: str) -> dict:
    cmd = [str(Path(sys.executable).parent / "hilo"), "run", str(ROOT / "problems" / spec), "--out", str(out), "-q"]
    for s in sets:
        cmd += ["--set", s]
    subprocess.run(cmd, check=False, cwd=ROOT)
    with open(out / "trajectory.csv") as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) if r[k] else np.nan for r in rows]) for k in rows[0]}


def race_car(tmp: Path) -> None:
    fig, ax = plt.subplots(figsize=(6, 6))
    th = np.linspace(0, 2 * np.pi, 400)
    ax.plot(30 - 14 * np.cos(th), 30 - 16 * np.sin(th), "k--", lw=1, label="path")
    ax.add_patch(plt.Circle((30, 15), 2, color="0.6", label="obstacle"))
    for spec, label in (("race_car_nominal.yaml", "nominal model"), ("race_car_learned_drag.yaml",
                        "model + learned drag"), ("race_car_truth.yaml", "true drag known")):
        tr = run(spec, tmp / spec)
        ax.plot(tr["px"], tr["py"], label=label)
    ax.set_aspect("equal")
    ax.set_xlabel("x position [m]")
    ax.set_ylabel("y position [m]")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title("Race car, 300 steps on the truth plant")
    fig.tight_layout()
    fig.savefig(HERE / "race_car_paths.png", dpi=110)


def robot(tmp: Path) -> None:
    from hilo_cli.loop.learned import prepare
    from hilo_cli.loop.problem import load_problem

    fig, axes = plt.subplots(1, 2, figsize=(10, 4.5))
    lead = np.genfromtxt(ROOT / "problems" / "data" / "robot_leader.csv", delimiter=",", names=True)
    for ax, (spec, gp) in zip(axes, (("robot_gp_reference.yaml", "reference"), ("robot_gp_cooperative.yaml",
                                                                              "leader"))):
        out = tmp / spec
        tr = run(spec, out)
        n = len(tr["t"])
        t = tr["t"]
        fns = prepare(load_problem(ROOT / "problems" / spec), out)[gp].functions
        std = np.array(fns[gp + "_latent_std"].map(n)(t[None, :]))
        err = np.hypot(tr["x1"] - lead["x1"][:n], tr["x2"] - lead["x2"][:n])
        ax.semilogy(t, err, label="|robot - true reference|")
        ax.semilogy(t, 3 * np.hypot(std[0], std[1]), label="3 sigma of the GP (position)")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("m")
        ax.set_title(spec.removesuffix(".yaml"))
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(HERE / "robot_reference.png", dpi=110)


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    with tempfile.TemporaryDirectory() as d:
        race_car(Path(d))
        robot(Path(d))
