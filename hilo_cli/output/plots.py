"""Writers: PNG plots of a closed loop (headless matplotlib): variables against references, bounds and the
constraints that bound one variable by numbers."""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np

from hilo_cli.errors import ParseError
from hilo_cli.lang.nodes import Compare, Name, Num, Unary
from hilo_cli.lang.parser import parse_expression
from hilo_cli.loop.closed_loop import LoopResult
from hilo_cli.loop.problem import Problem

LABEL_WIDTH = 24  # characters of a y-axis label per line


def _axis_label(meta: dict, name: str) -> str:
    info = meta.get(name, {})
    label = info.get("label") or name
    text = f"{label} [{info['unit']}]" if info.get("unit") else label
    return textwrap.fill(text.replace("$", r"\$"), LABEL_WIDTH)  # literal text, never matplotlib's mathtext


def _number(node) -> float | None:
    if isinstance(node, Num):
        return node.value
    if isinstance(node, Unary) and isinstance(node.operand, Num):
        return node.operand.value if node.op == "+" else -node.operand.value
    return None


def constraint_lines(problem: Problem) -> dict[str, list[tuple[float, bool]]]:
    """The path constraints that bound one variable by numbers ('v <= 2', '-1 <= a <= 1'): variable name ->
    [(value, soft)], for drawing; other constraints are not lines on one axis."""
    ctrl = problem.spec.controller
    out: dict[str, list[tuple[float, bool]]] = {}
    for item in getattr(ctrl, "constraints", None) or []:
        try:
            node = parse_expression(item.expr)
        except ParseError:
            continue
        if not isinstance(node, Compare):
            continue
        names = [o.name for o in node.operands if isinstance(o, Name)]
        values = [v for v in map(_number, node.operands) if v is not None]
        if len(names) == 1 and len(values) == len(node.operands) - 1:
            out.setdefault(names[0], []).extend((v, item.soft is not None) for v in values)
    return out


def time_label(model) -> str:
    """The time axis: model time in the model's time_unit (nothing is converted)."""
    return f"t [{model.time_unit}]"


def _figure(names, series, t, problem: Problem, res: LoopResult, bounds, title: str, step: bool, lines: dict):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(names)
    fig, axes = plt.subplots(n, 1, figsize=(7, 1.9 * n + 0.8), sharex=True, squeeze=False)
    for i, name in enumerate(names):
        ax = axes[i, 0]
        y = series[:, i]
        if step:
            ax.step(t, y, where="post", label=name, color="C0")
        else:
            ax.plot(t, y, label=name, color="C0")
        est, std = res.extra.get(f"est_{name}"), res.extra.get(f"std_{name}")
        if est is not None and std is not None:  # the estimator's estimate with its 3-sigma band
            te = res.t[:len(est)]
            ax.plot(te, est, color="C4", linewidth=1, label="estimate")
            ax.fill_between(te, est - 3 * std, est + 3 * std, color="C4", alpha=0.2, linewidth=0, label="3 sigma")
        ref = res.refs.get(f"ref_{name}")
        if ref is not None:
            ax.plot(res.t[:len(ref)], ref, "--", color="C1", label="reference")
        if bounds is not None:
            lb, ub = bounds[0][i], bounds[1][i]
            for b in (lb, ub):
                if np.isfinite(b):
                    ax.axhline(b, color="C3", linestyle=":", linewidth=1, label="bound")
        for value, soft in lines.get(name, []):
            ax.axhline(value, color="C2", linestyle="-." if soft else ":", linewidth=1,
                       label="soft constraint" if soft else "constraint")
        ax.set_ylabel(_axis_label(problem.model.meta, name))
        ax.grid(True, alpha=0.3)
        handles, labels = ax.get_legend_handles_labels()
        uniq = dict(zip(labels, handles))
        if len(uniq) > 1:
            ax.legend(uniq.values(), uniq.keys(), loc="best", fontsize=8)
    axes[-1, 0].set_xlabel(time_label(problem.model))
    fig.suptitle(f"{problem.spec.name}: {title}")
    fig.align_ylabels(axes[:, 0])
    fig.tight_layout()
    return fig


def figures(problem: Problem, res: LoopResult):
    """(name, matplotlib figure) of each plot, one at a time; the caller closes each."""
    m = problem.model
    lines = constraint_lines(problem)
    groups = [("states", m.states, res.X, res.t, m.bounds["x"], False)]
    if m.nz:
        groups.append(("algebraic", m.algebraic, res.Z, res.t, m.bounds["z"], False))
    if m.nu:
        t_u = np.append(res.t[:-1], res.t[-1])
        U = np.vstack([res.U, res.U[-1:]])  # the last input held to the end, for a step plot
        groups.append(("inputs", m.inputs, U, t_u, m.bounds["u"], True))
    if m.outputs:
        groups.append(("outputs", m.outputs, res.Y, res.t, None, False))
    for title, names, series, t, bounds, step in groups:
        yield title, _figure(names, series, t, problem, res, bounds, title, step, lines)


def write_plots(problem: Problem, res: LoopResult, folder: Path) -> list[str]:
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for title, fig in figures(problem, res):
        try:
            fig.savefig(folder / f"{title}.png", dpi=100)
        finally:
            plt.close(fig)
        written.append(f"plots/{title}.png")
    return written
