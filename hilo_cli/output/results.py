"""Writers: trajectory.csv, summary.json and plots of a closed loop, written atomically as one folder."""

from __future__ import annotations

import csv
import io
import json
import math
import platform
from importlib import metadata
from pathlib import Path

import numpy as np

from hilo_cli import __version__
from hilo_cli.loop.closed_loop import LoopResult
from hilo_cli.loop.metrics import closed_loop_cost, constraint_violation
from hilo_cli.loop.problem import Problem
from hilo_cli.output.explanations import explanations
from hilo_cli.output.folder import check_target, staged
from hilo_cli.output.solver_mode import solver_mode


def package_versions() -> dict:
    out = {"python": platform.python_version(), "hilo": __version__}
    for pkg in ("casadi", "numpy", "pydantic", "pyyaml", "matplotlib"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = None
    return out


def json_number(v: float):
    """JSON has no NaN or infinity; write them as null."""
    v = float(v)
    return v if math.isfinite(v) else None


def trajectory_csv(problem: Problem, res: LoopResult) -> str:
    m = problem.model
    extra = {k: v for k, v in res.extra.items() if len(v) == res.steps}
    free_dt = bool(res.steps) and not np.allclose(res.dt, m.dt, rtol=0, atol=1e-15)
    cols = ["t"] + m.states + m.algebraic + m.inputs + m.outputs + list(res.refs) + (["dt"] if free_dt else []) \
        + list(extra)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for k in range(res.steps + 1):
        last = k == res.steps  # no input is applied after the last state
        u = res.U[k] if not last else np.full(m.nu, np.nan)
        refs = [res.refs[c][k] if not last else np.nan for c in res.refs]
        more = ([res.dt[k] if not last else np.nan] if free_dt else []) + \
            [extra[c][k] if not last else np.nan for c in extra]
        row = [res.t[k], *res.X[k], *res.Z[k], *u, *res.Y[k], *refs, *more]
        w.writerow(["" if not np.isfinite(v) else repr(float(v)) for v in row])
    return buf.getvalue()


def _mismatch(problem: Problem, res: LoopResult) -> dict | None:
    """How far the controller's model is from the plant: the error of its one-step predictions along the run."""
    E = res.model_error
    if E is None:
        return None
    sim = problem.spec.simulation
    ok = E[np.all(np.isfinite(E), axis=1)]
    names = problem.model.states
    return {"plant": "simulation.plant" if sim.plant is not None else "simulation.parameters",
            "one_step_error_rms": {n: json_number(np.sqrt(np.mean(ok[:, i] ** 2))) if len(ok) else None
                                   for i, n in enumerate(names)},
            "one_step_error_max": {n: json_number(np.abs(ok[:, i]).max()) if len(ok) else None
                                   for i, n in enumerate(names)},
            "steps_without_prediction": int(len(E) - len(ok))}


def _estimation(problem: Problem, res: LoopResult) -> dict | None:
    """The estimator's error against the true state over the steps (estimation_block)."""
    est = problem.spec.estimator
    states = problem.model.states
    if est is None or not all(f"est_{s}" in res.extra for s in states) or res.steps == 0:
        return None
    E = np.column_stack([res.extra[f"est_{s}"] for s in states]) - res.X[:res.steps]
    S = np.column_stack([res.extra[f"std_{s}"] for s in states])
    ny = len(est.measurements if est.measurements is not None else problem.model.outputs)
    block = estimation_block(est.type, states, E, S, res.extra.get("nees"), res.extra.get("nis"), ny,
                             res.estimator_times)
    block["failures"] = res.estimator_failures
    return block


def estimation_block(kind: str, states: list[str], E, S, nees=None, nis=None, ny: int = 0, times=None) -> dict:
    """summary.json's `estimation`: with the errors E (estimate - truth, steps x states; None without a truth) and
    standard deviations S, the RMS and max error and the share of the steps where the truth lay inside the
    estimate's 3-sigma band, per state, and the average NEES with its 95% bounds; the average NIS with its bounds
    (estimators with an innovation); the estimator's time per step (update and prediction)."""
    from hilo_cli.estimation.consistency import chi2_band

    out: dict = {"type": kind}
    if E is not None:
        out.update({
            "rms_error": {s: json_number(np.sqrt(np.mean(E[:, i] ** 2))) for i, s in enumerate(states)},
            "max_error": {s: json_number(np.max(np.abs(E[:, i]))) for i, s in enumerate(states)},
            "inside_3_sigma": {s: json_number(np.mean(np.abs(E[:, i]) <= 3 * S[:, i])) for i, s in enumerate(states)},
            "nees": chi2_band(nees, len(states)) if nees is not None else None})
    out["nis"] = chi2_band(nis, ny) if nis is not None else None
    t = np.asarray(times if times is not None else [], dtype=float)
    out["time_per_step_s"] = {"median": json_number(np.median(t)) if t.size else None,
                              "max": json_number(t.max()) if t.size else None}
    return out


def summary(problem: Problem, res: LoopResult) -> dict:
    out = _summary(problem, res)
    steps = out.pop("steps")
    out.update(explanations(problem, res))  # the time unit, the statuses in words (output/explanations.py)
    out.update(solver_mode(res))  # which solver gave the steps, IPOPT's fallbacks (output/solver_mode.py)
    out["steps"] = steps  # the long list last
    return out


def _summary(problem: Problem, res: LoopResult) -> dict:
    times = np.array([i.solve_time for i in res.infos]) if res.infos else np.zeros(0)
    m = problem.model
    return {
        "name": problem.spec.name,
        "spec": str(problem.path),
        "spec_sha256": problem.sha256,
        "versions": package_versions(),
        "status": res.status,
        "success": res.success,
        "message": res.message,
        "steps_requested": res.steps_requested,
        "steps_completed": res.steps,
        "solver_failures": sum(1 for i in res.infos if not i.success),
        "closed_loop_cost": json_number(closed_loop_cost(problem, res)),
        "max_constraint_violation": json_number(constraint_violation(problem, res)),
        "setup_time_s": res.setup_time,
        "solve_time_s": {
            "median": json_number(np.median(times)) if times.size else None,
            "max": json_number(times.max()) if times.size else None,
            "total": json_number(times.sum()) if times.size else None,
            # the first solve starts cold (no warm start, first factorizations); the others are warm
            "first": json_number(times[0]) if times.size else None,
            "warm_median": json_number(np.median(times[1:])) if times.size > 1 else None,
        },
        "final_state": {n: json_number(v) for n, v in zip(m.states, res.X[-1])},
        "controller": problem.spec.controller.type if problem.spec.controller else None,
        "max_slack": json_number(np.max(res.extra["max_slack"], initial=0.0)) if "max_slack" in res.extra else None,
        "model_mismatch": _mismatch(problem, res),
        "estimation": _estimation(problem, res),
        "steps": [{"k": k, "t": json_number(res.t[k]) if k < len(res.t) else None, "status": i.status,
                   "success": i.success,
                   "iterations": i.iterations, "solve_time_s": i.solve_time, "cost": json_number(i.cost),
                   **({"slack": json_number(i.extra["max_slack"])} if "max_slack" in i.extra else {})}
                  for k, i in enumerate(res.infos)],
    }


def write_results(problem: Problem, res: LoopResult, out_dir: Path, plots: bool = True, more=None) -> dict:
    """Writes everything into a hidden sibling folder, then swaps it into place (output/folder.py): a reader
    never sees a half-written result, and earlier results stay until the new ones are complete. Only a folder
    that hilo wrote is ever replaced. ``more(folder, summary)`` may write further files (hilo hil's comparison)
    into the folder before the swap. A plot that fails is reported in summary.json; the data files stay."""
    out_dir = check_target(out_dir)
    with staged(out_dir) as tmp:
        (tmp / "trajectory.csv").write_text(trajectory_csv(problem, res), encoding="utf-8")
        summ = summary(problem, res)
        if plots and res.steps:
            from hilo_cli.output.plots import write_plots

            try:
                summ["plots"] = write_plots(problem, res, tmp / "plots")
            except Exception as e:  # noqa: BLE001 - a figure must never cost the run its data
                summ["plots"] = []
                summ["plot_error"] = f"{type(e).__name__}: {str(e).strip().splitlines()[0][:200] if str(e) else ''}"
        if more is not None:
            more(tmp, summ)
        (tmp / "summary.json").write_text(json.dumps(summ, indent=2) + "\n", encoding="utf-8")
        return summ
