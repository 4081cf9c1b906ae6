"""auto's compiled SQP on a collocation NLP, with the collocation values eliminated from each QP.

The NLP is the spec's own (ocp/transcription.py, x_0 a parameter); only the linear algebra of its SQP changes.
Each interval's collocation equations G_k(x_k, u_k, V_k) = 0 determine its collocation values V_k, and no other
collocation row involves V_k. So the QP of an iteration, linearized at (w, lambda), has
dV_k = t_k + M_k d(x_k, u_k) with [t_k M_k] = dG_k/dV_k^-1 [-G_k, -dG_k/d(x_k, u_k)], one small dense solve per
interval, and the QP in the other variables is the same QP with those rows and variables substituted. The
elimination is exact: a step is the full-space SQP step (exact Hessian), from a QP a third of the size (360 to
120 variables on the bike set point). The step length comes from a backtracking line search on the l1 merit
function. The eliminated rows' multipliers come from the QP's stationarity in V_k, one solve per interval.

One iteration (linearization, elimination, qrqp, expansion, multipliers, the KKT residuals at the new point) is
one CasADi function, compiled into C; the iterations are counted here, in Python. Measured on the bike set point:
0.34 ms a step against CasADi's sqpmethod compiled on the same NLP, 0.9 ms (its qrqp QP on all 360 variables
took most of it).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

from hilo_cli.control.compiled_nmpc import BIG, FLAGS, kkt_terms
from hilo_cli.control.qp_options import qp_options
from hilo_cli.embedded.toolchain import compile_library
from hilo_cli.ocp.transcription import Transcription

ARMIJO, MIN_STEP = 1e-4, 1e-6  # sufficient decrease of the merit function; the smallest step tried
# qrqp's iterations a QP (its default: 1000): a warm QP changes a few constraints; one started from every bound
# active (IPOPT's multipliers as they come) took 63 s on the robust CSTR. A QP that fails fails its step
QP_MAX_ITER = 200
# above this many variables the linearization's C (one expanded expression) is compiled without optimization:
# gcc -O3 took 347 s on the robust CSTR's (3026 variables), against 38 s with it at -O0 (15 ms a step against 13)
PLAIN_LINEARIZATION = 1000
NO_OPT = """#if defined(__clang__)
#define HILO_NO_OPT __attribute__((optnone))
#elif defined(__GNUC__)
#define HILO_NO_OPT __attribute__((optimize("O0")))
#else
#define HILO_NO_OPT
#endif
HILO_NO_OPT """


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

    def __init__(self, tr: Transcription, groups, tol: float, max_iter: int, compile_c: bool):
        self.tol, self.max_iter = tol, max_iter
        nw, ng, npar = tr.nlp["x"].shape[0], tr.nlp["g"].shape[0], tr.nlp["p"].shape[0]
        fns = list(self._iteration(tr, groups))
        if compile_c:
            with tempfile.TemporaryDirectory() as tmp:
                cg = ca.CodeGenerator("hilo_esqp.c", {"with_header": False})
                for fn in fns:
                    cg.add(fn)
                cg.generate(tmp + os.sep)
                source = Path(tmp, "hilo_esqp.c").read_text()
            if nw > PLAIN_LINEARIZATION:
                source = _unoptimized(source, "hilo_lin")
            lib = compile_library({"hilo_esqp.c": source}, "hilo_esqp.c", "hilo_esqp.so", FLAGS)
            fns = [ca.external(fn.name(), str(lib)) for fn in fns]
        self.compiled = compile_c
        # the iteration: (w, lam_x, lam_g, p) -> (w + dw, lam_x, lam_g of the QP, f, l1 violation at w + dw, the
        # KKT residuals there, f, l1 violation and grad f . dw at w); the merit: (w, p) -> (f, l1 violation)
        self.args = [np.zeros(n) for n in (nw, nw, ng, npar)]
        self.res = [np.zeros(n) for n in (nw, nw, ng, 1, 1, 1, 1, 1, 1, 1, 1, 1)]
        self.m_args, self.m_res = [np.zeros(nw), self.args[3]], [np.zeros(1), np.zeros(1)]
        # the functions and their buffers live as long as this object (a trigger alone does not hold them)
        self._bound = [_bind(fns[0], self.args, self.res), _bind(fns[1], self.m_args, self.m_res)]
        self.trigger, self.merit = self._bound[0][2], self._bound[1][2]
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
    def _iteration(tr: Transcription, groups) -> tuple[ca.Function, ca.Function]:
        # long: the linearization, the per-interval elimination, the QP and the expansion, built once
        nw, ng, npar = tr.nlp["x"].shape[0], tr.nlp["g"].shape[0], tr.nlp["p"].shape[0]
        fg = ca.Function("fg", [tr.nlp["x"], tr.nlp["p"]], [tr.nlp["f"], tr.nlp["g"]]).expand()
        ws, ps, ls = ca.SX.sym("w", nw), ca.SX.sym("p", npar), ca.SX.sym("lam_g", ng)
        fs, gs = fg(ws, ps)
        lin = ca.Function("hilo_lin", [ws, ps, ls], [fs, gs, ca.gradient(fs, ws), ca.jacobian(gs, ws),
                                                ca.hessian(fs + ca.dot(ls, gs), ws)[0]])
        v_all = np.concatenate([v for v, _ in groups])
        e_all = np.concatenate([r for _, r in groups])
        free = np.setdiff1d(np.arange(nw), v_all)
        rest = np.setdiff1d(np.arange(ng), e_all)
        pos = np.full(nw, -1)
        pos[free] = np.arange(len(free))
        nF = len(free)
        W, LX, LG, P = ca.MX.sym("w", nw), ca.MX.sym("lam_x", nw), ca.MX.sym("lam_g", ng), ca.MX.sym("p", npar)
        f0, g, grad, J, H = lin(W, P, LG)
        row_cols = _row_columns(lin.sparsity_out(3))
        # dw = T dF + t with T = E_F + E_V blockdiag(M_k) S: one dense solve per interval (CasADi's sparse QR)
        blocks, Ms, ts, sel_rows, sel_cols = [], [], [], [], []
        cols_of = [sorted({c for i in r for c in row_cols[i] if pos[c] >= 0}) for _, r in groups]
        width = max(len(c) for c in cols_of) + 1  # one solve function for all intervals (its C is ~7k lines)
        for (v, r), cols in zip(groups, cols_of):
            A = ca.densify(J[r.tolist(), v.tolist()])
            blocks.append(A)
            rhs = ca.horzcat(ca.DM(tr.lbg[r]) - g[r.tolist()], -J[r.tolist(), cols], ca.DM.zeros(len(v), width - 1
                                                                                                  - len(cols)))
            X = _block_solve(len(v), width)(A, ca.densify(rhs))[:, :len(cols) + 1]
            ts.append(X[:, 0])
            Ms.append(X[:, 1:])
            sel_rows.extend(range(len(sel_cols), len(sel_cols) + len(cols)))
            sel_cols.extend(int(pos[c]) for c in cols)
        S = ca.DM(ca.Sparsity.triplet(len(sel_cols), nF, sel_rows, sel_cols), 1.0)
        EV = ca.DM(ca.Sparsity.triplet(nw, len(v_all), v_all.tolist(), list(range(len(v_all)))), 1.0)
        EF = ca.DM(ca.Sparsity.triplet(nw, nF, free.tolist(), list(range(nF))), 1.0)
        T = EF + ca.mtimes(EV, ca.mtimes(ca.diagcat(*Ms), S))
        t = ca.mtimes(EV, ca.vertcat(*ts))
        Hr = ca.mtimes(T.T, ca.mtimes(H, T))
        gr = ca.mtimes(T.T, grad + ca.mtimes(H, t))
        JR = J[rest.tolist(), :]
        Ar = ca.mtimes(JR, T)
        off = g[rest.tolist()] + ca.mtimes(JR, t)
        qp = ca.conic("qp", "qrqp", {"h": Hr.sparsity(), "a": Ar.sparsity()},
                      {**qp_options("qrqp"), "max_iter": QP_MAX_ITER})
        wF = W[free.tolist()]
        sol = qp(h=Hr, g=gr, a=Ar, lba=ca.DM(tr.lbg[rest]) - off, uba=ca.DM(tr.ubg[rest]) - off,
                 lbx=ca.DM(tr.lbw[free]) - wF, ubx=ca.DM(tr.ubw[free]) - wF, lam_x0=LX[free.tolist()],
                 lam_a0=LG[rest.tolist()])
        dw = ca.mtimes(T, sol["x"]) + t
        # the collocation rows' multipliers: the QP's stationarity in V_k, one transposed solve per interval
        stat = (ca.mtimes(H, dw) + grad)[v_all.tolist()] + ca.mtimes(J[rest.tolist(), v_all.tolist()].T,
                                                                     sol["lam_a"])
        lam_E, at = [], 0
        for (v, _), A in zip(groups, blocks):
            rhs = ca.horzcat(stat[at:at + len(v)], ca.DM.zeros(len(v), width - 1))
            lam_E.append(-_block_solve(len(v), width)(A.T, rhs)[:, 0])
            at += len(v)
        ER = ca.DM(ca.Sparsity.triplet(ng, len(rest), rest.tolist(), list(range(len(rest)))), 1.0)
        EE = ca.DM(ca.Sparsity.triplet(ng, len(e_all), e_all.tolist(), list(range(len(e_all)))), 1.0)
        W1 = W + dw
        LG1 = ca.mtimes(ER, sol["lam_a"]) + ca.mtimes(EE, ca.vertcat(*lam_E))
        LX1 = ca.mtimes(EF, sol["lam_x"])
        # at the new point: the merit function's terms and the KKT residuals, from the same linearization code
        f1, g1, grad1, J1, _ = lin(W1, P, LG1)
        du, pr, prx, comp = kkt_terms(tr, W1, g1, grad1, J1, LX1, LG1)
        lb, ub = ca.DM(np.clip(tr.lbg, -BIG, BIG)), ca.DM(np.clip(tr.ubg, -BIG, BIG))
        v0, v1 = (_violation(gk, lb, ub) for gk in (g, g1))
        outs = [W1, LX1, LG1, f1, v1, du, pr, prx, comp, f0, v0, ca.dot(grad, dw)]
        # dense: the buffer interface writes nonzeros only (lam_x is structurally zero at the values V)
        iteration = ca.Function("hilo_esqp", [W, LX, LG, P], [ca.densify(o) for o in outs])
        fm, gm = lin(W, P, ca.DM.zeros(ng))[:2]  # the line search's merit terms, from the same code
        merit = ca.Function("hilo_merit", [W, P], [fm, _violation(gm, lb, ub)])
        return iteration, merit

    def solve(self, w0: np.ndarray, lx0: np.ndarray, lg0: np.ndarray, p: np.ndarray):
        """SQP steps from (w0, lam_x0, lam_g0) until the KKT residuals meet the tolerance or max_iter; a step
        that does not decrease the l1 merit function f + rho |violation|_1 enough is halved (Armijo), as
        CasADi's sqpmethod does."""
        with np.errstate(over="ignore", invalid="ignore"):  # a diverging trial point is judged, not warned of
            return self._iterate(w0, lx0, lg0, p)

    def _iterate(self, w0, lx0, lg0, p):
        # long: the iteration loop with its backtracking line search
        w, lx, lg, P = self.args
        w[:], lx[:], lg[:], P[:] = w0, lx0, lg0, p
        wr, lxr, lgr, f1, v1, du, pr, prx, comp, f0, v0, gdw = self.res
        rho = 0.0
        buf = self._bound[0][1]
        for it in range(1, self.max_iter + 1):
            self.trigger()
            if buf.ret() != 0:  # qrqp failed: the C function returns early and its outputs are the previous call's
                return w, lx, lg, float("nan"), False, "QP_Failed", it
            if not (np.isfinite(f0[0]) and np.isfinite(v0[0]) and np.isfinite(gdw[0]) and np.all(np.isfinite(wr))):
                return w, lx, lg, float(f0[0]), False, "Non_Finite_Step", it
            if np.isfinite(f1[0]) and np.isfinite(v1[0]) and du[0] <= self.tol and pr[0] <= self.tol and \
                    prx[0] <= self.accept and comp[0] <= self.accept:
                return wr, lxr, lgr, float(f1[0]), True, "Solve_Succeeded", it
            rho = max(rho, 1.1 * float(np.max(np.abs(lgr), initial=0.0)))
            phi0, slope = f0[0] + rho * v0[0], gdw[0] - rho * v0[0]
            alpha, phi = 1.0, f1[0] + rho * v1[0]
            while not (np.isfinite(phi) and phi <= phi0 + ARMIJO * alpha * min(slope, 0.0)):
                alpha *= 0.5
                if alpha < MIN_STEP:
                    return w, lx, lg, float(f0[0]), False, "Search_Direction_Becomes_Too_Small", it
                np.add(w, alpha * (wr - w), out=self.m_args[0])
                self.merit()
                phi = self.m_res[0][0] + rho * self.m_res[1][0]
            if alpha == 1.0:
                w[:], lx[:], lg[:] = wr, lxr, lgr
            else:
                w += alpha * (wr - w)
                lx += alpha * (lxr - lx)
                lg += alpha * (lgr - lg)
        return w, lx, lg, float(f0[0]), False, "Maximum_Iterations_Exceeded", self.max_iter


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


def _unoptimized(source: str, name: str) -> str:
    """The generated C with CasADi function ``name``'s C function marked to be compiled without optimization
    (CasADi heads each function with a comment '/* name:(...'); unchanged where that is not found."""
    at = source.find(f"/* {name}:(")
    at = source.find("static int casadi_f", at) if at >= 0 else -1
    return source if at < 0 else source[:at] + NO_OPT + source[at:]


def _bind(fn: ca.Function, args, res):
    """(fn, its buffer over these arrays, the trigger that evaluates fn into ``res``)."""
    buf, trigger = fn.buffer()
    for i, a in enumerate(args):
        buf.set_arg(i, memoryview(a))
    for i, r in enumerate(res):
        buf.set_res(i, memoryview(r))
    return fn, buf, trigger


_SOLVES: dict = {}


def _block_solve(n: int, m: int) -> ca.Function:
    """X = A^-1 B for a dense n x n A and n x m B, as one function (one copy in the generated C, however many
    intervals call it)."""
    if (n, m) not in _SOLVES:
        A, B = ca.SX.sym("A", n, n), ca.SX.sym("B", n, m)
        _SOLVES[n, m] = ca.Function(f"block_solve_{n}_{m}", [A, B], [ca.solve(A, B)])
    return _SOLVES[n, m]


def _row_columns(sp: ca.Sparsity) -> list[list[int]]:
    """For each row, the columns of its structural nonzeros."""
    colptr, rowind = sp.get_ccs()
    out: list[list[int]] = [[] for _ in range(sp.size1())]
    for c in range(sp.size2()):
        for k in range(colptr[c], colptr[c + 1]):
            out[rowind[k]].append(c)
    return out
