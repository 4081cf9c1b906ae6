"""The files of the folder `hilo codegen` emits (rendered here, written by codegen.write): the solver
(<name>.h/.c; or a learned law's forward pass, embedded/network.py), the serial protocol (<name>_link.h/.c),
a host board on standard input/output, a bare-metal Cortex-M4F firmware for the MPS2 AN386 board (startup
code, linker script, main), an Arduino sketch with copies of the same sources, a Makefile and a
CMakeLists.txt. Everything is rendered from templates/ with StrictUndefined and is deterministic."""

from __future__ import annotations

from hilo_cli.embedded.codegen import Settings, context, environment, render_solver


def ram_estimate(ctx: dict) -> int:
    """Static and stack bytes of the solver, roughly: the factor, the working set's columns of G, the rows'
    bounds and a few vectors for the active-set method (lateral car, float: 5,028 static + 1,656 of stack at
    -O2 on the M4F), a few vectors for fgm."""
    size = 4 if ctx["real"] == "float" else 8
    nv, nr = ctx["nv"], ctx["nv"] + ctx["m"]
    if "nr" not in ctx:
        return size * (6 * nv + 6 * ctx["m"])
    return size * (nv * nv + nr * nv + 12 * nv + 5 * nr + 2 * ctx["ntop"]) + 3 * nv + 16


def render_project(qp, name: str, source: str, settings: Settings) -> dict[str, str]:
    """Every file of the project of a condensed QP's solver by its path in the folder."""
    ctx = context(qp, name, source, settings)
    ctx["ram_estimate"] = ram_estimate(ctx)
    return project_files(ctx)


def render_law_project(net, name: str, source: str, precision: str) -> dict[str, str]:
    """Every file of the project of a learned law (embedded/network.py's LawNetwork): the same board project,
    firmware and protocol around the law's forward pass."""
    from hilo_cli.embedded.network import law_context

    return project_files(law_context(net, name, source, precision))


def project_files(ctx: dict) -> dict[str, str]:
    """The project around the solver or law of ``ctx`` (the context of its templates)."""
    name = ctx["name"]
    env = environment()
    solver = render_solver(env, ctx)
    solver[f"{name}_link.h"] = env.get_template("hilo_link.h.j2").render(**ctx)
    solver[f"{name}_link.c"] = env.get_template("hilo_link.c.j2").render(**ctx)
    files = dict(solver)
    files["host_board.c"] = env.get_template("host_board.c.j2").render(**ctx)
    files["Makefile"] = env.get_template("Makefile.j2").render(**ctx)
    files["CMakeLists.txt"] = env.get_template("CMakeLists.txt.j2").render(**ctx)
    for f in ("startup.c", "main.c", "mps2_an386.ld"):
        files[f"firmware/{f}"] = env.get_template(f"firmware/{f}.j2").render(**ctx)
    files[f"arduino/{name}/{name}.ino"] = env.get_template("arduino/sketch.ino.j2").render(**ctx)
    for f, text in solver.items():
        files[f"arduino/{name}/{f}"] = text
    return files
