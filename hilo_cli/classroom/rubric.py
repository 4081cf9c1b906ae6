"""Scoring a run by the rubric: each criterion's measured value, from summary.json (the closed-loop cost, the
constraint violation, the solver failures) or computed here from trajectory.csv (a quadratic cost of the
teacher's, the tracking error, the settling time, the largest deviation), compared with its bound; full points
when it holds, none when not. A run that did not complete all its steps scores nothing."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hilo_cli.classroom.assignment import Criterion

_WORDS = {"below": "below", "at_most": "at most", "above": "above", "at_least": "at least"}


@dataclass
class Scored:
    """One criterion of one submission."""

    label: str
    points: float
    max_points: float
    passed: bool
    hidden: bool
    text: str  # what was measured against what, or why nothing was


def _holds(value: float, how: str, bound: float) -> bool:
    return {"below": value < bound, "at_most": value <= bound, "above": value > bound,
            "at_least": value >= bound}[how]


def _ref(c: Criterion, traj: dict[str, np.ndarray]) -> tuple[np.ndarray | None, str]:
    """The criterion's reference for each row, and how to name it: its ref, else the run's ref_<var> column
    (held into the last row, which has none)."""
    n = len(traj["t"])
    if c.ref is not None:
        return np.full(n, c.ref), f"{c.ref:g}"
    col = traj.get(f"ref_{c.target}")
    if col is not None and np.isfinite(col).any():
        held = col.copy()
        for k in range(1, n):
            if not np.isfinite(held[k]):
                held[k] = held[k - 1]
        return held, "its reference"
    return None, ""


def quadratic_cost(c: Criterion, traj: dict[str, np.ndarray]) -> float:
    """sum over the steps k = 0..N-1 (the rows with inputs) of sum_v w_v (v_k - ref_v)^2."""
    total = 0.0
    for name, w in c.weights.items():
        e = traj[name][:-1] - c.refs.get(name, 0.0)
        total += w * float(np.sum(e ** 2))
    return total


def tracking_error(c: Criterion, e: np.ndarray) -> float:
    if c.metric == "rms":
        return float(np.sqrt(np.mean(e ** 2)))
    return float(np.max(np.abs(e))) if c.metric == "max" else float(abs(e[-1]))


def settling_time(t: np.ndarray, e: np.ndarray, within: float) -> float:
    """The first instant from which |e| stays within the band to the end (inf if the last row is outside)."""
    outside = np.flatnonzero(np.abs(e) > within)
    if outside.size == 0:
        return float(t[0])
    if outside[-1] == len(e) - 1:
        return math.inf
    return float(t[outside[-1] + 1])


def measure(c: Criterion, summary: dict, traj: dict[str, np.ndarray]) -> tuple[float | None, str]:
    """The criterion's value (None: there is none) and what it is, in words."""
    kind = c.criterion
    missing = [n for n in ([c.target] if c.target else []) + list(c.weights) if n not in traj]
    if missing:
        return None, f"trajectory.csv has no column '{missing[0]}'"
    if kind in ("closed_loop_cost", "max_constraint_violation", "solver_failures"):
        v = summary.get(kind)
        what = {"closed_loop_cost": "the closed-loop cost (the spec's stage costs summed)",
                "max_constraint_violation": "the largest constraint violation",
                "solver_failures": "the number of failed solves"}[kind]
        return (float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else None), what
    if kind == "quadratic_cost":
        terms = " + ".join(f"{w:g}*({n} - {c.refs.get(n, 0.0):g})^2" if c.refs.get(n, 0.0) else f"{w:g}*{n}^2"
                           for n, w in c.weights.items())
        return quadratic_cost(c, traj), f"the cost sum of {terms} over the steps"
    x = traj[c.target]
    if kind == "max_abs":  # from 0 unless the rubric says otherwise, never from the run's reference
        ref, named = np.full(len(traj["t"]), c.ref or 0.0), f"{c.ref or 0.0:g}"
    else:
        ref, named = _ref(c, traj)
    if ref is None:
        return None, f"{c.target}: the rubric gives no ref and the run has no ref_{c.target} column"
    keep = np.isfinite(x) & np.isfinite(ref)
    e, t = (x - ref)[keep], traj["t"][keep]
    if e.size == 0:
        return None, f"{c.target}: no values"
    if kind == "tracking_error":
        return tracking_error(c, e), f"the {c.metric} error of {c.target} against {named}"
    if kind == "settling_time":
        return settling_time(t, e, float(c.within)), f"the time from which {c.target} stays within {c.within:g} of " \
                                                    f"{named}"
    return float(np.max(np.abs(e))), (f"the largest |{c.target}|" if named == "0" else
                                      f"the largest |{c.target} - {named}|")


def _shown(v: float) -> str:
    return "never (still outside the band at the end)" if v == math.inf else f"{v:.6g}"


def incomplete(summary: dict, traj: dict[str, np.ndarray]) -> str | None:
    """Why a run that wrote results is not scored (it stopped before its last step), or None."""
    done, want = summary.get("steps_completed"), summary.get("steps_requested")
    if summary.get("status") != "completed" or done != want or len(traj.get("t", ())) != (done or 0) + 1:
        return f"the run did not complete: {done} of {want} steps ({summary.get('status')})"
    return None


def score(rubric: list[Criterion], summary: dict, traj: dict[str, np.ndarray]) -> list[Scored]:
    """Every criterion of the rubric for one run that wrote its results."""
    why = incomplete(summary, traj)
    if why is not None:
        return zero(rubric, why)
    out = []
    for c in rubric:
        value, what = measure(c, summary, traj)
        how, bound = c.bound
        need = f"needed {_WORDS[how]} {bound:g}"
        if value is None or math.isnan(value):
            out.append(Scored(c.label, 0.0, c.points, False, c.hidden, f"{what}: no value; {need}"))
            continue
        ok = _holds(value, how, bound)
        out.append(Scored(c.label, c.points if ok else 0.0, c.points, ok, c.hidden,
                          f"{what} is {_shown(value)}; {need}"))
    return out


def zero(rubric: list[Criterion], why: str) -> list[Scored]:
    """No points for any criterion, each saying why."""
    return [Scored(c.label, 0.0, c.points, False, c.hidden, why) for c in rubric]
