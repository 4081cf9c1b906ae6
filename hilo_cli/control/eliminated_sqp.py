"""auto's compiled SQP on a collocation NLP, with the collocation values eliminated from each QP.

The NLP is the spec's own (ocp/transcription.py, x_0 a parameter); only the linear algebra of its SQP changes.
Each interval's collocation equations G_k(x_k, u_k, V_k) = 0 determine its collocation values V_k, and no other
collocation row involves V_k. So the QP of an iteration, linearized at (w, lambda), has
dV_k = t_k + M_k d(x_k, u_k) with [t_k M_k] = dG_k/dV_k^-1 [-G_k, -dG_k/d(x_k, u_k)], one small sparse LU per
interval (control/block_lu.py), and the QP in the other variables is the same QP with those rows and variables
substituted (control/reduced_qp.py). The elimination is exact: a step is the full-space SQP step (exact
Hessian), from a QP a third of the size (360 to 120 variables on the bike set point). The step length comes from
a backtracking line search on the l1 merit function. The eliminated rows' multipliers come from the QP's
stationarity in V_k, one transposed solve per interval.

Where the continuity rows are triangular in the states, a second route condenses the states out of that QP too
and DAQP solves the dense QP in the inputs (control/condensed_qp.py); it needs the condensed Hessian positive
definite, and where DAQP fails or its answer fails a KKT check the qrqp route takes the iteration.

One iteration (linearization, elimination, QP, expansion, multipliers, the KKT residuals at the new point) is
one CasADi function, compiled into C; the iterations are counted here, in Python. Measured on the bike set point
(one iteration a step): 0.15 ms a step by the condensed route, 0.21 by qrqp's, against CasADi's sqpmethod
compiled on the same NLP, 0.9 ms, and IPOPT's 4.3.
"""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

from hilo_cli.control.block_lu import MAX_MULTIPLIER, block_lu, pivot_order
from hilo_cli.control.compiled_nmpc import BIG, FLAGS, check_size, kkt_of_lagrangian
from hilo_cli.control.condensed_qp import Condensing, condensable
from hilo_cli.control.qp_options import qp_options
from hilo_cli.control.reduced_qp import Reduction
from hilo_cli.embedded.toolchain import compile_library
from hilo_cli.ocp.transcription import Transcription

ARMIJO, MIN_STEP = 1e-4, 1e-6  # sufficient decrease of the merit function; the smallest step tried
# qrqp's iterations a QP (its default: 1000): a warm QP changes a few constraints; one started from every bound
# active (IPOPT's multipliers as they come) took 63 s on the robust CSTR. A QP that fails fails its step
QP_MAX_ITER = 200
# above this many variables the linearization's C (one expanded expression) is compiled without optimization:
# gcc -O3 took 347 s on the robust CSTR's (3026 variables), against 38 s with it at -O0 (15 ms a step against 13)
PLAIN_LINEARIZATION = 1000
# generated C beyond which auto does not compile the iteration (it runs uncompiled; a pinned compile: true lifts
# the limit): the robust CSTR's is 6.3 MB (43 s with its per-function levels), the bike set point's 3.1 MB; the
# robust batch bioreactor's 8.5 MB took 62 s and 4.6 GB of gcc to save 12 ms a step (36 -> 24.5) of a 100-step run
ESQP_C_BYTES = 7_000_000
DENSE_FAILURES = 3  # DAQP failures in a row (not positive definite) after which qrqp's route runs alone
DENSE_KKT = 1e-9  # the largest relative KKT error of DAQP's solution in the reduced QP taken as a solution
DAQP_INCLUDE = str(Path(ca.__file__).parent / "include")  # CasADi's wheel ships DAQP's headers and library
DAQP_LIBRARY = str(Path(ca.__file__).parent / "libdaqpstat.a")
# the reduced QP's straight-line linear algebra (one C statement per product, 18,000 on the bike set point's
# reduction, 80,000 on its condensing) is compiled at -O1: gcc -O3 spends minutes in register allocation there
STRAIGHT_LINE = ("hilo_reduce", "hilo_expand", "hilo_condense", "hilo_uncondense")
NO_OPT = """#if defined(__clang__)
#define HILO_NO_OPT __attribute__((optnone))
#define HILO_O1
#elif defined(__GNUC__)
#define HILO_NO_OPT __attribute__((optimize("O0")))
#define HILO_O1 __attribute__((optimize("O1")))
#else
#define HILO_NO_OPT
#define HILO_O1
#endif
"""


def _tag(kind: str, base: str) -> str | None:
    """'.3' for 'v.3' (base 'v'), '' for 'v', None for another kind."""
    if kind == base:
        return ""
    return kind[len(base):] if kind.startswith(base + ".") else None


def interval_groups(tr: Transcription) -> tuple[list[tuple[np.ndarray, np.ndarray]], str | None]:
    """Per interval (and branch), the indices of its collocation values and of its collocation rows, or the
    reason the elimination does not apply."""
    if not tr.colloc or tr.single or not tr.fix_x0 or tr.free_dt is not None:
        return [], "not a multiple-shooting collocation NLP with x_0 fixed and a fixed dt"
    vars_, rows = {}, {}
    for i, (k, kind, _) in enumerate(tr.w.labels):
        tag = _tag(kind, "v")
        if tag is not None:
            vars_.setdefault((k, tag), []).append(i)
    for i, (k, kind, _) in enumerate(tr.g.labels):
        tag = _tag(kind, "coll")
        if tag is not None:
            rows.setdefault((k, tag), []).append(i)
    if not vars_ or vars_.keys() != rows.keys():
        return [], "the collocation values and rows do not pair up by interval"
    groups = [(np.array(vars_[key]), np.array(rows[key])) for key in sorted(vars_)]
    v_all = np.concatenate([v for v, _ in groups])
    if np.any(np.isfinite(tr.lbw[v_all])) or np.any(np.isfinite(tr.ubw[v_all])):
        return [], "a collocation value has a bound"
    if not all(tr.lbg[i] == tr.ubg[i] for _, r in groups for i in r):
        return [], "a collocation row is not an equality"
    csc = ca.jacobian_sparsity(tr.nlp["g"], tr.nlp["x"]).get_ccs()
    colptr, rowind = np.array(csc[0]), np.array(csc[1])
    owner = np.full(len(tr.w.labels), -1)
    for gi, (v, _) in enumerate(groups):
        owner[v] = gi
    row_group = np.full(len(tr.g.labels), -1)
    for gi, (_, r) in enumerate(groups):
        row_group[r] = gi
    for j in v_all:  # V_k appears in its own collocation rows and in rows that are not collocation rows
        touched = row_group[rowind[colptr[j]:colptr[j + 1]]]
        if np.any((touched >= 0) & (touched != owner[j])):
            return [], "collocation rows of one interval reach another interval's values"
    if any(len(v) != len(r) for v, r in groups):
        return [], "an interval's collocation rows do not determine its values"
    return groups, None


class EliminatedSQP:
    """solve(w0, lam_x0, lam_g0, p) -> (w, lam_x, lam_g, f, ok, status, iterations): the converged point, or on
    failure the last accepted iterate (views of buffers the next solve overwrites)."""

    def __init__(self, tr: Transcription, groups, tol: float, max_iter: int, compile_c: bool, limited: bool = True):
        self.tol, self.max_iter = tol, max_iter
        nw, ng, npar = tr.nlp["x"].shape[0], tr.nlp["g"].shape[0], tr.nlp["p"].shape[0]
        # compiled, the condensed route links DAQP from CasADi's wheel; a wheel without it has no such route
        daqp = not compile_c or (Path(DAQP_LIBRARY).is_file() and Path(DAQP_INCLUDE, "daqp", "api.h").is_file())
        iteration, merit, dense, self.condensed_why = self._iteration(tr, groups, daqp)
        fns = [iteration, merit] + ([dense] if dense is not None else [])
        if compile_c:
            with tempfile.TemporaryDirectory() as tmp:
                cg = ca.CodeGenerator("hilo_esqp.c", {"with_header": False})
                for fn in fns:
                    cg.add(fn)
                cg.generate(tmp + os.sep)
                source = Path(tmp, "hilo_esqp.c").read_text()
            check_size(source, ESQP_C_BYTES if limited else None, "the iteration")
            source = _optimized(source, {name: "HILO_O1" for name in STRAIGHT_LINE} |
                                ({"hilo_lin": "HILO_NO_OPT"} if nw > PLAIN_LINEARIZATION else {}))
            flags, libs = (FLAGS + ("-I", DAQP_INCLUDE), (DAQP_LIBRARY, "-lm")) if dense is not None else \
                (FLAGS, ("-lm",))
            lib = compile_library({"hilo_esqp.c": source}, "hilo_esqp.c", "hilo_esqp.so", flags, libs)
            fns = [ca.external(fn.name(), str(lib)) for fn in fns]
        self.compiled = compile_c
        # the iteration: (w, lam_x, lam_g, p) -> (w + dw, lam_x, lam_g of the QP, f, l1 violation at w + dw, the
        # KKT residuals there, f, l1 violation and grad f . dw at w, the collocation LUs' largest multiplier); the
        # merit: (w, p) -> (f, l1 violation)
        self.args = [np.zeros(n) for n in (nw, nw, ng, npar)]
        self.res = [np.zeros(n) for n in (nw, nw, ng, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1)]
        self.m_args, self.m_res = [np.zeros(nw), self.args[3]], [np.zeros(1), np.zeros(1)]
        # the functions and their buffers live as long as this object (a trigger alone does not hold them)
        self._bound = [_bind(fns[0], self.args, self.res), _bind(fns[1], self.m_args, self.m_res)]
        self.trigger, self.merit = self._bound[0][2], self._bound[1][2]
        # the condensed route (DAQP) runs first where it was built; qrqp's where DAQP fails, and alone after
        # DENSE_FAILURES failures in a row (a condensed Hessian that is not positive definite)
        self.dense = _bind(fns[2], self.args, self.res) if dense is not None else None
        self._dense_failures = 0
        self.accept = max(100 * tol, 1e-6)
        self._g = ca.Function("g_rows", [tr.nlp["x"], tr.nlp["p"]], [tr.nlp["g"]]).expand()
        self._bounds = (tr.lbw, tr.ubw, tr.lbg, tr.ubg, ~np.asarray(tr.equality, dtype=bool))

    def active_multipliers(self, w: np.ndarray, lx: np.ndarray, lg: np.ndarray, p: np.ndarray):
        """An interior-point solution's multipliers (IPOPT's: every bound's is nonzero, if tiny) with those of
        inactive bounds and inequality rows set to zero: qrqp reads a nonzero multiplier as an active constraint,
        and from IPOPT's own it took 63 s on the robust CSTR's next step (against 13 ms from these)."""
        lbw, ubw, lbg, ubg, ineq = self._bounds
        g = np.array(self._g(w, p)).ravel()
        return (_active(lx, w, lbw, ubw, np.ones(len(w), dtype=bool)), _active(lg, g, lbg, ubg, ineq))

    @staticmethod
    def _iteration(tr: Transcription, groups, daqp: bool):
        """(the iteration by qrqp, the line search's merit function, the iteration by the condensed route or
        None, why there is none)."""
        # long: the linearization, the per-interval elimination, the QP and the expansion, built once
        nw, ng, npar = tr.nlp["x"].shape[0], tr.nlp["g"].shape[0], tr.nlp["p"].shape[0]
        fg = ca.Function("fg", [tr.nlp["x"], tr.nlp["p"]], [tr.nlp["f"], tr.nlp["g"]]).expand()
        ws, ps, ls = ca.SX.sym("w", nw), ca.SX.sym("p", npar), ca.SX.sym("lam_g", ng)
        fs, gs = fg(ws, ps)
        lin_J = ca.jacobian(gs, ws)
        grad_f = ca.gradient(fs, ws)  # and the Lagrangian's: J' lam in SX, not a transpose of J at run time
        lin = ca.Function("hilo_lin", [ws, ps, ls], [fs, gs, grad_f, lin_J, ca.hessian(fs + ca.dot(ls, gs), ws)[0],
                                                grad_f + ca.mtimes(lin_J.T, ls)])
        groups = _pivoted(tr, groups, lin)
        v_all = np.concatenate([v for v, _ in groups])
        e_all = np.concatenate([r for _, r in groups])
        free = np.setdiff1d(np.arange(nw), v_all)
        rest = np.setdiff1d(np.arange(ng), e_all)
        pos = np.full(nw, -1)
        pos[free] = np.arange(len(free))
        W, LX, LG, P = ca.MX.sym("w", nw), ca.MX.sym("lam_x", nw), ca.MX.sym("lam_g", ng), ca.MX.sym("p", npar)
        f0, g, grad, J, H, _ = lin(W, P, LG)
        row_cols = _row_columns(lin.sparsity_out(3))
        # dw = T dF + t with T = E_F + E_V blockdiag(M_k) S: one sparse LU per interval (control/block_lu.py)
        factors, Xs, biggest = [], [], []
        cols_of = [sorted({c for i in r for c in row_cols[i] if pos[c] >= 0}) for _, r in groups]
        width = max(len(c) for c in cols_of)  # one factorization function per pattern, for all intervals
        for (v, r), cols in zip(groups, cols_of):
            lu = block_lu(ca.DM(lin.sparsity_out(3), 1.0)[r.tolist(), v.tolist()].sparsity(), width)
            rhs = ca.horzcat(-J[r.tolist(), cols], ca.DM.zeros(len(v), width - len(cols)))
            X, F, big = lu.solve(J[r.tolist(), v.tolist()], ca.DM(tr.lbg[r]) - g[r.tolist()], ca.densify(rhs))
            factors.append((lu, F))
            Xs.append(X)
            biggest.append(big)
        X = ca.vertcat(*Xs)
        red = Reduction(nw, ng, groups, cols_of, free, rest, [lin.sparsity_out(i) for i in (1, 2, 3, 4)], width)
        Hr, gr, Ar, off = red.reduce(H, grad, g, J, X)
        wF = W[free.tolist()]
        bounds = (ca.DM(tr.lbg[rest]) - off, ca.DM(tr.ubg[rest]) - off, ca.DM(tr.lbw[free]) - wF,
                  ca.DM(tr.ubw[free]) - wF)
        qp = ca.conic("qp", "qrqp", {"h": Hr.sparsity(), "a": Ar.sparsity()},
                      {**qp_options("qrqp"), "max_iter": QP_MAX_ITER})
        sol = qp(h=Hr, g=gr, a=Ar, lba=bounds[0], uba=bounds[1], lbx=bounds[2], ubx=bounds[3],
                 lam_x0=LX[free.tolist()], lam_a0=LG[rest.tolist()])
        lb, ub = ca.DM(np.clip(tr.lbg, -BIG, BIG)), ca.DM(np.clip(tr.ubg, -BIG, BIG))

        def step(name: str, dF, lam_R, lam_F, qp_error=ca.DM(0)) -> ca.Function:
            """The iteration from a solution (dF, its multipliers) of the reduced QP."""
            dw, stat = red.expand(dF, lam_R, H, grad, J, X)
            # the collocation rows' multipliers: the QP's stationarity in V_k, one transposed solve per interval
            lam_E, at = [], 0
            for (v, _), (lu, F) in zip(groups, factors):
                lam_E.append(-lu.solve_t(F, stat[at:at + len(v)]))
                at += len(v)
            W1 = W + dw
            LG1, LX1 = red.scatter(lam_R, ca.vertcat(*lam_E), lam_F)
            # at the new point: the merit function's terms and the KKT residuals, from the same linearization
            f1, g1, _, _, _, grad_lag = lin(W1, P, LG1)
            du, pr, prx, comp = kkt_of_lagrangian(tr, W1, g1, grad_lag, LX1, LG1)
            v0, v1 = (_violation(gk, lb, ub) for gk in (g, g1))
            outs = [W1, LX1, LG1, f1, v1, du, pr, prx, comp, f0, v0, ca.dot(grad, dw),
                    ca.mmax(ca.vertcat(*biggest)), qp_error]
            # dense: the buffer interface writes nonzeros only (lam_x is structurally zero at the values V)
            return ca.Function(name, [W, LX, LG, P], [ca.densify(o) for o in outs])

        dense, why = _condensed_route(tr, free, rest, lambda: red.rows(lin_J, ca.SX.sym("X", X.shape)),
                                      (Hr, gr, Ar, bounds), step, daqp)
        fm, gm = lin(W, P, ca.DM.zeros(ng))[:2]  # the line search's merit terms, from the same code
        merit = ca.Function("hilo_merit", [W, P], [fm, _violation(gm, lb, ub)])
        return step("hilo_esqp", sol["x"], sol["lam_a"], sol["lam_x"]), merit, dense, why

    def solve(self, w0: np.ndarray, lx0: np.ndarray, lg0: np.ndarray, p: np.ndarray):
        """SQP steps from (w0, lam_x0, lam_g0) until the KKT residuals meet the tolerance or max_iter; a step
        that does not decrease the l1 merit function f + rho |violation|_1 enough is halved (Armijo), as
        CasADi's sqpmethod does."""
        w, lx, lg, P = self.args
        w[:], lx[:], lg[:], P[:] = w0, lx0, lg0, p
        wr, lxr, lgr, f1, v1, du, pr, prx, comp, f0, v0, gdw, piv, _ = self.res
        rho = 0.0
        for it in range(1, self.max_iter + 1):
            if self._run() != 0:  # the QP failed: the C function returns early, its outputs the previous call's
                return w, lx, lg, float("nan"), False, "QP_Failed", it
            if piv[0] > MAX_MULTIPLIER:  # the fixed row order of a collocation block is unsafe at this point
                return w, lx, lg, float(f0[0]), False, "Collocation_Pivot_Rejected", it
            if not math.isfinite(f0[0] + v0[0] + gdw[0] + wr.sum()):  # a sum is finite where every term is
                return w, lx, lg, float(f0[0]), False, "Non_Finite_Step", it
            if math.isfinite(f1[0] + v1[0]) and du[0] <= self.tol and pr[0] <= self.tol and \
                    prx[0] <= self.accept and comp[0] <= self.accept:
                return wr, lxr, lgr, float(f1[0]), True, "Solve_Succeeded", it
            rho = max(rho, 1.1 * float(np.max(np.abs(lgr), initial=0.0)))
            with np.errstate(over="ignore", invalid="ignore"):  # a diverging trial point is judged, not warned of
                alpha = self._line_search(rho)
            if alpha is None:
                return w, lx, lg, float(f0[0]), False, "Search_Direction_Becomes_Too_Small", it
            if alpha == 1.0:
                w[:], lx[:], lg[:] = wr, lxr, lgr
            else:
                w += alpha * (wr - w)
                lx += alpha * (lxr - lx)
                lg += alpha * (lgr - lg)
        return w, lx, lg, float(f0[0]), False, "Maximum_Iterations_Exceeded", self.max_iter

    def _run(self) -> int:
        """One iteration, by the condensed route where it is on, else (or where it fails) by qrqp's; the
        return code of the last C function called."""
        if self.dense is not None:
            self.dense[2]()
            if self.dense[1].ret() == 0 and self.res[13][0] <= DENSE_KKT:
                self._dense_failures = 0
                return 0
            self._dense_failures += 1
            if self._dense_failures >= DENSE_FAILURES:
                self.dense = None
        self.trigger()
        return self._bound[0][1].ret()

    def _line_search(self, rho: float) -> float | None:
        """The step length from the last iteration's outputs: the first of 1, 1/2, 1/4, ... whose point
        decreases the merit function enough, None below MIN_STEP."""
        w, wr, f1, v1, f0, v0, gdw = self.args[0], *(self.res[i] for i in (0, 3, 4, 9, 10, 11))
        phi0, slope = f0[0] + rho * v0[0], gdw[0] - rho * v0[0]
        alpha, phi = 1.0, f1[0] + rho * v1[0]
        while not (np.isfinite(phi) and phi <= phi0 + ARMIJO * alpha * min(slope, 0.0)):
            alpha *= 0.5
            if alpha < MIN_STEP:
                return None
            np.add(w, alpha * (wr - w), out=self.m_args[0])
            self.merit()
            phi = self.m_res[0][0] + rho * self.m_res[1][0]
        return alpha


def _condensed_route(tr: Transcription, free, rest, rows, qp, step, daqp: bool):
    """(the iteration by the condensed route, None) or (None, why it does not apply); ``rows`` gives the reduced
    QP's rows in the NLP's own symbols, ``qp`` is its data (H, g, A, (lba, uba, lbx, ubx)) in the iteration."""
    Hr, gr, Ar, bounds = qp
    D, E, diag, why = condensable(tr, free, rest, rows)
    why = why or (None if daqp else "DAQP's library and headers are not in this CasADi")
    if why is not None:
        return None, why
    Db = np.flatnonzero(np.isfinite(tr.lbw[free[D]]) | np.isfinite(tr.ubw[free[D]]))  # as rows of the dense QP
    cond = Condensing(Hr.sparsity(), Ar.sparsity(), D, E, diag, Db, tr.lbg[rest] == tr.ubg[rest])
    if cond.why is not None:
        return None, cond.why
    Hc, gc, Ac, lbc, ubc, lbq, ubq, a, S = cond.condense(Hr, gr, Ar, *bounds)
    dqp = ca.conic("dqp", "daqp", {"h": Hc.sparsity(), "a": Ac.sparsity()}, qp_options("daqp"))
    ds = dqp(h=Hc, g=gc, a=Ac, lba=lbc, uba=ubc, lbx=lbq, ubx=ubq)
    return step("hilo_esqp_dense", *cond.expand(ds["x"], ds["lam_a"], ds["lam_x"], a, S, Hr, gr, Ar, *bounds)), None


def _pivoted(tr: Transcription, groups, lin: ca.Function):
    """The groups with each interval's rows in the order partial pivoting picks on its block dG_k/dV_k at the
    first step's initial guess (control/block_lu.py: the unrolled LU keeps that order)."""
    m = tr.model
    w = tr.initial_guess(m.x0, m.z0)
    J = lin(w, tr.parameters(m.x0, m.p_values, 0.0, m.u_before), np.zeros(tr.nlp["g"].shape[0]))[3]
    out = []
    for v, r in groups:
        A = np.nan_to_num(np.array(J[r.tolist(), v.tolist()].full()), nan=0.0, posinf=0.0, neginf=0.0)
        out.append((v, r[pivot_order(A)]))
    return out


def _violation(g, lb, ub):
    """The l1 norm of the rows' violation, NaN where a row is NaN: max(d, 0) as (|d| + d)/2, since CasADi's fmax
    drops a NaN (a trial point whose model evaluates to NaN would look feasible) and simplifies 0 * NaN away."""
    lo, hi = lb - g, g - ub
    return ca.sum1(ca.fabs(lo) + lo + ca.fabs(hi) + hi) / 2


def _active(lam, v, lb, ub, sided, tol: float = 1e-6):
    """lam, zero where a one-sided (``sided``) constraint's side of the multiplier's sign is not active."""
    near_ub = ub - v <= tol * np.maximum(1.0, np.abs(np.where(np.isfinite(ub), ub, 0.0)))
    near_lb = v - lb <= tol * np.maximum(1.0, np.abs(np.where(np.isfinite(lb), lb, 0.0)))
    keep = ~sided | ((lam > 0) & near_ub) | ((lam < 0) & near_lb)
    return np.where(keep, lam, 0.0)


def _optimized(source: str, levels: dict[str, str]) -> str:
    """The generated C with each CasADi function's C function (name -> HILO_NO_OPT or HILO_O1) marked to be
    compiled at that level (CasADi heads each function with a comment '/* name:(...'); a name not found is
    left alone."""
    for name, macro in levels.items():
        at = source.find(f"/* {name}:(")
        at = source.find("static int casadi_f", at) if at >= 0 else -1
        if at >= 0:
            source = source[:at] + macro + " " + source[at:]
    at = source.find("#include")
    return source[:at] + NO_OPT + source[at:]


def _bind(fn: ca.Function, args, res):
    """(fn, its buffer over these arrays, the trigger that evaluates fn into ``res``)."""
    buf, trigger = fn.buffer()
    for i, a in enumerate(args):
        buf.set_arg(i, memoryview(a))
    for i, r in enumerate(res):
        buf.set_res(i, memoryview(r))
    return fn, buf, trigger


def _row_columns(sp: ca.Sparsity) -> list[list[int]]:
    """For each row, the columns of its structural nonzeros."""
    colptr, rowind = sp.get_ccs()
    out: list[list[int]] = [[] for _ in range(sp.size1())]
    for c in range(sp.size2()):
        for k in range(colptr[c], colptr[c + 1]):
            out[rowind[k]].append(c)
    return out
