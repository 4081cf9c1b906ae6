"""Writer: C99 sources of a condensed linear MPC solver, rendered from templates/ with StrictUndefined.

Method "fgm": augmented Lagrangian outer loop around Nesterov's fast gradient method on the input box
(muAO-MPC's algorithm). Step size 1/L with L = lambda_max(H + mu E'E) and the momentum
(sqrt(L) - sqrt(m))/(sqrt(L) + sqrt(m)), m = lambda_min(H), are computed here, at generation time. The
output is deterministic and floats are written so that they read back exactly (17 significant digits for
double, 9 for float).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hilo_cli import __version__
from hilo_cli.condensing import CondensedQP

TEMPLATES = Path(__file__).resolve().parent.parent / "templates"


@dataclass
class FgmSettings:
    outer: int = 2
    inner: int = 10
    mu: float | None = None  # penalty; default: lambda_max(H) / lambda_max(E'E), which balances the two


def _fmt(values, precision: str) -> str:
    arr = np.asarray(values, dtype=float).ravel()
    if precision == "single":
        out = []
        for v in np.clip(arr, -3.0e38, 3.0e38).astype(np.float32):
            t = f"{float(v):.9g}"
            out.append((t if any(c in t for c in ".e") else t + ".0") + "f")
        return ", ".join(out)
    return ", ".join(repr(float(v)) if np.isfinite(v) else ("1e300" if v > 0 else "-1e300") for v in arr)


def _scalar(v: float, precision: str) -> str:
    return _fmt([v], precision)


def render(qp: CondensedQP, name: str, spec: str, precision: str = "double",
           settings: FgmSettings | None = None) -> dict[str, str]:
    """The generated files by name: <name>.h and <name>.c."""
    from jinja2 import Environment, FileSystemLoader, StrictUndefined

    s = settings or FgmSettings()
    nv, nx = qp.F.shape
    m = qp.E.shape[0]
    N = qp.Phi.shape[0] // nx - 1
    nu = nv // N
    eig_h = np.linalg.eigvalsh(qp.H)
    EtE = qp.E.T @ qp.E if m else np.zeros((nv, nv))
    mu = s.mu if s.mu is not None else (eig_h[-1] / max(np.linalg.eigvalsh(EtE)[-1], 1e-300) if m else 0.0)
    lip = float(np.linalg.eigvalsh(qp.H + mu * EtE)[-1])
    beta = (np.sqrt(lip) - np.sqrt(eig_h[0])) / (np.sqrt(lip) + np.sqrt(eig_h[0]))
    # infinite bounds are written as +-1e300 (double) or +-3.4e38 (float), so clipping stays finite
    big = 1e300 if precision == "double" else 3.0e38

    def bounded(v):
        return np.clip(v, -big, big)

    ctx = {
        "name": name, "version": __version__, "spec": spec, "prefix": name.upper(), "header": f"{name}.h",
        "guard": f"{name.upper()}_H", "real": "double" if precision == "double" else "float",
        "nx": nx, "nu": nu, "N": N, "nv": nv, "m": m, "rows_per_stage": (m // N) if m % N == 0 else 0,
        "outer": s.outer, "inner": s.inner,
        "method_text": f"augmented Lagrangian ({s.outer} outer iterations, penalty {mu:.6g}) with Nesterov's fast "
                       f"gradient method ({s.inner} inner iterations, step 1/{lip:.6g}).",
        "H": _fmt(qp.H, precision), "F": _fmt(qp.F, precision), "u_lb": _fmt(bounded(qp.u_lb), precision),
        "u_ub": _fmt(bounded(qp.u_ub), precision), "E": _fmt(qp.E, precision), "L": _fmt(qp.L, precision),
        "lb0": _fmt(bounded(qp.lb0), precision), "ub0": _fmt(bounded(qp.ub0), precision),
        "step": _scalar(1.0 / lip, precision), "beta": _scalar(beta, precision), "mu": _scalar(mu, precision),
        "lipschitz": f"{lip:.17g}",
    }
    env = Environment(loader=FileSystemLoader(str(TEMPLATES)), undefined=StrictUndefined, keep_trailing_newline=True,
                      autoescape=False)
    return {f"{name}.h": env.get_template("hilo_mpc.h.j2").render(**ctx),
            f"{name}.c": env.get_template("hilo_mpc_fgm.c.j2").render(**ctx)}


def write(files: dict[str, str], out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for fname, text in files.items():
        path = out / fname
        tmp = path.with_suffix(path.suffix + ".tmp")
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(path)
        written.append(path)
    return written
