"""One compiled C function per sample: the whole solver call (CasADi's sqpmethod with qrqp) generated as C,
compiled with the system compiler (embedded/toolchain.py: cached by source, compiler, flags and target), and
called through a buffer so that a step costs no Python marshalling. It also returns the KKT residuals, from
which success is judged."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

from hilo_cli.embedded.toolchain import compile_library
from hilo_cli.errors import CodeTooLarge
from hilo_cli.ocp.transcription import Transcription

BIG = 1e20  # infinite bounds in the residual computation
FLAGS = ("-O3", "-march=native")
# generated C beyond which gcc -O3 takes minutes: the robot GP reference's step (its GP inlined at 51 stages) is
# 13.4 MB with one 275,000-line function, over 10 minutes at -O3 and 5 at -O1, 30 s at -O0 (1.8 GB); the race
# car's is 1.1 MB (-O3, seconds). auto does not compile beyond it (runs uncompiled); a pinned compile uses -O0
SLOW_C_BYTES = 4_000_000


def check_size(source: str, limit: int | None, what: str) -> None:
    """Raise CodeTooLarge where ``source`` is over ``limit`` bytes (None: no limit)."""
    if limit is not None and len(source) > limit:
        raise CodeTooLarge(f"{what}'s C would be {len(source) / 1e6:.1f} MB, beyond {limit / 1e6:.1f} MB, where gcc "
                           "takes minutes")


def _complementarity(lam, v, lb, ub):
    """max_i of lam_i+ (ub_i - v_i) + lam_i- (v_i - lb_i): zero when each multiplier sits on an active side of
    its own sign (CasADi: lam > 0 at an upper bound, lam < 0 at a lower one); a multiplier on an infinite side
    or on an inactive one makes it large."""
    if v.shape[0] == 0:
        return ca.MX(0)
    lb, ub = ca.DM(np.asarray(lb, float).reshape(-1, 1)), ca.DM(np.asarray(ub, float).reshape(-1, 1))
    return ca.mmax(ca.vertcat(ca.fmax(lam, 0) * (ub - v) + ca.fmax(-lam, 0) * (v - lb), 0))


def kkt_residuals(tr: Transcription) -> ca.Function:
    """(w, p, lam_x, lam_g) -> (stationarity, constraint violation, bound violation, complementarity), all in
    the inf-norm. Without the last, a stationary feasible point with a multiplier on an inactive or infinite side
    passes as converged (tests/test_kkt_check.py); a candidate cause of the compiled SQP's "successful" steps on
    the 64-state chain at N 40 (closed-loop cost 3120 where the convex problem's optimum gives 1240)."""
    nlp = tr.nlp
    x, g = nlp["x"], nlp["g"]
    lam_x, lam_g = ca.MX.sym("lam_x", x.shape[0]), ca.MX.sym("lam_g", g.shape[0])
    out = kkt_terms(tr, x, g, ca.gradient(nlp["f"], x), ca.jacobian(g, x), lam_x, lam_g)
    return ca.Function("kkt", [x, nlp["p"], lam_x, lam_g], list(out))


def kkt_terms(tr: Transcription, x, g, grad, jac, lam_x, lam_g):
    """The four residuals of kkt_residuals from the point's constraint values, gradient and Jacobian."""
    return kkt_of_lagrangian(tr, x, g, grad + ca.mtimes(jac.T, lam_g), lam_x, lam_g)


def kkt_of_lagrangian(tr: Transcription, x, g, grad_lag, lam_x, lam_g):
    """The same from the gradient of f + lam_g' g in place of grad f and the Jacobian."""
    grad = grad_lag + lam_x
    lbg, ubg = np.clip(tr.lbg, -BIG, BIG), np.clip(tr.ubg, -BIG, BIG)
    lbw, ubw = np.clip(tr.lbw, -BIG, BIG), np.clip(tr.ubw, -BIG, BIG)
    viol_g = ca.vertcat(lbg - g, g - ubg, 0)
    viol_x = ca.vertcat(lbw - x, x - ubw, 0)
    ineq = np.flatnonzero(~np.asarray(tr.equality, dtype=bool)).tolist()  # an equality's multiplier has any sign
    comp = ca.fmax(_complementarity(lam_x, x, lbw, ubw),
                   _complementarity(lam_g[ineq], g[ineq], lbg[ineq], ubg[ineq]) if ineq else ca.MX(0))
    return ca.norm_inf(grad), ca.mmax(viol_g), ca.mmax(viol_x), comp


def compile_step(solver: ca.Function, tr: Transcription, tol: float, real_time: bool = False,
                 limit: int | None = None):
    """The compiled step; CodeTooLarge where its C is over ``limit`` bytes (auto's), -O0 beyond SLOW_C_BYTES."""
    nw, ng, npar = tr.nlp["x"].shape[0], tr.nlp["g"].shape[0], tr.nlp["p"].shape[0]
    w0, lw0, lg0, P = (ca.MX.sym(n, k) for n, k in (("w0", nw), ("lw0", nw), ("lg0", ng), ("p", npar)))
    sol = solver(x0=w0, lam_x0=lw0, lam_g0=lg0, p=P, lbx=tr.lbw, ubx=tr.ubw, lbg=tr.lbg, ubg=tr.ubg)
    du, pr, prx, comp = kkt_residuals(tr)(sol["x"], P, sol["lam_x"], sol["lam_g"])
    step = ca.Function("hilo_step", [w0, lw0, lg0, P], [sol["x"], sol["lam_x"], sol["lam_g"], sol["f"], du, pr,
                                                         prx, comp])
    with tempfile.TemporaryDirectory() as tmp:
        cg = ca.CodeGenerator("hilo_step.c", {"with_header": False})
        cg.add(step)
        cg.generate(tmp + os.sep)
        source = Path(tmp, "hilo_step.c").read_text()
    check_size(source, limit, "the step")
    flags = FLAGS if len(source) <= SLOW_C_BYTES else ("-O0",)
    lib = compile_library({"hilo_step.c": source}, "hilo_step.c", "hilo_step.so", flags)
    fn = ca.external("hilo_step", str(lib))
    return BufferedStep(fn, (nw, nw, ng, npar), (nw, nw, ng, 1, 1, 1, 1, 1), max(100 * tol, 1e-6), real_time)


class BufferedStep:
    """Calls a compiled function through CasADi's buffer interface (no per-call conversion of arguments)."""

    def __init__(self, fn: ca.Function, in_sizes, out_sizes, accept: float, real_time: bool):
        self.fn = fn
        self.args = [np.zeros(n) for n in in_sizes]
        self.res = [np.zeros(n) for n in out_sizes]
        self.buf, self.trigger = fn.buffer()
        for i, a in enumerate(self.args):
            self.buf.set_arg(i, memoryview(a))
        for i, r in enumerate(self.res):
            self.buf.set_res(i, memoryview(r))
        self.accept, self.real_time = accept, real_time

    def run(self):
        """Call with the inputs already in ``args``; the results are views of ``res`` (valid until the next
        call)."""
        self.trigger()
        w, lw, lg, f, du, pr, prx, comp = self.res
        if self.buf.ret() != 0:  # the C function failed: its outputs are the previous call's, not this one's
            return w, lw, lg, float("nan"), False, (1 if self.real_time else -1)
        # a converged step meets the KKT conditions; a real-time iteration (not converged by design) must
        # at least respect the bounds, which its QP keeps when it is solved
        ok = bool(prx[0] <= self.accept and (self.real_time or (du[0] <= self.accept and pr[0] <= self.accept
                                                                and comp[0] <= self.accept))
                  and np.isfinite(f[0]))
        return w, lw, lg, float(f[0]), ok, (1 if self.real_time else -1)
