"""`hilo hil SPEC --port URL | --emulate qemu|host`: hardware in the loop over a serial line."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from hilo_cli.cli.common import LargeOption, SetOption, embedded_problem
from hilo_cli.errors import EXIT_RUN_FAILED, SpecError

NAME = "hil"


def command(spec: Path = typer.Argument(..., help="The spec file (an lmpc or a learned controller)."),
            port: Optional[str] = typer.Option(None, "--port", help="pyserial URL of the board: a device "
                                               "(/dev/ttyACM0), a pty, socket://127.0.0.1:N, loop://."),
            emulate: Optional[str] = typer.Option(None, "--emulate", help="No hardware: 'qemu' (the firmware on "
                                                  "an emulated Cortex-M4F, MPS2 AN386) or 'host' (the host build "
                                                  "on a pty)."),
            out: Optional[Path] = typer.Option(None, "--out", help="Results folder. Default: results/<name>_hil/."),
            build: Optional[Path] = typer.Option(None, "--build", help="With --emulate: where to generate and "
                                                 "build the firmware (kept). Default: a temporary folder."),
            timeout: float = typer.Option(1.0, "--timeout", min=0.001, help="Seconds to wait for each answer."),
            retries: int = typer.Option(5, "--retries", min=0, help="Re-requests of a step before giving up."),
            plots: bool = typer.Option(True, "--plots/--no-plots", help="Write plots/*.png."),
            set_: Optional[List[str]] = SetOption,
            allow_large: bool = LargeOption) -> None:
    """Hardware in the loop: simulate the plant here, solve the MPC (or evaluate the learned law) on a board over
    a serial line.

    Writes the files of hilo run plus hil.json (link statistics, round trips, board ticks and instructions, and
    the comparison with the host's controller (the exact MPC, the law in CasADi) and with the host build of the
    same code) and plots/hil_vs_exact.png."""
    if (port is None) == (emulate is None):
        raise SpecError("give either --port URL or --emulate qemu|host")
    if emulate not in (None, "qemu", "host"):
        raise SpecError(f"--emulate is qemu or host, got '{emulate}'")
    problem, kind = embedded_problem(spec, set_ or [], "hilo hil", allow_large)
    out_dir = out if out is not None else Path("results") / f"{problem.spec.name}_hil"
    from hilo_cli.output.folder import check_target

    check_target(out_dir)  # before the board runs: a folder hilo may not replace is refused at once
    report = _run(problem, port, emulate, build, out_dir, timeout, retries, plots)
    r, res = report["report"], report["result"]
    ins = r["board_instructions"]
    section, ref_cost, _ = kind.HIL_REFERENCE
    exact, host = r[section], ref_cost.split("_")[0]
    typer.echo(f"{problem.spec.name} on {r['board']}: {res.steps} steps, closed-loop cost "
               f"{exact['closed_loop_cost']:.6g} ({host} {exact[ref_cost]:.6g}), "
               f"max |u - u_{host}| {exact['max_abs_u_difference']:.2g}, round trip median "
               f"{r['round_trip_ms']['median']:.2f} ms" + (f", {ins['median']:.0f} instructions per solve (median)"
                                                          if ins else "")
               + f", bad frames {r['link']['bad_frames']} -> {out_dir}")
    if not res.success:
        typer.echo(f"failed: {res.message or 'a board solve did not converge'}", err=True)
        raise typer.Exit(EXIT_RUN_FAILED)


def _run(problem, port, emulate, build, out_dir: Path, timeout: float, retries: int, plots: bool) -> dict:
    """The loop on the board at ``port``, or on an emulated one generated and built (in ``build``, else a
    temporary folder)."""
    import tempfile

    from hilo_cli.hil.boards import (
        INSTRUCTIONS_PER_TICK,
        HostBoard,
        QemuBoard,
        build_firmware,
        generate,
        need_emulator,
        open_port,
    )
    from hilo_cli.hil.link import Link
    from hilo_cli.hil.runner import run_hil

    if emulate is None:
        ser = open_port(port)
        try:
            return run_hil(problem, Link(ser, timeout, retries), out_dir, plots=plots, board=port)
        finally:
            ser.close()
    if emulate == "qemu":
        need_emulator()  # before building: a missing toolchain is named with its package, not by make
    with tempfile.TemporaryDirectory(prefix="hilo-board-") as tmp:
        folder = build if build is not None else Path(tmp)
        name = generate(problem, folder)
        board = QemuBoard(build_firmware(folder, name)) if emulate == "qemu" else HostBoard(folder, name)
        with board:
            ser = open_port(board.url)
            try:
                ipt = INSTRUCTIONS_PER_TICK if emulate == "qemu" else None
                return run_hil(problem, Link(ser, timeout, retries), out_dir, ipt, plots=plots,
                               board=f"emulated ({emulate})")
            finally:
                ser.close()
