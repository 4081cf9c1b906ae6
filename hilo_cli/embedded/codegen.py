"""Writer: C99 sources of a condensed linear MPC solver (a control.condensing.CondensedQP), rendered from
templates/ with StrictUndefined.

Method "dual_active_set" (the default): a dual active-set method that reads everything from the Gram matrix
G = C H^-1 C' of the constraint rows, computed here (see das_data and templates/hilo_mpc_das.c.j2).
Method "fgm": augmented Lagrangian outer loop around Nesterov's fast gradient method on the input box
(muAO-MPC's algorithm). Step size 1/L with L = lambda_max(H + mu E'E) and the momentum
(sqrt(L) - sqrt(m))/(sqrt(L) + sqrt(m)), m = lambda_min(H), are computed here, at generation time. The
output is deterministic and floats are written so that they read back exactly (17 significant digits for
double, 9 for float).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from hilo_cli import __version__

SOLVER_TEMPLATE = {"fgm": "hilo_mpc_fgm.c.j2", "dual_active_set": "hilo_mpc_das.c.j2"}
# as the board reports it in INFO; "ann": a learned law's forward pass (embedded/network.py)
METHOD_CODE = {"fgm": 0, "dual_active_set": 1, "ann": 2}
HEADER_TEMPLATE = {"ann": "hilo_ann.h.j2"}  # the others: hilo_mpc.h.j2
SOURCE_TEMPLATE = {**SOLVER_TEMPLATE, "ann": "hilo_ann.c.j2"}
NTOP = 11  # dual active set: violated rows kept from a full check (bench/das_distributions.py: the worst median
# over its boxes and seeds was lowest at 11 of 6, 8, 9, 10, 11, 12, 16)
KX_ROWS = 4  # dual active set: rows of K x summed together, four independent sums in flight instead of one chain
# (64 states, N 80, 3,840 rows x 64: 0.22 -> 0.08 ms on the host; 8 rows: no faster, K is read from memory)
# dual active set: from this many rows on (more than a 64 kB board holds) the slack sums also run sixteen rows at
# a time, the top list's four at a time and K x KX_ROWS rows at a time: the 64-state chain at N 80 (3,840 rows)
# gains from all three; below, plain loops keep the lateral car's solver at 8,224 B of M4F text in float
# (9,416 with them, 7,976 before the column cache)
WIDE_ROWS = 256


def wide_kernels(nr: int) -> bool:
    """Whether the dual active set of nr rows gets the wide kernels (WIDE_ROWS)."""
    return nr >= WIDE_ROWS


BOUND_MARGIN = 10  # dual active set: infeasible once the summed dual gains pass 10 times the weak-duality bound


@dataclass
class Settings:
    """What to generate; the spec's `codegen:` section, or the CLI's options."""

    method: str = "dual_active_set"  # or "fgm"
    precision: str = "single"
    max_iter: int | None = None  # dual active set; default 4 nv
    tol: float | None = None  # primal tolerance; default 1e-6 (double), 1e-5 (single)
    outer: int = 2  # fgm
    inner: int = 10
    mu: float | None = None  # fgm penalty; default: lambda_max(H) / lambda_max(E'E), which balances the two
    warm_start: bool = True

    @classmethod
    def from_spec(cls, cg) -> "Settings":
        """The spec's codegen section."""
        return cls(method=cg.method, precision=cg.precision, max_iter=cg.max_iter, tol=cg.tol, outer=cg.outer,
                   inner=cg.inner, mu=cg.penalty, warm_start=cg.warm_start)


def c_name(text: str) -> str:
    """A C identifier from a spec name: other characters become '_', a leading digit gets 'm_'."""
    name = "".join(c if c.isascii() and c.isalnum() else "_" for c in text).lower()
    return name if not name[:1].isdigit() else "m_" + name


def solver_name(spec) -> str:
    """The C prefix of a spec's generated solver: codegen.name, else the spec's name made an identifier."""
    return spec.codegen.name or c_name(spec.name)


def source_text(name: str, sha256: str) -> str:
    """What generated files say they were made from: the spec's name and content hash, never its path (the
    same spec gives the same files wherever it is), reduced to characters safe in any comment."""
    text = f"spec '{name}' (sha256 {sha256[:16]})"
    return "".join(ch if ch.isascii() and (ch.isalnum() or ch in " '()._-") else "_" for ch in text)


def _single(text: str) -> str:
    return (text if ("." in text or "e" in text) else text + ".0") + "f"


def _fmt(values, precision: str) -> str:
    """C literals of the values: the shortest text that reads back the same double (repr), or 9 digits of the
    float32 with an f suffix; infinite bounds as +-1e300. Through map over a list, not number by number:
    the Gram triangle of the 64-state chain at N 80 (7.4M numbers) took 18 s that way, now ~2 s."""
    arr = np.asarray(values, dtype=float).ravel()
    if precision == "single":
        vals = np.clip(arr, -3.0e38, 3.0e38).astype(np.float32).astype(float).tolist()
        return ", ".join(map(_single, map("{:.9g}".format, vals)))
    items = list(map(repr, arr.tolist()))
    for i in np.flatnonzero(~np.isfinite(arr)).tolist():
        items[i] = "1e300" if arr[i] > 0 else "-1e300"
    return ", ".join(items)


def _scalar(v: float, precision: str) -> str:
    return _fmt([v], precision)


def _common(qp, name: str, source: str, precision: str) -> dict:
    nv, nx = qp.F.shape
    m = qp.E.shape[0]
    N = qp.Phi.shape[0] // nx - 1
    return {"name": name, "version": __version__, "source": source, "prefix": name.upper(), "header": f"{name}.h",
            "guard": f"{name.upper()}_H", "real": "double" if precision == "double" else "float",
            "nx": nx, "nu": nv // N, "N": N, "nv": nv, "m": m, "rows_per_stage": (m // N) if m % N == 0 else 0,
            "affine": qp.affine, "libm": False, **_rate_context(qp, nx, nv // N, precision)}


def _rate_context(qp, nx: int, nu: int, precision: str) -> dict:
    """With rate terms the solver's parameters are the state and the input it returned last (u_prev, kept in
    the solver, U_PREV0 = model.u0 - u_ref after _init): par is the array the matrices F, L, K multiply, npar
    its length."""
    rate = bool(getattr(qp, "rate", False))
    ctx = {"rate": rate, "par": "th" if rate else "x", "npar": "NP" if rate else "NX", "np": nx + (nu if rate else 0)}
    if rate:
        ctx["u_prev0"] = _fmt(qp.p0, precision)
    return ctx


def _bounded(v, precision):
    # infinite bounds are written as +-1e300 (double) or +-3e38 (float), so sums and clipping stay finite
    big = 1e300 if precision == "double" else 3.0e38
    return np.clip(v, -big, big)


def _fgm_context(qp, s: Settings, ctx: dict, tol: float) -> dict:
    precision, m, nv = s.precision, ctx["m"], ctx["nv"]
    F, L = _parametric(qp)
    eig_h = np.linalg.eigvalsh(qp.H)
    EtE = qp.E.T @ qp.E if m else np.zeros((nv, nv))
    mu = s.mu if s.mu is not None else (eig_h[-1] / max(np.linalg.eigvalsh(EtE)[-1], 1e-300) if m else 0.0)
    lip = float(np.linalg.eigvalsh(qp.H + mu * EtE)[-1])
    beta = (np.sqrt(lip) - np.sqrt(eig_h[0])) / (np.sqrt(lip) + np.sqrt(eig_h[0]))
    return {
        "outer": s.outer, "inner": s.inner, "iteration_text": "inner fast-gradient iterations, always outer x inner",
        "method_text": f"augmented Lagrangian ({s.outer} outer iterations, penalty {mu:.6g}) with Nesterov's fast "
                       f"gradient method ({s.inner} inner iterations, step 1/{lip:.6g}).",
        "H": _fmt(qp.H, precision), "F": _fmt(F, precision), "F0": _fmt(qp.f0, precision),
        "u_lb": _fmt(_bounded(qp.u_lb, precision), precision),
        "u_ub": _fmt(_bounded(qp.u_ub, precision), precision), "E": _fmt(qp.E, precision),
        "L": _fmt(L, precision), "lb0": _fmt(_bounded(qp.lb0, precision), precision),
        "ub0": _fmt(_bounded(qp.ub0, precision), precision), "step": _scalar(1.0 / lip, precision),
        "beta": _scalar(beta, precision), "mu": _scalar(mu, precision), "lipschitz": f"{lip:.17g}",
        "tol": _scalar(tol, precision)}


def _parametric(qp) -> tuple[np.ndarray, np.ndarray]:
    """(F, L) over the solver's parameters: the state, then the previous input where there are rate terms."""
    return qp.parametric() if hasattr(qp, "parametric") else (qp.F, qp.L)


def das_data(qp) -> dict[str, np.ndarray]:
    """The dual data of the condensed QP for templates/hilo_mpc_das.c.j2. With C = [I; E] (the input box, then
    the state rows): the Gram matrix G = C H^-1 C' from which the method reads everything, and the bounds of
    the slacks s = C U + C H^-1 (F x + f0): LO0 + K0 + K x <= s <= HI0 + K0 + K x, K = (H^-1 F; L + E H^-1 F),
    K0 = C H^-1 f0 (zero unless the model has an affine term). With rate terms x is (x, u_prev) and F, L carry
    the columns of u_prev (CondensedQP.parametric)."""
    nv = qp.H.shape[0]
    F, L = _parametric(qp)
    C = np.vstack([np.eye(nv), qp.E])
    G_F = np.linalg.solve(qp.H, F)
    gram = C @ np.linalg.solve(qp.H, C.T)
    K = np.vstack([G_F, L + qp.E @ G_F])
    return {"G": 0.5 * (gram + gram.T), "K": K, "K0": C @ np.linalg.solve(qp.H, qp.f0),
            "LO0": np.concatenate([qp.u_lb, qp.lb0]), "HI0": np.concatenate([qp.u_ub, qp.ub0])}


def _das_context(qp, s: Settings, ctx: dict, tol: float) -> dict:
    d = das_data(qp)
    precision, nv = s.precision, ctx["nv"]
    G = d["G"]
    nr = G.shape[0]
    gram = np.concatenate([G[i, :i + 1] for i in range(nr)])
    max_iter = s.max_iter if s.max_iter is not None else 4 * nv
    warm = "warm start from the previous working set and its factor" if s.warm_start else "cold start"
    lo0, hi0 = _bounded(d["LO0"], precision), _bounded(d["HI0"], precision)
    bounds = _periodic_bounds(lo0, hi0, nv, ctx["N"], ctx["rows_per_stage"], precision)
    return {
        "nr": nr, "ntop": NTOP, "max_iter": max_iter, "warm": int(s.warm_start), "wide": wide_kernels(nr),
        "kb": KX_ROWS if wide_kernels(nr) else 1,
        "tol": _scalar(tol, precision), "tol_text": f"{tol:g}",
        "sing": _scalar(1e-10 if precision == "double" else 1e-5, precision),
        "big": _scalar(1e300 if precision == "double" else 3.0e38, precision),
        "bound_margin": BOUND_MARGIN,
        # the weak-duality bound of the least-distance optimum of a feasible QP is lambda_max(H)/2 times the
        # largest |s_box|^2 the box allows: BOUND_SCALE = BOUND_MARGIN lambda_max(H) / 2
        "bound_scale": _scalar(BOUND_MARGIN * 0.5 * float(np.linalg.eigvalsh(qp.H)[-1]), precision),
        "iteration_text": "active-set changes, at most " + str(max_iter),
        "method_text": f"dual active-set on the Gram matrix of the constraints (at most {max_iter} iterations, "
                       f"tolerance {tol:g}, {warm}).",
        "index_type": "unsigned short" if nr < 65536 else "unsigned long",
        "slot_type": "unsigned char" if nv < 256 else "unsigned short", "ngram": len(gram),
        "gram": _fmt(gram, precision), "K": _fmt(d["K"], precision), "K0": _fmt(d["K0"], precision),
        "lo0": _fmt(lo0, precision), "hi0": _fmt(hi0, precision), **bounds}


def _periodic_bounds(lo0, hi0, nv: int, N: int, per_stage: int, precision: str) -> dict:
    """The bounds of s as one stage's values when they repeat every stage (the input box, then the state rows):
    a few constants instead of 2 NR; else the full arrays (periodic False)."""
    nu, m = nv // N, len(lo0) - nv

    def repeats(v, k):
        return k > 0 and len(v) == N * k and bool(np.all(v.reshape(N, k) == v[:k]))

    ok = repeats(lo0[:nv], nu) and repeats(hi0[:nv], nu) and (m == 0 or (repeats(lo0[nv:], per_stage)
                                                                        and repeats(hi0[nv:], per_stage)))
    if not ok:
        return {"periodic": False, "ns": 0}
    ns = per_stage if m else 0
    return {"periodic": True, "ns": ns, "ulo": _fmt(lo0[:nu], precision), "uhi": _fmt(hi0[:nu], precision),
            "xlo": _fmt(lo0[nv:nv + ns], precision), "xhi": _fmt(hi0[nv:nv + ns], precision)}


def environment():
    """Jinja over the package data hilo_cli.templates, StrictUndefined: a name a template uses but the context
    lacks is an error, never an empty string."""
    from importlib.resources import files

    from jinja2 import Environment, FunctionLoader, StrictUndefined

    root = files("hilo_cli.templates")

    def load(name: str) -> str:
        return root.joinpath(*name.split("/")).read_text(encoding="utf-8")

    return Environment(loader=FunctionLoader(load), undefined=StrictUndefined, keep_trailing_newline=True,
                       autoescape=False)


def context(qp, name: str, source: str, s: Settings) -> dict:
    """Everything the templates read, for the solver ``name`` of ``qp``."""
    if s.method not in SOLVER_TEMPLATE:
        raise ValueError(f"unknown method {s.method!r}")
    ctx = _common(qp, name, source, s.precision)
    tol = s.tol if s.tol is not None else (1e-6 if s.precision == "double" else 1e-5)
    ctx.update(_fgm_context(qp, s, ctx, tol) if s.method == "fgm" else _das_context(qp, s, ctx, tol))
    ctx["method_code"] = METHOD_CODE[s.method]
    return ctx


def render(qp, name: str, source: str, precision: str | None = None,
           settings: Settings | None = None) -> dict[str, str]:
    """The solver's files by name: <name>.h and <name>.c."""
    s = settings or Settings()
    if precision is not None:
        s = replace(s, precision=precision)
    return render_solver(environment(), context(qp, name, source, s))


def render_solver(env, ctx: dict) -> dict[str, str]:
    """<name>.h and <name>.c from a context (the method's templates: a QP solver's or a learned law's)."""
    name = ctx["name"]
    method = next(m for m, code in METHOD_CODE.items() if code == ctx["method_code"])
    return {f"{name}.h": env.get_template(HEADER_TEMPLATE.get(method, "hilo_mpc.h.j2")).render(**ctx),
            f"{name}.c": env.get_template(SOURCE_TEMPLATE[method]).render(**ctx)}


def earlier_output(folder: Path, files: dict[str, str]) -> bool:
    """Whether ``folder`` holds what `hilo codegen` wrote before results folders had their marker: files of
    the names it writes only, its Makefile among them and saying so in its first line."""
    found = [p for p in folder.rglob("*") if not p.is_dir()]
    if not all(p.relative_to(folder).as_posix() in files for p in found):
        return False
    try:
        with open(folder / "Makefile", encoding="utf-8") as fh:
            return "(generated by hilo " in fh.readline(1000)
    except (OSError, UnicodeDecodeError):
        return False


def write(files: dict[str, str], out: Path) -> list[Path]:
    """Writes the files (name -> text) under ``out``, each through a temporary file and a rename."""
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for fname, text in files.items():
        path = out / fname
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(path.suffix + ".tmp")
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(path)
        written.append(path)
    return written
