"""What several commands share: the --set option and loading the problem of an lmpc spec."""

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


def lmpc_problem(spec: Path, sets: list[str], command: str, allow_large: bool = False):
    """The problem of a spec whose controller is linear MPC (what codegen and hil work on), within the generated
    solver's size limits."""
    from hilo_cli.control.generated import codegen_sizes
    from hilo_cli.loop.limits import check_sizes
    from hilo_cli.loop.problem import check_problem, load_problem

    problem = load_problem(spec, sets, allow_large)
    if problem.spec.controller is None or problem.spec.controller.type != "lmpc":
        raise SpecError(f"{command} needs an lmpc controller", problem.smap.locate(("controller",)),
                        "controller", hint="write controller: {type: lmpc, ...}")
    check_sizes(problem, allow_large, codegen_sizes(problem))
    check_problem(problem)
    return problem
