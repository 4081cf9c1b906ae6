"""Writer of `hilo estimate`: estimates.csv and summary.json of an estimator's run over recorded data, written
atomically as one folder (output/folder.py), like the results of `hilo run`."""

from __future__ import annotations

import csv
import hashlib
import io
import json
from pathlib import Path

import numpy as np

from hilo_cli.loop.replay import Log, Replay
from hilo_cli.output.folder import check_target, staged
from hilo_cli.output.results import estimation_block, json_number, package_versions


def estimates_csv(problem, log: Log, rep: Replay, measured: list[str]) -> str:
    """One row per row of the log that was estimated: t, the inputs, meas_<output> (the measured outputs), est_<name>
    and std_<name> (after the update), the true states when the log has them, nees, nis and pf_ess when there
    are."""
    m = problem.model
    n = rep.rows
    blocks = [("t", log.t[:n, None], ["t"]), ("u", log.U[:n], m.inputs),
              ("meas", log.Y[:n], [f"meas_{y}" for y in measured]),
              ("est", rep.est, [f"est_{s}" for s in rep.names]), ("std", rep.std, [f"std_{s}" for s in rep.names])]
    if log.X is not None:
        blocks.append(("truth", log.X[:n], m.states))
    for key, values in rep.extra.items():
        blocks.append((key, values[:, None], [key]))
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow([c for _, _, names in blocks for c in names])
    table = np.hstack([np.asarray(v, dtype=float).reshape(n, len(names)) for _, v, names in blocks])
    for row in table:
        w.writerow(["" if not np.isfinite(v) else repr(float(v)) for v in row])
    return buf.getvalue()


def estimate_summary(problem, log: Log, rep: Replay, measured: list[str]) -> dict:
    m, est = problem.model, problem.spec.estimator
    E = S = None
    if log.X is not None:
        E = rep.est[:, :m.nx] - log.X[:rep.rows]
        S = rep.std[:, :m.nx]
    block = estimation_block(est.type, m.states, E, S, rep.extra.get("nees"), rep.extra.get("nis"), len(measured),
                             rep.times)
    block["time_per_step_s"]["total"] = json_number(rep.times.sum()) if rep.times.size else None
    block["failures"] = rep.failures
    return {
        "name": problem.spec.name,
        "spec": str(problem.path),
        "spec_sha256": problem.sha256,
        "data": log.file.shown,
        "data_sha256": hashlib.sha256(log.file.full.read_bytes()).hexdigest(),
        "versions": package_versions(),
        "status": rep.status,
        "success": rep.status == "completed" and not rep.failures,
        "message": rep.message,
        "rows": len(log.t),
        "rows_estimated": rep.rows,
        "time_unit": problem.model.time_unit,
        "measurements": measured,
        "truth": log.X is not None,
        "ignored_columns": log.ignored,
        "setup_time_s": rep.setup_time,
        "final_estimate": {s: json_number(v) for s, v in zip(rep.names, rep.est[-1])} if rep.rows else None,
        "estimation": block,
    }


def estimate_plot(problem, log: Log, rep: Replay, path: Path) -> None:
    """plots/estimates.png: each estimated state and parameter with its 3-sigma band, over the truth when the
    log has it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hilo_cli.output.plots import time_label

    n, t = len(rep.names), log.t[:rep.rows]
    fig, axes = plt.subplots(n, 1, figsize=(7, 1.9 * n + 0.8), sharex=True, squeeze=False)
    for i, name in enumerate(rep.names):
        ax, est, std = axes[i, 0], rep.est[:, i], rep.std[:, i]
        if log.X is not None and i < problem.model.nx:
            ax.plot(t, log.X[:rep.rows, i], color="C0", label="truth")
        ax.plot(t, est, color="C4", linewidth=1, label="estimate")
        ax.fill_between(t, est - 3 * std, est + 3 * std, color="C4", alpha=0.2, linewidth=0, label="3 sigma")
        unit = problem.model.meta.get(name, {}).get("unit")
        ax.set_ylabel(f"{name} [{unit}]" if unit else name)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    axes[-1, 0].set_xlabel(time_label(problem.model))
    fig.suptitle(f"{problem.spec.name}: {problem.spec.estimator.type} on {log.file.shown}")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def write_estimates(problem, log: Log, rep: Replay, out_dir: Path, measured: list[str], plots: bool = True) -> dict:
    """estimates.csv, summary.json and plots/estimates.png into a hidden sibling folder, then swapped into
    place. A plot that fails is reported in summary.json; the data files stay."""
    out_dir = check_target(out_dir)
    with staged(out_dir) as tmp:
        (tmp / "estimates.csv").write_text(estimates_csv(problem, log, rep, measured), encoding="utf-8")
        summ = estimate_summary(problem, log, rep, measured)
        summ["plots"], summ["plot_error"] = [], None
        if plots and rep.rows:
            try:
                (tmp / "plots").mkdir()
                estimate_plot(problem, log, rep, tmp / "plots" / "estimates.png")
                summ["plots"] = ["plots/estimates.png"]
            except Exception as e:  # noqa: BLE001 - a plot must not cost the data
                summ["plot_error"] = f"{type(e).__name__}: {e}"
        (tmp / "summary.json").write_text(json.dumps(summ, indent=2) + "\n", encoding="utf-8")
        return summ
