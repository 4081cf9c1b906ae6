"""`hilo estimate SPEC --data LOG`: the spec's estimator over recorded data, its results written as one folder."""

from __future__ import annotations

import time
from pathlib import Path
from typing import List, Optional

import typer

from hilo_cli.cli.common import LargeOption, SetOption, trained
from hilo_cli.errors import EXIT_INTERRUPTED, EXIT_RUN_FAILED, SpecError

NAME = "estimate"


def command(spec: Path = typer.Argument(..., help="The spec file; its estimator: section is run."),
            data: Path = typer.Option(..., "--data", metavar="LOG", help="The recorded data: a CSV file (or NPZ) "
                                      "with a header row: t, one column per input of the model, one per "
                                      "measured output; columns named like the states are the truth. It lies in "
                                      "the spec's folder or below."),
            out: Optional[Path] = typer.Option(None, "--out", help="Results folder. Default: "
                                                                   "results/<name>-estimate/."),
            set_: Optional[List[str]] = SetOption,
            allow_large: bool = LargeOption,
            no_plots: bool = typer.Option(False, "--no-plots", help="Skip plots/estimates.png."),
            quiet: bool = typer.Option(False, "--quiet", "-q", help="No summary line.")) -> None:
    """Run the spec's estimator over recorded data.

    At each row of LOG (rows the model's dt apart): update with its measurements, record the estimate,
    predict with its inputs. Writes estimates.csv, summary.json and plots/estimates.png to
    results/<name>-estimate/ (or --out), a folder hilo wrote or a new one. With the true states in LOG,
    summary.json has the estimate's RMS error and NEES; NIS for the Kalman filters and MHE either way."""
    from hilo_cli.loop.estimate import build_estimator
    from hilo_cli.loop.problem import load_problem
    from hilo_cli.loop.replay import read_log, replay
    from hilo_cli.output.estimates import write_estimates
    from hilo_cli.output.folder import check_target

    problem = load_problem(spec, set_ or [], allow_large)
    if problem.spec.estimator is None:
        raise SpecError("hilo estimate needs an estimator section", problem.smap.locate(("estimator",)),
                        "estimator", hint="add estimator: {type: ekf, ...} (docs/estimation.md)")
    out_dir = out if out is not None else Path("results") / f"{problem.spec.name}-estimate"
    check_target(out_dir)  # before anything runs: a folder hilo may not replace is refused at once
    problem = trained(problem)
    start = time.perf_counter()
    estimator = build_estimator(problem)
    setup = time.perf_counter() - start
    log = read_log(problem, estimator, data)
    rep = replay(problem, estimator, log, setup)
    measured = list(estimator.sys.measurements)
    summ = write_estimates(problem, log, rep, out_dir, measured, plots=not no_plots)
    if rep.status == "interrupted":
        typer.echo(f"interrupted: {rep.message}; the rows done are in {out_dir}", err=True)
        raise typer.Exit(EXIT_INTERRUPTED)
    if rep.status != "completed":
        typer.echo(f"failed: {rep.message}; the rows done are in {out_dir}", err=True)
        raise typer.Exit(EXIT_RUN_FAILED)
    if rep.failures:
        typer.echo(f"failed: the estimator failed at {rep.failures} of {rep.rows} rows (a moving horizon window "
                   f"not solved; its estimate kept); results in {out_dir}", err=True)
        raise typer.Exit(EXIT_RUN_FAILED)
    if not quiet:
        typer.echo(_line(problem, summ, out_dir))


def _line(problem, summ: dict, out_dir: Path) -> str:
    s = summ["estimation"]
    parts = [f"{problem.spec.name}: {summ['rows_estimated']} rows with {s['type']}"]
    if s.get("rms_error"):
        parts.append("rms error " + ", ".join(f"{k} {v:.3g}" for k, v in s["rms_error"].items() if v is not None))
    for key in ("nees", "nis"):
        band = s.get(key)
        if band and band["average"] is not None:
            parts.append(f"{key.upper()} {band['average']:.3g} (95%: {band['lower_95']:.3g}..{band['upper_95']:.3g})")
    med = s["time_per_step_s"]["median"]
    if med is not None:
        parts.append(f"median step {med * 1e6:.1f} us")
    return ", ".join(parts) + f" -> {out_dir}"
