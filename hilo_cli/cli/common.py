"""What several commands share: the --set option and loading the problem of a spec with generated C."""

from __future__ import annotations

from pathlib import Path

import typer

from hilo_cli.errors import HiloError, SpecError

SetOption = typer.Option(None, "--set", metavar="KEY=VALUE",
                         help="Override a spec value, e.g. --set controller.horizon=30 (repeatable).")
LargeOption = typer.Option(False, "--allow-large", help="Set up problems beyond hilo's size limits "
                                                        "(docs/security.md).")


def report(err: HiloError) -> None:
    """A user's error on stderr: one line per problem, each starting with 'error: '."""
    for line in err.format().splitlines() or [type(err).__name__]:
        typer.echo(f"error: {line}", err=True)


def embedded_problem(spec: Path, sets: list[str], command: str, allow_large: bool = False):
    """The problem of a spec whose controller has generated C (linear MPC, a learned law: what codegen and hil
    work on), within the generated code's size limits, checked for it; and the kind that generates it."""
    from hilo_cli.control.base import generated_kind
    from hilo_cli.loop.limits import check_sizes
    from hilo_cli.loop.problem import check_problem, load_problem

    problem = trained(load_problem(spec, sets, allow_large))
    c = problem.spec.controller
    kind = None if c is None else generated_kind(c)
    if kind is None:
        raise SpecError(f"{command} needs an lmpc controller or a learned one", problem.smap.locate(("controller",)),
                        "controller", hint="write controller: {type: lmpc, ...} or {type: learned, law: ...}")
    check_sizes(problem, allow_large, kind.sizes(problem))
    check_problem(problem)
    kind.check(problem)
    return problem, kind


def trained(problem):
    """The problem with its learned components trained, or reused from results/<name>/ (where `hilo train` and
    `hilo run` put them): what linearize, codegen and hil build on, never the stand-ins of validate."""
    if not problem.spec.learned:
        return problem
    return with_learned(problem, Path("results") / problem.spec.name, quiet=False)


def with_learned(problem, out_dir: Path, quiet: bool, retrain: bool = False):
    """The problem with its learned components trained, or reused from ``out_dir`` (a results folder hilo
    wrote before), with a progress bar on a terminal and one line per component otherwise."""
    import sys

    from hilo_cli.loop.learned import prepare
    from hilo_cli.loop.problem import with_trained
    from hilo_cli.output.folder import MARKER

    previous = out_dir if (out_dir / MARKER).is_file() else None
    if sys.stderr.isatty() and not quiet:
        trained = _with_bar(problem, previous, retrain)
    else:
        def event(name, what, info):
            if quiet:
                return
            if what == "reuse":
                typer.echo(f"{name}: reused (its data and settings are unchanged)", err=True)
            elif what == "train":
                typer.echo(f"{name}: training ({info['why']})", err=True)
        trained = prepare(problem, previous, event, retrain)
    if not quiet:
        for name, t in trained.items():
            if not t.reused:
                rmse = ", ".join(f"{k} {v:.3g}" for k, v in t.card.get("rmse", {}).items())
                typer.echo(f"{name}: trained in {t.card.get('seconds', 0):.1f} s; rmse on {t.card.get('rmse_on')} "
                           f"data: {rmse}", err=True)
    return with_trained(problem, trained)


def _with_bar(problem, previous, retrain: bool):
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from hilo_cli.loop.learned import prepare

    with Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("{task.fields[loss]}"), TimeElapsedColumn(), transient=True,
                  console=Console(stderr=True)) as bar:
        tasks = {}

        def event(name, what, info):
            if what == "train":
                tasks[name] = bar.add_task(f"train {name}", total=info.get("epochs") or 1, loss="")
            elif what == "epoch":
                val = info["validation"]
                loss = f"train {info['train']:.3g}" + (f"  validation {val:.3g}" if val is not None else "")
                bar.update(tasks[name], completed=info["epoch"] + 1, loss=loss)
            elif what == "done" and name in tasks:
                bar.update(tasks[name], completed=bar.tasks[tasks[name]].total)
        return prepare(problem, previous, event, retrain)
