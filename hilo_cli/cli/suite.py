"""`hilo suite run|update TARGETS...`: many specs held against their golden results (CI regression)."""

from __future__ import annotations

import shutil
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


def _check_paths(work: Path, junit: Path | None, report: Path | None) -> None:
    """The output paths, before anything runs."""
    from hilo_cli.errors import SpecError

    if work.exists() and not work.is_dir():
        raise SpecError(f"--work {work}: a file, not a folder", hint="name a folder (it is created)")
    if junit is not None and (junit.is_dir() or not junit.parent.is_dir()):
        raise SpecError(f"--junit {junit}: " + ("a folder" if junit.is_dir() else f"no folder {junit.parent}"),
                        hint="name a file in an existing folder")
    if report is not None and report.exists():
        index = report / "index.html"
        if not report.is_dir() or any(p.name != "index.html" for p in report.iterdir()) or \
                (index.is_file() and "<title>hilo suite</title>" not in index.read_text(errors="replace")[:2000]):
            raise SpecError(f"--report {report}: not a report folder hilo wrote", hint="name a new folder")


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
        elif o.summary.get("status") != "completed":  # stopped (a run that goes on past failed steps is a result)
            out.append((item.name, "fail", f"the run failed ({o.summary.get('status')}): "
                        f"{o.summary.get('message') or 'a solver step failed'}", o.seconds))
        else:
            try:
                v = compare(o.table, deterministic(o.summary), item.golden, item.tolerance, default)
            except (OSError, ValueError, TypeError, AttributeError, KeyError) as e:  # a golden edited by hand
                out.append((item.name, "fail", f"the golden in {item.golden} is unreadable ({type(e).__name__}: "
                            f"{str(e)[:200]}); hilo suite update writes it again", o.seconds))
                continue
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
    _check_paths(work, junit, report)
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

    _check_paths(work, None, None)
    items, _, outcomes, seconds = _outcomes(targets, jobs, dask, work, False)
    errors = 0
    for item, o in zip(items, outcomes):
        if o.kind == "ran" and o.summary.get("status") == "completed":
            try:
                typer.echo(f"{item.name}: {write_golden(item.golden, o.table, o.summary)}")
            except (ValueError, TypeError, AttributeError, KeyError, UnicodeDecodeError):  # an unreadable old one
                shutil.rmtree(item.golden, ignore_errors=True)
                typer.echo(f"{item.name}: {write_golden(item.golden, o.table, o.summary)} (the old one was unreadable)")
        else:
            errors += 1
            why = f"the run failed: {o.summary.get('message')}" if o.kind == "ran" else \
                f"{o.kind.replace('_', ' ')}: {o.message}"
            typer.echo(f"{item.name}: not written, the golden kept ({why})")
    typer.echo(f"{len(items)} specs, {len(items) - errors} goldens written in {seconds:.1f} s")
    raise typer.Exit(2 if errors else 0)
