"""Peers of the embedded benchmark, generated for the same condensed QP: muAO-MPC (PyPI muaompc; augmented
Lagrangian + fast gradient, float32) and OSQP's generated code (PyPI osqp, codegen, float32). Each gets an
adapter with hilo's generated API (<name>_init, <name>_solve, <name>_iterations), so one host harness and one
firmware (hilo's link protocol) measure all of them alike. Installed for the benchmark only."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np


def _carr(name: str, values, ctype: str = "float") -> str:
    v = ", ".join(repr(float(np.float32(x))) + "f" if ctype == "float" else repr(float(x)) for x in np.ravel(values))
    return f"static const {ctype} {name}[{max(np.size(values), 1)}] = {{ {v} }};\n"


def muaompc_sources(mpc, qp, folder: Path, name: str, outer: int = 2, inner: int = 10):
    """Generates muAO-MPC's code in folder; returns (C files, include dirs). The adapter sets its
    iteration counts (ex_iter outer x in_iter inner) and warm start, as muAO-MPC's examples do."""
    import muaompc

    folder.mkdir(parents=True, exist_ok=True)
    m = mpc
    (folder / "lat.prb").write_text(
        "variable u[0:N](1);\nauxs x[0:N+1](3);\nparameters x_ini(3);\n"
        "minimize sum(quad(x[i],Q)+quad(u[i],R), i=0:N) + quad(x[N],P);\n"
        "subject to x[i+1] = A*x[i] + B*u[i], i=0:N;\nu_lb <= u[i] <= u_ub, i=0:N;\n"
        "e_lb <= Kx*x[i] <= e_ub, i=1:N+1;\nx[0] = x_ini;\n")

    def mat(M):
        return "[" + "; ".join(" ".join(repr(float(v)) for v in r) for r in np.atleast_2d(M)) + "]"

    (folder / "latdata.dat").write_text("\n".join([
        f"A = {mat(m.A)}", f"B = {mat(m.B)}", f"Q = {mat(m.Q)}", f"R = {mat(m.R)}", f"P = {mat(m.P)}",
        "u_lb = [-0.1]", "u_ub = [0.1]", "Kx = [0 1 0]", "e_lb = [-0.1]", "e_ub = [0.1]", f"N = {m.N}"]) + "\n")
    cwd = os.getcwd()
    os.chdir(folder)
    try:
        prob = muaompc.ldt.setup_mpc_problem("lat.prb", prefix="mmpc", numeric="float32")
        muaompc.ldt.generate_mpc_data(prob, "latdata.dat")
    finally:
        os.chdir(cwd)
    root = folder / "mmpc_lat"
    src = [p for p in (root / "src").glob("mmpc*.c") if "dynmem" not in p.name]
    data = [p for p in (root / "data" / "latdata").glob("*data.c")]
    (folder / f"{name}.c").write_text(f"""/* adapter: muAO-MPC behind hilo's solver API */
#include "{name}.h"
#include "mmpcctl.h"
#include "mmpclatdatactldata.h"
static struct mmpc_ctl ctl;
static int ready;
void {name}_init(void)
{{
    mmpclatdata_ctl_setup_ctl(&ctl);
    ctl.solver->conf->in_iter = {inner};
    ctl.solver->conf->ex_iter = {outer};
    ctl.solver->conf->warm_start = 1;
    ready = 1;
}}
int {name}_solve(const float *x, float *u)
{{
    int i;
    if (!ready) {{
        {name}_init();
    }}
    for (i = 0; i < 3; ++i) {{
        ctl.parameters->x_ini[i] = x[i];
    }}
    mmpc_ctl_solve_problem(&ctl);
    for (i = 0; i < {qp.H.shape[0]}; ++i) {{
        u[i] = ctl.u_opt[i];
    }}
    return 0;
}}
int {name}_iterations(void)
{{
    return {inner * outer};
}}
""")
    return [folder / f"{name}.c", *src, *data], [root / "src" / "include", root / "data" / "latdata", folder]


def osqp_sources(qp, folder: Path, name: str, eps: float = 1e-3):
    """OSQP's generated code for the condensed QP (float32, vector updates); returns (C files, include dirs)."""
    import osqp
    import scipy.sparse as sp

    folder.mkdir(parents=True, exist_ok=True)
    nv = qp.H.shape[0]
    A = sp.csc_matrix(np.vstack([np.eye(nv), qp.E]))
    x0 = np.zeros(qp.F.shape[1])
    lb, ub = qp.bounds(x0)
    solver = osqp.OSQP()
    solver.setup(sp.csc_matrix(np.triu(qp.H)), qp.gradient(x0), A, np.concatenate([qp.u_lb, lb]),
                 np.concatenate([qp.u_ub, ub]), eps_abs=eps, eps_rel=eps, verbose=False, polishing=False,
                 warm_starting=True)
    gen = folder / "osqp"
    solver.codegen(str(gen), parameters="vectors", prefix="lat_", force_rewrite=True, use_float=True,
                   printing_enable=False, profiling_enable=False, compile=False)
    m = qp.E.shape[0]
    (folder / f"{name}.c").write_text(f"""/* adapter: OSQP's generated code behind hilo's solver API */
#include "{name}.h"
#include "osqp.h"
#include "lat_workspace.h"
#define NV {nv}
#define NX {qp.F.shape[1]}
#define NC {m}
""" + _carr("F", qp.F) + _carr("L", qp.L) + _carr("LB0", qp.lb0) + _carr("UB0", qp.ub0)
                                         + _carr("ULB", qp.u_lb) + _carr("UUB", qp.u_ub) + f"""
static int iters;
void {name}_init(void)
{{
    osqp_cold_start(&lat_solver);
}}
int {name}_solve(const float *x, float *u)
{{
    OSQPFloat q[NV], l[NV + NC], h[NV + NC];
    int i, j;
    for (i = 0; i < NV; ++i) {{
        q[i] = 0;
        for (j = 0; j < NX; ++j) q[i] += F[i * NX + j] * x[j];
        l[i] = ULB[i];
        h[i] = UUB[i];
    }}
    for (i = 0; i < NC; ++i) {{
        OSQPFloat s = 0;
        for (j = 0; j < NX; ++j) s += L[i * NX + j] * x[j];
        l[NV + i] = LB0[i] + s;
        h[NV + i] = UB0[i] + s;
    }}
    osqp_update_data_vec(&lat_solver, q, l, h);
    osqp_solve(&lat_solver);
    for (i = 0; i < NV; ++i) u[i] = lat_solver.solution->x[i];
    iters = (int)lat_solver.info->iter;
    return lat_solver.info->status_val == 1 ? 0 : 1;
}}
int {name}_iterations(void)
{{
    return iters;
}}
""")
    files = [folder / f"{name}.c", *sorted((gen / "src").glob("*.c")), gen / "lat_workspace.c"]
    return files, [gen / "inc" / "public", gen / "inc" / "private", gen, folder]
