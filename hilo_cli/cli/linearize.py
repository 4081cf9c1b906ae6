"""`hilo linearize SPEC`: the model's Jacobians (A, B, C, D) at a point or an equilibrium, as JSON."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from hilo_cli.cli.common import LargeOption, SetOption
from hilo_cli.errors import Location, SpecError, suggest

NAME = "linearize"


def command(spec: Path = typer.Argument(..., help="The spec file."),
            at: Optional[List[str]] = typer.Option(None, "--at", metavar="NAME=VALUE",
                                                   help="Value of a state, input or algebraic variable "
                                                        "(default: x0, z0 and zero inputs)."),
            equilibrium: bool = typer.Option(False, "--equilibrium",
                                             help="Solve for the states of an equilibrium at the given inputs, "
                                                  "starting from the given states."),
            discrete: bool = typer.Option(False, "--discrete", help="Zero-order-hold discretization at dt."),
            set_: Optional[List[str]] = SetOption,
            allow_large: bool = LargeOption) -> None:
    """Print the linearized model (A, B, C, D) as JSON."""
    import json

    import numpy as np

    from hilo_cli.cli.common import trained
    from hilo_cli.loop.problem import load_problem
    from hilo_cli.model.linearization import equilibrium as find_eq
    from hilo_cli.model.linearization import linearize as lin
    from hilo_cli.model.linearization import zero_order_hold

    m = trained(load_problem(spec, set_ or [], allow_large)).model
    x, z, u = point(m, at or [])
    if equilibrium:
        try:
            x = find_eq(m, u, x, z)
        except ValueError as e:
            raise SpecError(str(e), Location(str(spec)), hint="give the full point with --at") from None
    res = lin(m, x, u, z)
    kind = m.time
    if discrete and m.time == "continuous":
        res["A"], res["B"] = zero_order_hold(res["A"], res["B"], m.dt)
        kind = "discrete"
    out = {"time": kind, "dt": m.dt, "states": m.states, "inputs": m.inputs,
           "outputs": m.outputs or m.states, "x": x.tolist(), "u": u.tolist()}
    out.update({k: np.asarray(res[k]).tolist() for k in ("A", "B", "C", "D")})
    typer.echo(json.dumps(out, indent=2))


def point(m, at: list[str]):
    """(x, z, u): x0, z0 and zero inputs (clipped to their bounds), with the --at NAME=VALUE items set."""

    x, z, u = m.x0.copy(), m.z0.copy(), m.u_rest
    for item in at:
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
            raise SpecError(f"'{name}' is not a state, input or algebraic variable", Location(f"--at {item}"),
                            hint=suggest(name, m.states + m.algebraic + m.inputs))
    return x, z, u
