"""What a generated solver needs on the board, estimated from its template context before anything is compiled:
flash (its constant data and its code) and RAM (static data and stack), held against a target (the spec's
codegen.target, a Cortex-M4 with 256 kB flash and 64 kB RAM by default).

The dual active set keeps the Gram matrix of its constraint rows, a triangle of nr (nr + 1) / 2 numbers in flash
(nr = N n_u + the state and rate rows of all stages), and in RAM the working set's columns of it (nr x N n_u)
and its factor ((N n_u)^2): both grow with the square of the horizon. fgm keeps H ((N n_u)^2) and the rows E
(m x N n_u) in flash and a few vectors in RAM. bench/embedded_scaling.py holds these estimates against
arm-none-eabi-size (bench/results/embedded_scaling.txt).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from hilo_cli.embedded.c_project import ram_estimate

# the code itself (text less the constant data) at -O2 on the M4F, measured on the lateral car: 8,224 bytes of
# text of which 3,796 data (dual active set; 9,416 with the wide kernels of codegen.WIDE_ROWS), 4,808 of which
# 4,016 data (fgm); bench/embedded_scaling.py
CODE_BYTES = {1: 4_400, 0: 800}  # by the context's method_code: 1 dual active set, 0 fgm
WIDE_CODE_BYTES = 1_200  # the dual active set's wide kernels (problems of codegen.WIDE_ROWS rows and more)


@dataclass(frozen=True)
class Footprint:
    flash_bytes: int
    ram_bytes: int
    constants: int  # numbers in flash
    method: str

    def words(self, flash_kb: float | None = None, ram_kb: float | None = None) -> str:
        """'flash 12.3 kB (of 256), RAM 6.6 kB (of 64)' (the targets where given)."""
        def part(name, n, top):
            return f"{name} {n / 1024:,.1f} kB" + (f" (of {top:g})" if top is not None else "")
        return f"{part('flash', self.flash_bytes, flash_kb)}, {part('RAM', self.ram_bytes, ram_kb)}"

    def as_dict(self) -> dict:
        return asdict(self)


def constants(ctx: dict) -> int:
    """The numbers the solver keeps in flash (its const arrays)."""
    nv, m, npar = ctx["nv"], ctx["m"], ctx["np"]
    rate = ctx["nu"] if ctx.get("rate") else 0
    if ctx["method_code"] == 1:
        nr = ctx["nr"]
        bounds = 2 * (ctx["nu"] + ctx["ns"]) if ctx["periodic"] else 2 * nr
        return ctx["ngram"] + nr * npar + (nr if ctx["affine"] else 0) + bounds + rate + 5
    rows = m * nv + m * npar + 2 * m if m else 0
    return nv * nv + nv * npar + (nv if ctx["affine"] else 0) + 2 * nv + rows + rate + 5


def sizes_context(qp, settings) -> dict:
    """What the estimate reads of a solver's template context, without computing or formatting its data (the
    Gram matrix alone takes seconds at a few million entries): refusing a problem costs nothing."""
    from hilo_cli.embedded.codegen import METHOD_CODE, NTOP, _bounded, _common, _periodic_bounds, wide_kernels

    ctx = _common(qp, "solver", "", settings.precision)
    ctx["method_code"] = METHOD_CODE[settings.method]
    if settings.method == "dual_active_set":
        nr = ctx["nv"] + ctx["m"]
        lo0 = _bounded(np.concatenate([qp.u_lb, qp.lb0]), settings.precision)
        hi0 = _bounded(np.concatenate([qp.u_ub, qp.ub0]), settings.precision)
        ctx.update(nr=nr, ngram=nr * (nr + 1) // 2, ntop=NTOP, wide=wide_kernels(nr),
                   **_periodic_bounds(lo0, hi0, ctx["nv"], ctx["N"], ctx["rows_per_stage"], settings.precision))
    return ctx


def footprint(ctx: dict) -> Footprint:
    """The estimate for the solver of a template context (embedded/codegen.py's context, or sizes_context)."""
    size = 8 if ctx["real"] == "double" else 4
    n = constants(ctx)
    method = "dual_active_set" if ctx["method_code"] == 1 else "fgm"
    code = CODE_BYTES[ctx["method_code"]] + (WIDE_CODE_BYTES if ctx.get("wide") else 0)
    return Footprint(size * n + code, ram_estimate(ctx), n, method)
