"""The `hilo` command line. Heavy modules (CasADi, matplotlib) are imported inside the commands that need
them, so that `hilo --help` stays fast."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import List, Optional

import typer

from hilo_cli.errors import SpecError

EXIT_SPEC_ERROR = 2
EXIT_RUN_FAILED = 1
EXIT_INTERRUPTED = 130

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False, rich_markup_mode=None,
                  help="hilo: a declarative problem compiler for optimal control and estimation. "
                       "Write a spec (YAML or JSON); validate it, run it, read the results.")

SetOption = typer.Option(None, "--set", metavar="KEY=VALUE",
                         help="Override a spec value, e.g. --set controller.horizon=30 (repeatable).")


def _fail(err: SpecError) -> None:
    typer.echo(f"error: {err.format()}", err=True)
    raise typer.Exit(EXIT_SPEC_ERROR)


@app.command()
def validate(specs: List[Path] = typer.Argument(..., help="Spec files to check."),
             set_: Optional[List[str]] = SetOption) -> None:
    """Check specs without running them.

    Checks syntax, types, names, equations and dimensions; exit code 2 if any spec is wrong."""
    from hilo_cli.problem import load_problem

    bad = 0
    for spec in specs:
        try:
            p = load_problem(spec, set_ or [])
        except SpecError as e:
            typer.echo(f"error: {e.format()}", err=True)
            bad += 1
            continue
        try:
            from hilo_cli.controllers import check_controller

            check_controller(p)
        except SpecError as e:
            typer.echo(f"error: {e.format()}", err=True)
            bad += 1
            continue
        m = p.model
        typer.echo(f"{spec}: ok ({m.time}, {m.nx} states, {m.nz} algebraic, {m.nu} inputs, "
                   f"{m.np_} parameters" + (f", {p.spec.controller.type} controller" if p.spec.controller else "")
                   + ")")
    if bad:
        raise typer.Exit(EXIT_SPEC_ERROR)


@app.command()
def run(spec: Path = typer.Argument(..., help="The spec file."),
        out: Optional[Path] = typer.Option(None, "--out", help="Results folder. Default: results/<name>/."),
        set_: Optional[List[str]] = SetOption,
        quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar and no summary line."),
        plots: bool = typer.Option(True, "--plots/--no-plots", help="Write plots/*.png.")) -> None:
    """Run the closed loop of a spec.

    Writes trajectory.csv, summary.json and plots/*.png to results/<name>/ (or --out)."""
    from hilo_cli.problem import load_problem

    try:
        problem = load_problem(spec, set_ or [])
    except SpecError as e:
        _fail(e)
    from hilo_cli.closed_loop import run_closed_loop
    from hilo_cli.results import write_results

    out_dir = out if out is not None else Path("results") / problem.spec.name
    steps = problem.spec.simulation.steps
    show = not quiet and sys.stderr.isatty()
    if show:
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        with Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                      TimeRemainingColumn(), transient=True) as bar:
            task = bar.add_task(problem.spec.name, total=steps)
            res = run_closed_loop(problem, on_step=lambda k, info: bar.advance(task))
    else:
        res = run_closed_loop(problem)
    summ = write_results(problem, res, out_dir, plots=plots)
    if res.status == "interrupted":
        typer.echo(f"interrupted: {res.message}; the finished steps are in {out_dir}", err=True)
        raise typer.Exit(EXIT_INTERRUPTED)
    if not res.success:
        typer.echo(f"failed: {res.message or 'a solver step failed'}; results (marked failed) in {out_dir}",
                   err=True)
        raise typer.Exit(EXIT_RUN_FAILED)
    if not quiet:
        med = summ["solve_time_s"]["median"]
        timing = f", median solve {med * 1e3:.2f} ms" if med is not None else ""
        typer.echo(f"{problem.spec.name}: {res.steps} steps, closed-loop cost {summ['closed_loop_cost']:.6g}, "
                   f"max violation {summ['max_constraint_violation']:.3g}{timing} -> {out_dir}")


@app.command()
def linearize(spec: Path = typer.Argument(..., help="The spec file."),
              at: Optional[List[str]] = typer.Option(None, "--at", metavar="NAME=VALUE",
                                                     help="Value of a state, input or algebraic variable "
                                                          "(default: x0, z0 and zero inputs)."),
              equilibrium: bool = typer.Option(False, "--equilibrium",
                                               help="Solve for the states of an equilibrium at the given inputs, "
                                                    "starting from the given states."),
              discrete: bool = typer.Option(False, "--discrete", help="Zero-order-hold discretization at dt."),
              set_: Optional[List[str]] = SetOption) -> None:
    """Print the linearized model (A, B, C, D) as JSON."""
    import json

    import numpy as np

    from hilo_cli.errors import Location
    from hilo_cli.linearization import equilibrium as find_eq
    from hilo_cli.linearization import linearize as lin
    from hilo_cli.linearization import zero_order_hold
    from hilo_cli.problem import load_problem

    try:
        problem = load_problem(spec, set_ or [])
        m = problem.model
        x, z, u = m.x0.copy(), m.z0.copy(), np.clip(np.zeros(m.nu), *m.bounds["u"])
        for item in at or []:
            name, _, val = item.partition("=")
            try:
                v = float(val)
            except ValueError:
                raise SpecError(f"'{val}' is not a number", Location(f"--at {item}")) from None
            for names, arr in ((m.states, x), (m.algebraic, z), (m.inputs, u)):
                if name in names:
                    arr[names.index(name)] = v
                    break
            else:
                raise SpecError(f"'{name}' is not a state, input or algebraic variable", Location(f"--at {item}"))
        if equilibrium:
            try:
                x = find_eq(m, u, x, z)
            except ValueError as e:
                raise SpecError(str(e), Location(str(spec))) from None
    except SpecError as e:
        _fail(e)
    res = lin(m, x, u, z)
    kind = m.time
    if discrete and m.time == "continuous":
        res["A"], res["B"] = zero_order_hold(res["A"], res["B"], m.dt)
        kind = "discrete"
    out = {"time": kind, "dt": m.dt, "states": m.states, "inputs": m.inputs,
           "outputs": m.outputs or m.states, "x": x.tolist(), "u": u.tolist()}
    out.update({k: np.asarray(res[k]).tolist() for k in ("A", "B", "C", "D")})
    typer.echo(json.dumps(out, indent=2))


@app.command()
def codegen(spec: Path = typer.Argument(..., help="The spec file (an lmpc controller)."),
            out: Path = typer.Option(..., "--out", help="Folder for the generated sources."),
            precision: str = typer.Option("double", "--precision", help="double or single."),
            outer: int = typer.Option(2, "--outer", min=1, help="Augmented-Lagrangian iterations."),
            inner: int = typer.Option(10, "--inner", min=1, help="Fast-gradient iterations per outer one."),
            set_: Optional[List[str]] = SetOption) -> None:
    """Generate a C99 solver (no heap, fixed iterations) for a spec's linear MPC.

    Writes <name>.h and <name>.c: augmented Lagrangian with Nesterov's fast gradient method."""
    from hilo_cli.errors import Location
    from hilo_cli.problem import load_problem

    try:
        problem = load_problem(spec, set_ or [])
        if problem.spec.controller is None or problem.spec.controller.type != "lmpc":
            raise SpecError("code generation needs an lmpc controller", problem.smap.locate(("controller",)),
                            "controller", hint="write controller: {type: lmpc, ...}")
        if precision not in ("double", "single"):
            raise SpecError(f"precision is double or single, got '{precision}'", Location(f"--precision {precision}"))
        from hilo_cli.condensing import condense_controller

        qp = condense_controller(problem)
    except SpecError as e:
        _fail(e)
    from hilo_cli.codegen import FgmSettings, render, write

    name = "".join(c if c.isalnum() else "_" for c in problem.spec.name).lower()
    files = write(render(qp, name, str(spec), precision, FgmSettings(outer, inner)), out)
    typer.echo("wrote " + ", ".join(str(f) for f in files))


@app.command()
def schema(out: Path = typer.Option(Path("schemas/hilo.schema.json"), "--out", help="Where to write it.")) -> None:
    """Write the JSON Schema of specs.

    Editors use it for completion and hover help."""
    from hilo_cli.reference import json_schema

    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json_schema(), encoding="utf-8")
    typer.echo(f"wrote {out}")


@app.command()
def docs(out: Path = typer.Option(Path("docs/spec-reference.md"), "--out", help="Where to write it.")) -> None:
    """Write the spec reference (Markdown).

    Generated from the field descriptions of the spec models."""
    from hilo_cli.reference import markdown_reference

    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(markdown_reference(), encoding="utf-8")
    typer.echo(f"wrote {out}")


@app.callback(invoke_without_command=True)
def _root(ctx: typer.Context,
          version: bool = typer.Option(False, "--version", help="Print the version and exit.")) -> None:
    if version:
        from hilo_cli import __version__

        typer.echo(f"hilo {__version__}")
        raise typer.Exit(0)
    if ctx.invoked_subcommand is None:
        typer.echo(ctx.get_help())
        raise typer.Exit(0)


def main() -> None:
    try:
        app()
    except KeyboardInterrupt:
        typer.echo("interrupted before the first step; nothing was written", err=True)
        sys.exit(EXIT_INTERRUPTED)
