"""`hilo estimate`: the spec's estimator over recorded data instead of a simulated plant. The log is a table
with a column t (rows the model's dt apart), one column per input of the model and one per measured output;
columns named like the states are the truth (from a simulation), against which the estimate's errors and NEES
are computed. Each row: update with its measurement, record the estimate, predict with its input."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hilo_cli.errors import HiloError, SpecError
from hilo_cli.estimation.consistency import nis, step_columns
from hilo_cli.load.data_files import GivenFile, read_given

SPACING = 1e-6  # t of consecutive rows may differ from dt by this share of dt (rounding)


@dataclass
class Log:
    """The recorded data: times, inputs, measurements and (when the file has them) the true states."""

    file: GivenFile
    t: np.ndarray
    U: np.ndarray  # rows x nu
    Y: np.ndarray  # rows x ny, the estimator's measurements in its order
    X: np.ndarray | None  # rows x nx, the truth
    ignored: list[str]  # columns that are none of these


@dataclass
class Replay:
    """The estimator's run over a log: per row the estimate and its standard deviations (after the update)."""

    names: list[str]  # what the estimator estimates: the states (and estimated parameters)
    est: np.ndarray  # rows done x len(names)
    std: np.ndarray
    extra: dict[str, np.ndarray] = field(default_factory=dict)  # nees, nis, pf_ess per row
    times: np.ndarray = field(default_factory=lambda: np.zeros(0))  # update + prediction, seconds
    setup_time: float = 0.0
    status: str = "completed"  # completed | estimator_failure | interrupted
    message: str = ""
    failures: int = 0  # rows whose estimator failed (an unsolved moving horizon window; its estimate kept)

    @property
    def rows(self) -> int:
        return len(self.est)


def _column(gf: GivenFile, name: str) -> int:
    return gf.table.columns.index(name)


def read_log(problem, estimator, given: Path) -> Log:
    """The log named on the command line, checked against the model and the estimator's measurements; every
    problem a SpecError at the file's line and column (or at --data for the path)."""
    m = problem.model
    gf = read_given(given, problem.path.parent, "--data")
    cols = gf.table.columns
    measured = list(estimator.sys.measurements)
    for name, what in [("t", "the time of each row")] + [(u, "an input of the model") for u in m.inputs] + \
            [(y, "a measured output") for y in measured]:
        if name not in cols:
            raise SpecError(f"no column '{name}' ({what}); the log has {', '.join(cols)}", gf.at(None, 0),
                            hint=f"the log needs the columns t, {', '.join(m.inputs + measured)} (inputs, then "
                                 "measured outputs)")
    truth = [s for s in m.states if s in cols]
    if truth and len(truth) < m.nx:
        lack = [s for s in m.states if s not in cols]
        raise SpecError(f"the log has columns for the states {', '.join(truth)} but not {', '.join(lack)}",
                        gf.at(None, 0), hint="give every state (the truth, e.g. from a simulation) or none")
    values = gf.table.values
    t = values[:, _column(gf, "t")]
    d = np.diff(t)
    bad = np.flatnonzero(np.abs(d - m.dt) > SPACING * m.dt)
    if len(bad):
        k = int(bad[0]) + 1
        raise SpecError(f"t goes from {t[k - 1]:g} to {t[k]:g} (a step of {d[k - 1]:g}); the rows are the "
                        f"model's dt = {m.dt:g} apart", gf.at(k, _column(gf, "t")),
                        hint="one row per sampling instant, in order")

    def pick(names: list[str]) -> np.ndarray:
        return values[:, [_column(gf, n) for n in names]].reshape(len(t), len(names))

    known = {"t", *m.inputs, *measured, *truth}
    return Log(gf, t, pick(m.inputs), pick(measured), pick(truth) if truth else None,
               [c for c in cols if c not in known])


def replay(problem, estimator, log: Log, setup_time: float = 0.0) -> Replay:
    """The estimator over the log's rows: at row k the update with y_k (the input held then: row k-1's, the
    model's rest input before the first), the estimate recorded, the prediction with u_k. An estimator that
    fails (its particles lost, a non-finite estimate) or Ctrl-C ends it; the rows done are kept."""
    names = list(getattr(estimator.sys, "names", None) or problem.model.states)
    est, std, times, extra = [], [], [], {}
    u_prev = problem.model.u_rest
    status, message, failures = "completed", "", 0
    try:
        for k, tk in enumerate(log.t):
            start = time.perf_counter()
            estimator.update(log.Y[k], u_prev, float(tk))
            spent = time.perf_counter() - start
            x = np.array(estimator.x, dtype=float)
            if not np.all(np.isfinite(x)):
                status, message = "estimator_failure", f"the estimate is not finite at t = {tk:g} (row {k + 1})"
                break
            failures += 0 if getattr(estimator, "success", True) else 1
            row = step_columns(estimator, log.X[k]) if log.X is not None else {"nis": nis(estimator)}
            if hasattr(estimator, "ess"):
                row["pf_ess"] = estimator.ess
            for key, val in row.items():
                if val is not None:
                    extra.setdefault(key, []).append(float(val))
            est.append(x)
            std.append(np.sqrt(np.maximum(np.diag(np.atleast_2d(estimator.P)), 0.0)))
            start = time.perf_counter()
            estimator.predict(log.U[k], float(tk))
            times.append(spent + time.perf_counter() - start)
            u_prev = log.U[k]
    except HiloError as e:  # the particle filter lost its particles
        status, message = "estimator_failure", f"{e} (row {len(est) + 1})"
    except KeyboardInterrupt:
        status, message = "interrupted", f"stopped by the user after {len(est)} of {len(log.t)} rows"
    n = len(est)
    return Replay(names, np.array(est).reshape(n, len(names)), np.array(std).reshape(n, len(names)),
                  {k: np.array(v[:n]) for k, v in extra.items()}, np.array(times[:n]), setup_time, status, message,
                  failures)
