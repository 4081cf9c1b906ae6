"""`hilo run SPEC`: the closed loop of a spec, its results written as one folder."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import List, Optional

import typer

from hilo_cli.cli.common import LargeOption, SetOption, with_learned
from hilo_cli.errors import EXIT_RUN_FAILED

NAME = "run"


def command(spec: Path = typer.Argument(..., help="The spec file."),
            out: Optional[Path] = typer.Option(None, "--out", help="Results folder. Default: results/<name>/."),
            set_: Optional[List[str]] = SetOption,
            allow_large: bool = LargeOption,
            quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar and no summary line."),
            retrain: bool = typer.Option(False, "--retrain", help="Train the learned components even when their "
                                                                  "artefacts are up to date."),
            plots: bool = typer.Option(True, "--plots/--no-plots", help="Write plots/*.png."),
            checkpoint: float = typer.Option(30.0, "--checkpoint", min=0, metavar="SECONDS",
                                             help="Write the results so far every SECONDS of the loop (status "
                                                  "running), so a killed run keeps them; 0: only at the end.")) -> None:
    """Run the closed loop of a spec.

    Writes trajectory.csv, summary.json and plots/*.png to results/<name>/ (or --out): a new folder, or one
    that hilo wrote before (it holds .hilo-results), never another. Learned components are trained first,
    or reused from learning/ in that folder when their data and settings are unchanged. Ctrl-C or SIGTERM
    finishes the step under way and writes what was done (exit 130 or 143)."""
    from hilo_cli.loop.problem import load_problem
    from hilo_cli.output.folder import check_target
    from hilo_cli.output.results import write_results

    problem = load_problem(spec, set_ or [], allow_large)
    out_dir = out if out is not None else Path("results") / problem.spec.name
    check_target(out_dir)  # before the run: a folder hilo may not replace is refused at once
    if problem.spec.learned:
        problem = with_learned(problem, out_dir, quiet, retrain)

    def save(partial):
        write_results(problem, partial, out_dir, plots=False, more=_learned(problem, out_dir, False))

    kw = {"checkpoint": save, "checkpoint_every": checkpoint} if checkpoint > 0 else {}
    res = _loop(problem, quiet, kw)
    from hilo_cli.loop.compare import compare_with_teacher

    comparison = compare_with_teacher(problem, res) if res.steps else None
    summ = write_results(problem, res, out_dir, plots=plots, more=_learned(problem, out_dir, plots, comparison))
    if "plot_error" in summ:
        typer.echo(f"warning: the plots failed ({summ['plot_error']}); the data files are written", err=True)
    if res.status == "interrupted":
        typer.echo(f"interrupted: {res.message}; the finished steps are in {out_dir}", err=True)
        raise typer.Exit(128 + (res.stop_signal or 2))
    if not res.success:
        typer.echo(f"failed: {res.message or 'a solver step failed'}; results (marked failed) in {out_dir}",
                   err=True)
        from hilo_cli.output.explanations import failure_lines

        for line in failure_lines(summ):
            typer.echo(line, err=True)
        raise typer.Exit(EXIT_RUN_FAILED)
    if not quiet:
        _report(problem, res, summ, out_dir)


def _learned(problem, out_dir: Path, plots_too: bool, comparison=None):
    """What write_results adds for learned components: learning/<name>/, a learned law's comparison."""
    if not problem.trained:
        return None
    from hilo_cli.output.learning import write_learning

    def more(folder, summ):
        summ["learned"] = write_learning(folder, problem, problem.trained, plots_too)
        for name, t in problem.trained.items():  # a reused network keeps the ONNX file hilo train wrote
            exported = out_dir / "learning" / name / "model.onnx"
            if t.reused and exported.is_file():
                (folder / "learning" / name / "model.onnx").write_bytes(exported.read_bytes())
        if comparison is not None:
            summ["comparison"] = comparison
    return more


def _loop(problem, quiet: bool, kw: dict):
    """The closed loop, with a progress bar on a terminal's stderr (stdout stays for what a command prints as
    its result)."""
    from hilo_cli.loop.closed_loop import run_closed_loop

    if quiet or not sys.stderr.isatty():
        return run_closed_loop(problem, **kw)
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    with Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TimeRemainingColumn(), transient=True, console=Console(stderr=True)) as bar:
        task = bar.add_task(problem.spec.name, total=problem.spec.simulation.steps)
        return run_closed_loop(problem, on_step=lambda k, info: bar.advance(task), **kw)


def _report(problem, res, summ: dict, out_dir: Path) -> None:
    med = summ["solve_time_s"]["median"]
    timing = f", median solve {med * 1e3:.2f} ms" if med is not None else ""
    from hilo_cli.output.solver_mode import mode_words

    timing += mode_words(summ)  # the solver mode that ran, IPOPT's fallbacks
    typer.echo(f"{problem.spec.name}: {res.steps} steps, closed-loop cost {summ['closed_loop_cost']:.6g}, "
               f"max violation {summ['max_constraint_violation']:.3g}{timing} -> {out_dir}")
