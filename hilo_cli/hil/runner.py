"""Runner: hardware-in-the-loop. The host simulates the spec's plant (nonlinear if the model is), sends each
state to a board over a serial link, applies the input the board sends back, and records the round trip, the
board's solve ticks and iterations. The results are those of `hilo run` plus hil.json: the link's statistics,
the timing, and two comparisons: with the host's own controller (a closed loop of its own: the exact MPC, or a
learned law's CasADi expression) and with the host build of the same generated code on the very states the
board saw."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from hilo_cli.control.base import SolveInfo, generated_kind
from hilo_cli.embedded.binding import STATUS
from hilo_cli.embedded.codegen import METHOD_CODE
from hilo_cli.errors import LinkError
from hilo_cli.hil.link import Link
from hilo_cli.loop.closed_loop import run_closed_loop
from hilo_cli.loop.metrics import closed_loop_cost
from hilo_cli.output.results import write_results

METHODS = {code: name for name, code in METHOD_CODE.items()}  # as the board reports them in INFO


class BoardController:
    """The controller interface (solve(x, t, z) -> (u, SolveInfo)) over a Link to a board."""

    def __init__(self, problem, link: Link, instructions_per_tick: float | None = None):
        self.xr, self.ur = generated_kind(problem.spec.controller).board_set_point(problem)
        self.link = link
        self.info = link.info or link.hello()
        m = problem.model
        if (self.info.nx, self.info.nu) != (m.nx, m.nu):
            raise LinkError(f"the board solves a problem with {self.info.nx} states and {self.info.nu} inputs, the "
                            f"spec has {m.nx} and {m.nu}: flash the firmware generated from this spec")
        self.ipt = instructions_per_tick
        self.seq = 0
        self.sent: list[np.ndarray] = []  # the states as the board received them (float32)

    def solve(self, x: np.ndarray, t: float = 0.0, z0=None) -> tuple[np.ndarray, SolveInfo]:
        self.seq += 1
        dx = np.asarray(x, float) - self.xr
        ans = self.link.solve(self.seq, dx)
        self.sent.append(dx.astype(np.float32).astype(float))
        u = np.array(ans.u, float) + self.ur
        extra = {"round_trip_ms": ans.round_trip * 1e3, "board_ticks": ans.ticks, "board_iterations": ans.iterations,
                 "board_status": ans.status, "tries": ans.tries}
        if self.ipt is not None:
            extra["board_instructions"] = ans.ticks * self.ipt
        return u, SolveInfo(ans.status == 0, STATUS.get(ans.status, f"status {ans.status}"), ans.iterations,
                            ans.ticks / self.info.tick_hz, float("nan"), extra=extra)


def _stats(v) -> dict:
    v = np.asarray(v, float)
    if not v.size:
        return {"median": None, "max": None}
    return {"median": float(np.median(v)), "max": float(v.max())}


def host_build_difference(problem, sent: list[np.ndarray], board_u: np.ndarray) -> float:
    """max |u_board - u_host| with the host build of the same generated code fed the same states in order."""
    gen = generated_kind(problem.spec.controller).from_problem(problem)
    worst = 0.0
    for dx, ub in zip(sent, board_u):
        worst = max(worst, float(np.max(np.abs(gen.host_input(dx) - ub))))
    return worst


def exact_loop(problem):
    """The closed loop of the same spec with the host's own controller: the exact sparse QP (daqp) of linear
    MPC, a learned law's CasADi expression."""
    return run_closed_loop(problem, controller=generated_kind(problem.spec.controller).reference_controller(problem))


def comparison_plot(problem, res, ref, path: Path, label: str = "exact MPC (host)") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    m = problem.model
    names = m.states + m.inputs
    fig, axes = plt.subplots(len(names), 1, figsize=(7, 1.8 * len(names)), sharex=True)
    for ax, name in zip(np.atleast_1d(axes), names):
        if name in m.states:
            i = m.states.index(name)
            ax.plot(ref.t, ref.X[:, i], "k-", lw=1.5, label=label)
            ax.plot(res.t, res.X[:, i], "C1--", lw=1.2, label="board")
        else:
            i = m.inputs.index(name)
            ax.step(ref.t[:-1], ref.U[:, i], "k-", where="post", lw=1.5, label=label)
            ax.step(res.t[:-1], res.U[:, i], "C1--", where="post", lw=1.2, label="board")
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
    np.atleast_1d(axes)[0].legend(loc="best", fontsize=8)
    np.atleast_1d(axes)[-1].set_xlabel(f"t [{problem.model.time_unit}]")
    fig.suptitle(f"{problem.spec.name}: hardware in the loop")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_hil(problem, link: Link, out_dir: Path, instructions_per_tick: float | None = None, plots: bool = True,
            board: str = "serial") -> dict:
    ctrl = BoardController(problem, link, instructions_per_tick)
    res = run_closed_loop(problem, controller=ctrl)
    ref = exact_loop(problem)
    n = min(res.steps, ref.steps)
    section, ref_cost, label = generated_kind(problem.spec.controller).HIL_REFERENCE
    report = {
        "board": board,
        "board_info": {"nx": ctrl.info.nx, "nu": ctrl.info.nu, "N": ctrl.info.N, "real_bytes": ctrl.info.real_bytes,
                       "method": METHODS.get(ctrl.info.method, str(ctrl.info.method)), "tick_hz": ctrl.info.tick_hz},
        "link": link.stats.as_dict(link.decoder),
        "round_trip_ms": _stats(res.extra.get("round_trip_ms", [])),
        "board_ticks": _stats(res.extra.get("board_ticks", [])),
        "board_iterations": _stats(res.extra.get("board_iterations", [])),
        "board_instructions": _stats(res.extra["board_instructions"]) if "board_instructions" in res.extra else None,
        section: {
            "closed_loop_cost": closed_loop_cost(problem, res),
            ref_cost: closed_loop_cost(problem, ref),
            "max_abs_u_difference": float(np.max(np.abs(res.U[:n] - ref.U[:n]), initial=0.0)),
            "max_abs_x_difference": float(np.max(np.abs(res.X[:n + 1] - ref.X[:n + 1]), initial=0.0))},
        "vs_host_build": {"max_abs_u_difference": host_build_difference(problem, ctrl.sent, res.U)},
    }

    def more(folder: Path, summ: dict) -> None:
        summ["hil"] = report
        (folder / "hil.json").write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
        if plots and res.steps:
            (folder / "plots").mkdir(exist_ok=True)
            comparison_plot(problem, res, ref, folder / "plots" / "hil_vs_exact.png", label)

    summ = write_results(problem, res, out_dir, plots=plots, more=more)
    return {"summary": summ, "result": res, "report": report}
