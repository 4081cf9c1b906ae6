"""The chain of masses of issue 15 as a hilo spec, for any number of masses: one template shared by
tests/test_lmpc_scale.py and the scaling benchmarks.

M unit masses on a line between two walls, each tied to its neighbours (and the outer ones to the walls) by
unit springs, no damping; a force F_i on every other mass (masses 1, 3, 5, ...), |F| <= 0.5, positions
|p| <= 4; states p_1..p_M, v_1..v_M (2 M states, ceil(M / 2) inputs). Written from the equations, sampled with
a zero-order hold at dt = 0.5; Q = I, R = I, P = DARE. The start is the chain's first mode at amplitude 3.5
with a faster component on top, at rest: the forces saturate for the first steps.

    from chain_spec import chain_spec            # bench/ on sys.path
    text = chain_spec(32, 20)                    # 64 states, N = 20, type lmpc
    text = chain_spec(32, 20, "nmpc")            # the same problem under nonlinear MPC's defaults
    text = chain_spec(8, 20, solver="osqp")      # a named QP solver (lmpc) or NLP solver (nmpc)
"""

from __future__ import annotations

import math

DT, U_MAX, P_MAX, AMPLITUDE = 0.5, 0.5, 4.0, 3.5


def actuated(masses: int) -> list[int]:
    """The masses a force acts on (1-based): every other one, from the first."""
    return list(range(1, masses + 1, 2))


def initial_positions(masses: int) -> list[float]:
    """p_i(0): the first mode at AMPLITUDE plus a tenth of it in the third, rounded to 6 digits."""
    M = masses
    return [round(AMPLITUDE * (math.sin(math.pi * i / (M + 1)) + 0.1 * math.sin(3 * math.pi * i / (M + 1))), 6)
            for i in range(1, M + 1)]


def equations(masses: int) -> list[str]:
    forced = set(actuated(masses))
    lines = []
    for i in range(1, masses + 1):
        left = f"p{i - 1}" if i > 1 else "0"
        right = f"p{i + 1}" if i < masses else "0"
        force = f" + F{i}" if i in forced else ""
        lines.append(f"dp{i}/dt = v{i}")
        lines.append(f"dv{i}/dt = k*({left} - 2*p{i} + {right}){force}")
    return lines


def chain_spec(masses: int, horizon: int, controller: str = "lmpc", solver: str | None = None,
               steps: int = 40) -> str:
    """The YAML text of the chain of ``masses`` masses under ``controller`` ('lmpc' or 'nmpc') with the
    horizon ``horizon`` over ``steps`` samples; ``solver`` names the controller's solver (default: hilo's)."""
    if masses < 1:
        raise ValueError("a chain needs at least one mass")
    if controller not in ("lmpc", "nmpc"):
        raise ValueError(f"controller is 'lmpc' or 'nmpc', not {controller!r}")
    M = masses
    out = ["hilo: 1", f"name: chain_{M}_masses_{controller}_N{horizon}",
           f"description: chain of {M} masses between two walls ({2 * M} states, {len(actuated(M))} inputs)",
           "model:", "  time: continuous", f"  dt: {DT}", "  states:"]
    out += [f"    p{i}: {{min: {-P_MAX}, max: {P_MAX}}}" for i in range(1, M + 1)]
    out += [f"    v{i}: {{}}" for i in range(1, M + 1)]
    out += ["  inputs:"] + [f"    F{i}: {{min: {-U_MAX}, max: {U_MAX}}}" for i in actuated(M)]
    out += ["  parameters:", "    k: {value: 1.0}", "  equations: |"] + [f"    {e}" for e in equations(M)]
    p0 = initial_positions(M)
    out += ["  x0: {" + ", ".join([f"p{i}: {p0[i - 1]}" for i in range(1, M + 1)]
                                  + [f"v{i}: 0" for i in range(1, M + 1)]) + "}"]
    out += ["controller:", f"  type: {controller}", f"  horizon: {horizon}"]
    if controller == "lmpc":
        out += ["  Q: 1", "  R: 1", "  P: dare"]
    else:
        states = ", ".join([f"p{i}" for i in range(1, M + 1)] + [f"v{i}" for i in range(1, M + 1)])
        inputs = ", ".join(f"F{i}" for i in actuated(M))
        out += ["  stage_cost:", f"    - {{vars: [{states}], weight: 1}}", f"    - {{vars: [{inputs}], weight: 1}}",
                "  terminal_cost:", f"    - {{vars: [{states}], weight: dare}}"]
    if solver is not None:
        out += [f"  solver: {{name: {solver}}}"]
    out += ["simulation:", f"  steps: {steps}"]
    return "\n".join(out) + "\n"
