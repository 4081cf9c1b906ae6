"""`hilo suite run|update TARGETS...`: many specs held against their golden results (CI regression)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import List, Optional

import typer

NAME = "suite"

Targets = typer.Argument(..., help="Spec files, folders of specs, suite.yaml files (specs with overrides and "
                                   "tolerances) or glob patterns.")
Jobs = typer.Option(1, "-j", "--jobs", min=1, max=256, help="Specs run at once, each in a process of its own.")
Dask = typer.Option(None, "--dask", metavar="ADDRESS", help="Run on the Dask distributed cluster whose scheduler "
                                                            "is at ADDRESS (e.g. tcp://host:8786) instead.")
Work = typer.Option(Path(".hilo-suite"), "--work", help="Where each spec's run writes its results (learned "
                                                        "components are reused from there). Default: .hilo-suite/.")


def _outcomes(targets, jobs, dask, work, quiet):
    from hilo_cli.suites.collect import collect
    from hilo_cli.suites.engine import run_dask, run_local

    items, tol = collect(targets, work)
    work.mkdir(parents=True, exist_ok=True)
    begun = time.perf_counter()
    outcomes = run_dask(items, dask) if dask else run_local(items, jobs)
    return items, tol, outcomes, time.perf_counter() - begun


def verdicts(items, tol, outcomes) -> list[tuple]:
    """(name, 'pass' | 'fail' | 'error', message, seconds) per item."""
    from hilo_cli.suites.golden import Tolerance, compare, deterministic

    default = Tolerance(tol.atol if tol.atol is not None else 1e-8, tol.rtol if tol.rtol is not None else 1e-6)
    out = []
    for item, o in zip(items, outcomes):
        if o.kind == "spec_error":
            out.append((item.name, "error", o.message, o.seconds))
        elif o.kind != "ran":
            out.append((item.name, "fail", f"{o.kind.replace('_', ' ')}: {o.message}", o.seconds))
        else:
            v = compare(o.table, deterministic(o.summary), item.golden, item.tolerance, default)
            out.append((item.name, "pass" if v.ok else "fail", v.message, o.seconds))
    return out


def run_command(targets: List[str] = Targets, jobs: int = Jobs, dask: Optional[str] = Dask, work: Path = Work,
                junit: Optional[Path] = typer.Option(None, "--junit", metavar="FILE", help="Write JUnit XML."),
                report: Optional[Path] = typer.Option(None, "--report", metavar="DIR",
                                                      help="Write an HTML report (offline: no CDN)."),
                quiet: bool = typer.Option(False, "--quiet", "-q", help="Only the total line.")) -> None:
    """Run specs and compare each with its golden results.

    One line per spec: PASS, FAIL (the worst column and step) or ERROR (the spec error), then the total. Exit
    0: all pass; 1: a regression or a failed run; 2: a spec error."""
    items, tol, outcomes, seconds = _outcomes(targets, jobs, dask, work, quiet)
    results = verdicts(items, tol, outcomes)
    for name, verdict, message, secs in results:
        if not quiet or verdict != "pass":
            typer.echo(f"{verdict.upper():5} {name} ({secs:.1f} s){': ' + message if message else ''}")
    counts = {v: sum(1 for r in results if r[1] == v) for v in ("pass", "fail", "error")}
    typer.echo(f"{len(results)} specs: {counts['pass']} passed, {counts['fail']} failed, {counts['error']} "
               f"with spec errors in {seconds:.1f} s")
    if junit is not None:
        from hilo_cli.suites.junit import write_junit

        write_junit(junit, results, seconds)
    if report is not None:
        from hilo_cli.suites.report import write_report

        write_report(report, items, outcomes, results)
    raise typer.Exit(2 if counts["error"] else 1 if counts["fail"] else 0)


def update_command(targets: List[str] = Targets, jobs: int = Jobs, dask: Optional[str] = Dask,
                   work: Path = Work) -> None:
    """Run specs and write their golden results (<spec>.golden/), saying what changed.

    Specs with errors keep their goldens (exit 2)."""
    from hilo_cli.suites.golden import write_golden

    items, _, outcomes, seconds = _outcomes(targets, jobs, dask, work, False)
    errors = 0
    for item, o in zip(items, outcomes):
        if o.kind == "ran":
            typer.echo(f"{item.name}: {write_golden(item.golden, o.table, o.summary)}")
        else:
            errors += 1
            typer.echo(f"{item.name}: not written ({o.kind.replace('_', ' ')}: {o.message})")
    typer.echo(f"{len(items)} specs, {len(items) - errors} goldens written in {seconds:.1f} s")
    raise typer.Exit(2 if errors else 0)
