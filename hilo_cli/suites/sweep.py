"""`hilo sweep`: the product of override grids (key=v1,v2,... or key=start:stop:n) run on the suite's engine,
one CSV row of summary figures per run, and a plot of a chosen figure against the swept values."""

from __future__ import annotations

import csv
import io
import itertools
import math
from pathlib import Path

import numpy as np

from hilo_cli.errors import SpecError
from hilo_cli.suites.runner import Item

FIGURES = ("closed_loop_cost", "max_constraint_violation", "solver_failures", "steps_completed")
MARKER = ".hilo-sweep"  # in a folder hilo sweep wrote (it replaces no other)
MAX_RUNS = 10_000


def grid_values(text: str) -> tuple[str, list[str]]:
    """'key=1,2,3' or 'key=0.5:2:4' (4 points from 0.5 to 2) -> (key, values as override texts)."""
    key, sep, values = text.partition("=")
    if not sep or not key.strip() or not values.strip():
        raise SpecError(f"--grid '{text}': write KEY=v1,v2,... or KEY=start:stop:n")
    parts = values.split(":")
    if len(parts) == 3:
        try:
            a, b, n = float(parts[0]), float(parts[1]), int(parts[2])
        except ValueError:
            raise SpecError(f"--grid '{text}': start:stop:n needs two numbers and a count") from None
        if not 1 <= n <= MAX_RUNS:
            raise SpecError(f"--grid '{text}': n is from 1 to {MAX_RUNS}")
        points = np.linspace(a, b, n)
        if all(float(p).is_integer() for p in points) and all(v.strip().lstrip("+-").isdigit() for v in parts[:2]):
            return key.strip(), [str(int(p)) for p in points]  # 1:5:3 is 1, 3, 5 (a horizon is an integer)
        return key.strip(), [repr(float(v)) for v in points]
    return key.strip(), [v.strip() for v in values.split(",") if v.strip()]


def _override(key: str, value: str, data) -> str:
    """A parameter's value is its `value` (model.parameters.m=2 sets model.parameters.m.value)."""
    node = data
    for part in key.split("."):
        node = node.get(part) if isinstance(node, dict) else None
    return f"{key}.value={value}" if isinstance(node, dict) and "value" in node else f"{key}={value}"


def sweep_items(spec: Path, grids: list[str], work: Path) -> tuple[list[Item], list[str], list[tuple]]:
    from hilo_cli.load.yaml_reader import load_bytes
    from hilo_cli.loop.problem import load_problem

    data, _, _ = load_bytes(spec)
    axes = [grid_values(g) for g in grids]
    keys = [k for k, _ in axes]
    twice = sorted({k for k in keys if keys.count(k) > 1})
    if twice:
        raise SpecError(f"--grid {twice[0]} is given twice", hint="give each key once, with all its values")
    combos = list(itertools.product(*[vals for _, vals in axes]))
    if len(combos) > MAX_RUNS:
        raise SpecError(f"the grids make {len(combos):,} runs; at most {MAX_RUNS:,}")
    checked = combos if len(combos) <= 50 else [combos[0], combos[-1]]
    for combo in checked:  # a key or a value the spec does not take is the sweep's spec error, before any run
        load_problem(spec, [_override(k, v, data) for k, v in zip(keys, combo)])
    items = [Item(f"run{i:04d}", spec, [_override(k, v, data) for k, v in zip(keys, combo)], work / "none",
                  work / f"run{i:04d}") for i, combo in enumerate(combos)]
    return items, keys, combos


def table(keys, combos, outcomes, states) -> tuple[list[str], list[list]]:
    head = ["run", *keys, "status", *FIGURES, "solve_time_median_s", *(f"final_{s}" for s in states), "message"]
    rows = []
    for i, (combo, o) in enumerate(zip(combos, outcomes)):
        s = o.summary if o.kind == "ran" else {}
        final = s.get("final_state") or {}
        rows.append([f"run{i:04d}", *combo, s.get("status", o.kind), *(s.get(f) for f in FIGURES),
                     (s.get("solve_time_s") or {}).get("median"), *(final.get(x) for x in states),
                     "" if o.kind == "ran" else o.message])
    return head, rows


def csv_text(head, rows) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(head)
    for r in rows:
        w.writerow(["" if v is None else repr(v) if isinstance(v, float) else v for v in r])
    return buf.getvalue()


def plot(path: Path, keys, combos, outcomes, figure: str) -> None:
    """The figure against the first swept key, one line per combination of the others."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    lines: dict = {}
    for combo, o in zip(combos, outcomes):
        v = o.summary.get(figure) if o.kind == "ran" else None
        x = float(combo[0]) if _is_number(combo[0]) else combo[0]
        lines.setdefault(tuple(combo[1:]), []).append((x, v if isinstance(v, (int, float)) else math.nan))
    for rest, pts in lines.items():
        label = ", ".join(f"{k}={v}" for k, v in zip(keys[1:], rest)) or None
        ax.plot([p[0] for p in pts], [p[1] for p in pts], marker="o", label=label)
    ax.set_xlabel(keys[0])
    ax.set_ylabel(figure)
    ax.grid(True, alpha=0.3)
    if len(lines) > 1:
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _is_number(v: str) -> bool:
    try:
        float(v)
        return True
    except ValueError:
        return False
