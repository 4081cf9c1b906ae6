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


def _lmpc_problem(spec: Path, set_: list[str], command: str):
    from hilo_cli.problem import load_problem

    problem = load_problem(spec, set_)
    if problem.spec.controller is None or problem.spec.controller.type != "lmpc":
        raise SpecError(f"{command} needs an lmpc controller", problem.smap.locate(("controller",)),
                        "controller", hint="write controller: {type: lmpc, ...}")
    return problem


@app.command()
def codegen(spec: Path = typer.Argument(..., help="The spec file (an lmpc controller)."),
            out: Path = typer.Option(..., "--out", help="Folder for the generated sources."),
            method: Optional[str] = typer.Option(None, "--method", help="dual_active_set or fgm (default: the "
                                                 "spec's codegen.method)."),
            precision: Optional[str] = typer.Option(None, "--precision", help="single or double (default: the "
                                                    "spec's codegen.precision)."),
            outer: Optional[int] = typer.Option(None, "--outer", min=1, help="fgm: augmented-Lagrangian iterations."),
            inner: Optional[int] = typer.Option(None, "--inner", min=1, help="fgm: fast-gradient iterations per "
                                                "outer one."),
            set_: Optional[List[str]] = SetOption) -> None:
    """Generate a C99 solver (no heap, fixed iteration bound) for a spec's linear MPC.

    Writes <name>.h/.c (the solver), <name>_link.h/.c (the serial protocol), host_board.c, firmware/ (Cortex-M4F,
    MPS2 AN386), arduino/<name>/, a Makefile and a CMakeLists.txt. The options override the spec's codegen."""
    sets = list(set_ or [])
    for key, val in (("method", method), ("precision", precision), ("outer", outer), ("inner", inner)):
        if val is not None:
            sets.append(f"codegen.{key}={val}")
    try:
        problem = _lmpc_problem(spec, sets, "code generation")
        from hilo_cli.condensing import condense_controller

        qp = condense_controller(problem)
    except SpecError as e:
        _fail(e)
    from hilo_cli.c_project import c_name, render_project, settings_from_spec, write_project

    name = problem.spec.codegen.name or c_name(problem.spec.name)
    files = write_project(render_project(qp, name, str(spec), settings_from_spec(problem.spec.codegen)), out)
    typer.echo(f"wrote {len(files)} files to {out}: {name}.h, {name}.c ({problem.spec.codegen.method}, "
               f"{problem.spec.codegen.precision}); make -C {out} builds the host library, make firmware the M4F one")


@app.command()
def hil(spec: Path = typer.Argument(..., help="The spec file (an lmpc controller)."),
        port: Optional[str] = typer.Option(None, "--port", help="pyserial URL of the board: a device "
                                           "(/dev/ttyACM0), a pty, socket://127.0.0.1:N, loop://."),
        emulate: Optional[str] = typer.Option(None, "--emulate", help="No hardware: 'qemu' (the firmware on an "
                                              "emulated Cortex-M4F, MPS2 AN386) or 'host' (the host build on a pty)."),
        out: Optional[Path] = typer.Option(None, "--out", help="Results folder. Default: results/<name>_hil/."),
        build: Optional[Path] = typer.Option(None, "--build", help="With --emulate: where to generate and build "
                                             "the firmware (kept). Default: a temporary folder."),
        timeout: float = typer.Option(1.0, "--timeout", min=0.001, help="Seconds to wait for each answer."),
        retries: int = typer.Option(5, "--retries", min=0, help="Re-requests of a step before giving up."),
        plots: bool = typer.Option(True, "--plots/--no-plots", help="Write plots/*.png."),
        set_: Optional[List[str]] = SetOption) -> None:
    """Hardware in the loop: simulate the plant here, solve the MPC on a board over a serial line.

    Writes the files of hilo run plus hil.json (link statistics, round trips, board ticks and instructions, and
    the comparison with the exact MPC and with the host build of the same code) and plots/hil_vs_exact.png."""
    import tempfile

    if (port is None) == (emulate is None):
        _fail(SpecError("give either --port URL or --emulate qemu|host", None))
    if emulate not in (None, "qemu", "host"):
        _fail(SpecError(f"--emulate is qemu or host, got '{emulate}'", None))
    try:
        problem = _lmpc_problem(spec, set_ or [], "hilo hil")
    except SpecError as e:
        _fail(e)
    from hilo_cli.emulator import INSTRUCTIONS_PER_TICK, BoardError, HostBoard, QemuBoard, generate, open_port
    from hilo_cli.hil import run_hil
    from hilo_cli.serial_link import Link, LinkError

    out_dir = out if out is not None else Path("results") / f"{problem.spec.name}_hil"
    try:
        with tempfile.TemporaryDirectory(prefix="hilo-board-") as tmp:
            if emulate is None:
                ser = open_port(port)
                report = run_hil(problem, Link(ser, timeout, retries), out_dir, plots=plots, board=port)
                ser.close()
            else:
                folder = build if build is not None else Path(tmp)
                name = generate(problem, folder)
                board_cls = QemuBoard if emulate == "qemu" else HostBoard
                with board_cls(folder, name) as board:
                    ser = open_port(board.url)
                    ipt = INSTRUCTIONS_PER_TICK if emulate == "qemu" else None
                    report = run_hil(problem, Link(ser, timeout, retries), out_dir, ipt, plots=plots,
                                     board=f"emulated ({emulate})")
                    ser.close()
    except (LinkError, BoardError) as e:
        typer.echo(f"error: {e}", err=True)
        raise typer.Exit(EXIT_RUN_FAILED)
    r, res = report["report"], report["result"]
    ins = r["board_instructions"]
    typer.echo(f"{problem.spec.name} on {r['board']}: {res.steps} steps, closed-loop cost "
               f"{r['vs_exact_mpc']['closed_loop_cost']:.6g} (exact {r['vs_exact_mpc']['exact_closed_loop_cost']:.6g}), "
               f"max |u - u_exact| {r['vs_exact_mpc']['max_abs_u_difference']:.2g}, round trip median "
               f"{r['round_trip_ms']['median']:.2f} ms" + (f", {ins['median']:.0f} instructions per solve (median)"
                                                          if ins else "")
               + f", bad frames {r['link']['bad_frames']} -> {out_dir}")
    if not res.success:
        typer.echo(f"failed: {res.message or 'a board solve did not converge'}", err=True)
        raise typer.Exit(EXIT_RUN_FAILED)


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
