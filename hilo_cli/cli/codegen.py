"""`hilo codegen SPEC --out DIR`: the C99 solver of a spec's linear MPC, or the forward pass of its learned law,
with the board project around it."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from hilo_cli.cli.common import LargeOption, SetOption, embedded_problem

NAME = "codegen"


def command(spec: Path = typer.Argument(..., help="The spec file (an lmpc or a learned controller)."),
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
    """Generate a C99 solver (no heap, fixed iteration bound) for a spec's linear MPC, or the forward pass of its
    learned law (controller type learned: a network trained by hilo).

    Writes <name>.h/.c (the solver or the law), <name>_link.h/.c (the serial protocol), host_board.c, firmware/
    (Cortex-M4F, MPS2 AN386), arduino/<name>/, a Makefile and a CMakeLists.txt. The options override the spec's
    codegen (a law takes --precision only). The files depend on the spec's content only, not on where it lies."""
    from hilo_cli.embedded.codegen import earlier_output, write
    from hilo_cli.output.folder import check_target, staged

    sets = list(set_ or [])
    for key, val in (("method", method), ("precision", precision), ("outer", outer), ("inner", inner)):
        if val is not None:
            sets.append(f"codegen.{key}={val}")
    problem, kind = embedded_problem(spec, sets, "code generation", allow_large)
    name, files, what = kind.project(problem)
    folder = check_target(out, earlier=lambda d: earlier_output(d, files))
    with staged(folder) as tmp:
        write(files, tmp)
    typer.echo(f"wrote {len(files)} files to {out}: {name}.h, {name}.c ({what}); make -C {out} builds the host "
               "library, make firmware the M4F one")
