"""`hilo codegen SPEC --out DIR`: the C99 solver of a spec's linear MPC, with the board project around it."""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import List, Optional

import typer

from hilo_cli.cli.common import LargeOption, SetOption, lmpc_problem

NAME = "codegen"


def command(spec: Path = typer.Argument(..., help="The spec file (an lmpc controller)."),
            out: Path = typer.Option(..., "--out", help="Folder for the generated sources."),
            method: Optional[str] = typer.Option(None, "--method", help="dual_active_set or fgm (default: the "
                                                 "spec's codegen.method)."),
            precision: Optional[str] = typer.Option(None, "--precision", help="single or double (default: the "
                                                    "spec's codegen.precision)."),
            outer: Optional[int] = typer.Option(None, "--outer", min=1, help="fgm: augmented-Lagrangian "
                                                "iterations."),
            inner: Optional[int] = typer.Option(None, "--inner", min=1, help="fgm: fast-gradient iterations per "
                                                "outer one."),
            set_: Optional[List[str]] = SetOption,
            allow_large: bool = LargeOption) -> None:
    """Generate a C99 solver (no heap, fixed iteration bound) for a spec's linear MPC.

    Writes <name>.h/.c (the solver), <name>_link.h/.c (the serial protocol), host_board.c, firmware/ (Cortex-M4F,
    MPS2 AN386), arduino/<name>/, a Makefile and a CMakeLists.txt. The options override the spec's codegen.
    The files depend on the spec's content only, not on where it lies."""
    from hilo_cli.control.condensing import condense_controller
    from hilo_cli.embedded.c_project import render_project
    from hilo_cli.embedded.codegen import Settings, earlier_output, solver_name, source_text, write
    from hilo_cli.output.folder import check_target, publish, staging

    sets = list(set_ or [])
    for key, val in (("method", method), ("precision", precision), ("outer", outer), ("inner", inner)):
        if val is not None:
            sets.append(f"codegen.{key}={val}")
    problem = lmpc_problem(spec, sets, "code generation", allow_large)
    name = solver_name(problem.spec)
    files = render_project(condense_controller(problem), name, source_text(problem.spec.name, problem.sha256),
                           Settings.from_spec(problem.spec.codegen))
    folder = check_target(out, earlier=lambda d: earlier_output(d, files))
    tmp = staging(folder)
    try:
        write(files, tmp)
        publish(tmp, folder)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    typer.echo(f"wrote {len(files)} files to {out}: {name}.h, {name}.c ({problem.spec.codegen.method}, "
               f"{problem.spec.codegen.precision}); make -C {out} builds the host library, make firmware the M4F one")
