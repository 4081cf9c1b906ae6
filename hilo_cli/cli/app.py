"""The `hilo` command line: the typer app, its commands (one module each, imported here) and the one place
where errors become exit codes. Heavy modules (CasADi, matplotlib) are imported inside the commands that
need them, so that `hilo --help` stays fast.

Exit codes: 0 done; 1 the run failed (a solver, the plant, a board or the C toolchain; once the loop ran, its
results are written and marked failed);
2 the spec is wrong (nothing run or written); 3 internal error (a bug in hilo: one line, the traceback in a
file); 130 interrupted by Ctrl-C, 143 by SIGTERM (the finished steps are written).
"""

from __future__ import annotations

import datetime
import functools
import os
import signal
import sys
import tempfile
import traceback
import warnings

import typer

from hilo_cli.cli import codegen, estimate, grade, hil, linearize, run, schema, suite, sweep, train, validate
from hilo_cli.cli.common import report
from hilo_cli.errors import (
    EXIT_INTERNAL_ERROR,
    EXIT_INTERRUPTED,
    EXIT_RUN_FAILED,
    EXIT_TERMINATED,
    HiloError,
    Terminated,
)

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False, rich_markup_mode=None,
                  help="hilo: a declarative problem compiler for optimal control and estimation. "
                       "Write a spec (YAML or JSON); validate it, run it, read the results.")


def internal_error_report(err: BaseException) -> str:
    """Writes the traceback of an unexpected exception to a file; returns the file's path."""
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    path = os.path.join(tempfile.gettempdir(), f"hilo-internal-error-{stamp}-{os.getpid()}.txt")
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(f"hilo {' '.join(sys.argv[1:])}\n\n")
        fh.write("".join(traceback.format_exception(err)))
    return path


def guarded(command):
    """The one error handler of every command: a HiloError is printed and exits with its code, Ctrl-C before
    the loop exits 130, anything else is an internal error (exit 3, traceback in a file)."""
    @functools.wraps(command)
    def run_command(*args, **kwargs):
        try:
            with warnings.catch_warnings():
                # numpy's and scipy's warnings are not the user's to read (python -W shows them)
                if not sys.warnoptions:
                    warnings.simplefilter("ignore")
                return command(*args, **kwargs)
        except HiloError as e:
            report(e)
            raise typer.Exit(e.exit_code) from None
        except (typer.Exit, typer.Abort):
            raise
        except Terminated:
            typer.echo("terminated (SIGTERM) before results were written", err=True)
            raise typer.Exit(EXIT_TERMINATED) from None
        except KeyboardInterrupt:
            typer.echo("interrupted before the first step; nothing was written", err=True)
            raise typer.Exit(EXIT_INTERRUPTED) from None
        except OSError as e:  # the system refused a file or a folder: the user's to mend, not a bug
            what = f": {e.filename}" if e.filename else ""
            typer.echo(f"error: {e.strerror or e}{what}", err=True)
            raise typer.Exit(EXIT_RUN_FAILED) from None
        except Exception as e:  # noqa: BLE001 - the boundary: a bug in hilo, reported as one line
            where = internal_error_report(e)
            first = (str(e).strip().splitlines() or [""])[0][:200]
            typer.echo(f"internal error: {type(e).__name__}: {first}; details in {where} (please report it)",
                       err=True)
            raise typer.Exit(EXIT_INTERNAL_ERROR) from None
    return run_command


for module in (validate, train, run, estimate, linearize, codegen, hil, sweep, grade):
    app.command(module.NAME)(guarded(module.command))
suite_app = typer.Typer(no_args_is_help=True, help="Many specs against their golden results (CI regression).")
suite_app.command("run")(guarded(suite.run_command))
suite_app.command("update")(guarded(suite.update_command))
app.add_typer(suite_app, name=suite.NAME)
app.command("schema")(guarded(schema.schema_command))
app.command("docs")(guarded(schema.docs_command))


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


def _terminate(signum, frame):
    raise Terminated()


def main() -> None:
    # SIGTERM (what CI timeouts and `kill` send) is a Ctrl-C: before the loop it ends cleanly (143), during the
    # loop the loop finishes its step and writes what it did
    signal.signal(signal.SIGTERM, _terminate)
    try:
        app()
    except KeyboardInterrupt:  # Ctrl-C while typer parses the command line
        typer.echo("interrupted before the first step; nothing was written", err=True)
        sys.exit(EXIT_INTERRUPTED)
