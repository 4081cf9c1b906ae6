"""Golden results: what a run must reproduce, stored next to its spec as <spec>.golden/ (or <name>.golden/ for
a suite entry with overrides): trajectory.csv with round-trip floats and golden.json, the deterministic part
of summary.json (no timings, no versions, no paths). The comparison holds every number within
atol + rtol * |golden| (per column, defaults from the suite) and names the worst column and step."""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

# summary.json's deterministic figures (the rest holds timings, versions, paths or per-step solver details)
SUMMARY_KEYS = ("status", "success", "steps_completed", "solver_failures", "closed_loop_cost",
                "max_constraint_violation", "final_state", "max_slack")
ESTIMATION_KEYS = ("rms_error", "max_error", "failures")


def deterministic(summary: dict) -> dict:
    out = {k: summary.get(k) for k in SUMMARY_KEYS if k in summary}
    est = summary.get("estimation")
    if est:
        out["estimation"] = {k: est.get(k) for k in ESTIMATION_KEYS if k in est}
    return out


def read_table(text: str) -> dict[str, np.ndarray]:
    rows = list(csv.reader(io.StringIO(text)))
    if not rows:
        return {}
    cols = rows[0]
    values = [[float(v) if v != "" else math.nan for v in r] for r in rows[1:]]
    arr = np.array(values, dtype=float).reshape(len(values), len(cols))
    return {c: arr[:, i] for i, c in enumerate(cols)}


def table_text(table: dict[str, np.ndarray]) -> str:
    """CSV with round-trip floats (repr: the shortest text that reads back to the same double)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    names = list(table)
    w.writerow(names)
    n = len(next(iter(table.values()))) if table else 0
    for k in range(n):
        w.writerow(["" if not math.isfinite(table[c][k]) else repr(float(table[c][k])) for c in names])
    return buf.getvalue()


@dataclass
class Tolerance:
    atol: float = 1e-8
    rtol: float = 1e-6

    @classmethod
    def of(cls, spec_tol, column: str, default: "Tolerance") -> "Tolerance":
        """The tolerance of a column: the entry's per-column one, else the entry's, else the suite's."""
        if spec_tol is None:
            return default
        per = (spec_tol.columns or {}).get(column)
        base = cls(spec_tol.atol if spec_tol.atol is not None else default.atol,
                   spec_tol.rtol if spec_tol.rtol is not None else default.rtol)
        if per is None:
            return base
        return cls(per.atol if per.atol is not None else base.atol, per.rtol if per.rtol is not None else base.rtol)


@dataclass
class Verdict:
    ok: bool
    message: str  # the worst column and step, or what differs
    ratio: float = 0.0  # the worst |difference| / (atol + rtol |golden|)


def _worst(name: str, got: np.ndarray, want: np.ndarray, tol: Tolerance) -> tuple[float, int, str]:
    if got.shape != want.shape:
        return math.inf, -1, f"{name}: {len(got)} rows, the golden has {len(want)}"
    nan_got, nan_want = ~np.isfinite(got), ~np.isfinite(want)
    if np.any(nan_got != nan_want):
        k = int(np.flatnonzero(nan_got != nan_want)[0])
        return math.inf, k, f"{name} at step {k}: {float(got[k])!r}, the golden {float(want[k])!r}"
    ok = ~nan_want
    if not ok.any():
        return 0.0, -1, ""
    ratio = np.zeros(len(got))
    ratio[ok] = np.abs(got[ok] - want[ok]) / (tol.atol + tol.rtol * np.abs(want[ok]))
    k = int(np.argmax(ratio))
    return float(ratio[k]), k, (f"{name} at step {k}: {float(got[k])!r}, the golden {float(want[k])!r} (|diff| "
                                f"{abs(got[k] - want[k]):.3g} > {tol.atol:g} + {tol.rtol:g} |golden|)")


def _flat(d, prefix="") -> dict:
    out = {}
    for k, v in (d or {}).items():
        key = f"{prefix}{k}"
        out.update(_flat(v, key + ".") if isinstance(v, dict) else {key: v})
    return out


def compare(table: dict, summary: dict, golden: Path, spec_tol, default: Tolerance) -> Verdict:
    """The run (its trajectory table and deterministic summary) against the golden folder."""
    if not (golden / "trajectory.csv").is_file():
        return Verdict(False, f"no golden results in {golden} (hilo suite update writes them)", math.inf)
    want = read_table((golden / "trajectory.csv").read_text(encoding="utf-8"))
    lost, new = [c for c in want if c not in table], [c for c in table if c not in want]
    if lost or new:
        what = f"the golden has a column '{lost[0]}' that this run lacks" if lost else \
            f"this run has a column '{new[0]}' that the golden lacks"
        return Verdict(False, f"{what} (the spec's outputs or references changed?)", math.inf)
    worst = (0.0, -1, "")
    for name in want:
        w = _worst(name, table[name], want[name], Tolerance.of(spec_tol, name, default))
        worst = max(worst, w, key=lambda item: item[0])
    figure = (0.0, -1, "")
    gold = _flat(json.loads((golden / "golden.json").read_text(encoding="utf-8")))
    for key in _flat(summary):  # a figure the golden lacks (edited away, or new in this hilo) is a difference
        if key not in gold:
            figure = max(figure, (math.inf, -1, f"{key}: not in the golden (hilo suite update writes it)"),
                         key=lambda item: item[0])
    for key, want_v in gold.items():
        got_v = _flat(summary).get(key)
        if isinstance(want_v, (int, float)) and not isinstance(want_v, bool) and isinstance(got_v, (int, float)):
            w = _worst(key, np.array([float(got_v)]), np.array([float(want_v)]),
                       Tolerance.of(spec_tol, key, default))
            w = (w[0], -1, w[2].replace(" at step 0", ""))
        else:
            w = (0.0, -1, "") if got_v == want_v else (math.inf, -1, f"{key}: {got_v!r}, the golden {want_v!r}")
        figure = max(figure, w, key=lambda item: item[0])
    # the trajectory's worst column and step first (where it moved), then the summary's figure that moved most
    parts = [m for r, _, m in (worst, figure) if r > 1.0]
    return Verdict(not parts, "; ".join(parts), max(worst[0], figure[0]))


def write_golden(golden: Path, table: dict, summary: dict) -> str:
    """Writes the golden folder; returns what changed: 'new', 'unchanged' or the worst difference."""
    before = compare(table, summary, golden, None, Tolerance(0.0, 0.0)) if (golden / "trajectory.csv").is_file() \
        else None
    golden.mkdir(parents=True, exist_ok=True)
    (golden / "trajectory.csv").write_text(table_text(table), encoding="utf-8")
    (golden / "golden.json").write_text(json.dumps(deterministic(summary), indent=2, sort_keys=True) + "\n",
                                        encoding="utf-8")
    if before is None:
        return "new"
    return "unchanged" if before.ok else f"changed: {before.message}"
