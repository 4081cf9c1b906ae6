"""`hilo validate SPEC...`: everything `hilo run` would refuse, found without running or compiling."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from hilo_cli.cli.common import LargeOption, SetOption, report
from hilo_cli.errors import EXIT_SPEC_ERROR, SpecError

NAME = "validate"


def command(specs: List[Path] = typer.Argument(..., help="Spec files to check."),
            set_: Optional[List[str]] = SetOption,
            allow_large: bool = LargeOption) -> None:
    """Check specs without running them.

    Checks syntax, types, names, equations, dimensions, data files, the simulation settings and the
    controller as a run sets it up (nothing is compiled); exit code 2 if any spec is wrong."""
    from hilo_cli.loop.problem import check_problem, load_problem

    bad = 0
    for spec in specs:
        try:
            p = load_problem(spec, set_ or [], allow_large)
            check_problem(p)
        except SpecError as e:  # report it and go on with the next spec
            report(e)
            bad += 1
            continue
        m = p.model
        typer.echo(f"{spec}: ok ({m.time}, {m.nx} states, {m.nz} algebraic, {m.nu} inputs, "
                   f"{m.np_} parameters" + (f", {p.spec.controller.type} controller" if p.spec.controller else "")
                   + ")")
    if bad:
        raise typer.Exit(EXIT_SPEC_ERROR)
