"""The eliminated SQP's reduced QP (control/eliminated_sqp.py) as SX functions on the exact sparsity.

With dV_k = t_k + M_k d(x_k, u_k) from each interval's LU, the full step is dw = T dF + t, T the identity on the
free variables F and the blocks M_k on the collocation values. The reduced QP has the Hessian T' H T, the
gradient T' (grad f + H t) and the rows J_R T of the remaining constraints R. Built as MX products of sparse
matrices these ran through CasADi's generic sparse kernels at run time (a fifth of a bike step); unrolled in SX
on H's, J's and T's structural nonzeros they are 12,700 instructions on the bike set point (34 us a step
faster), but gcc's time grows faster than their size: the robust CSTR's took minutes, so above UNROLLED the
same formulas are built in MX.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

# instructions of reduce and expand in SX (the bike set point: 18,000; the robust CSTR: 185,000, where gcc took
# minutes) beyond which they are MX products
UNROLLED = 40_000


def congruence(T, H):
    """T' H T for a symmetric H, its upper triangle the lower one's nodes (half the products)."""
    L = ca.tril(ca.mtimes(T.T, ca.mtimes(H, T)))
    return L + ca.tril(L, False).T


class Reduction:
    """``reduce`` (H, grad f, g, J, X) -> (T' H T, T' (grad f + H t), J_R T, g_R + J_R t), where X stacks the
    intervals' LU solutions [t_k M_k] (padded to one width); ``expand`` (dF, lam_R, H, grad f, J, X) ->
    (dw, the QP's stationarity in V, to be solved for the collocation rows' multipliers); ``scatter``
    (lam_R, lam_E, lam_F) -> (lam_g, lam_x) of the full NLP. Unrolled in SX up to UNROLLED instructions, MX
    products (CasADi's sparse kernels) above."""

    def __init__(self, nw: int, ng: int, groups, cols_of, free: np.ndarray, rest: np.ndarray, sparsity, width: int):
        self._build(ca.SX, nw, ng, groups, cols_of, free, rest, sparsity, width)
        self.size = self.reduce.n_instructions() + self.expand.n_instructions()
        self.unrolled = self.size <= UNROLLED
        rows = self.rows  # in SX either way: condensed_qp.py reads its constant entries
        if not self.unrolled:
            self._build(ca.MX, nw, ng, groups, cols_of, free, rest, sparsity, width)
            self.rows = rows

    def _build(self, kind, nw: int, ng: int, groups, cols_of, free: np.ndarray, rest: np.ndarray, sparsity,
               width: int) -> None:
        # long: the three functions, built on one T, the same formulas in SX or MX
        sp_g, sp_grad, sp_J, sp_H = sparsity
        v_all = np.concatenate([v for v, _ in groups])
        e_all = np.concatenate([r for _, r in groups])
        nF, nv = len(free), len(v_all)
        pos = np.full(nw, -1)
        pos[free] = np.arange(nF)
        H, J = kind.sym("H", sp_H), kind.sym("J", sp_J)
        grad, g = kind.sym("grad", sp_grad), kind.sym("g", sp_g)
        X = kind.sym("X", nv, width + 1)
        # T's nonzeros: 1 on the free variables, M_k's entries (of X, stored by column) on V_k
        rows, cols, src = list(map(int, free)), list(range(nF)), [-1] * nF
        t_rows, t_src = [], []
        at = 0
        for (v, _), cs in zip(groups, cols_of):
            for a, i in enumerate(v):
                t_rows.append(int(i))
                t_src.append(at + a)
                for b, c in enumerate(cs):
                    rows.append(int(i))
                    cols.append(int(pos[c]))
                    src.append((1 + b) * nv + at + a)
            at += len(v)
        order = np.lexsort((rows, cols))  # CasADi's nonzero order: by column, then row
        values = ca.vertcat(kind.ones(1), ca.vec(X))  # a 1, then X's entries: one gather for all of T
        T = kind(ca.Sparsity.triplet(nw, nF, [rows[o] for o in order], [cols[o] for o in order]),
                 values[[1 + src[o] if src[o] >= 0 else 0 for o in order]])
        t_order = np.argsort(t_rows)
        t = kind(ca.Sparsity.triplet(nw, 1, [t_rows[o] for o in t_order], [0] * len(t_rows)),
                 X.nz[[t_src[o] for o in t_order]])
        JR = J[rest.tolist(), :]
        self.rows = ca.Function("hilo_rows", [J, X], [ca.mtimes(JR, T)])  # for control/condensed_qp.py's test
        self.reduce = ca.Function("hilo_reduce", [H, grad, g, J, X], [
            congruence(T, H), ca.mtimes(T.T, grad + ca.mtimes(H, t)), ca.mtimes(JR, T),
            g[rest.tolist()] + ca.mtimes(JR, t)])
        dF, lam_R = kind.sym("dF", nF), kind.sym("lam_R", len(rest))
        dw = ca.densify(ca.mtimes(T, dF) + t)
        stat = (ca.mtimes(H, dw) + grad)[v_all.tolist()] + ca.mtimes(J[rest.tolist(), v_all.tolist()].T, lam_R)
        self.expand = ca.Function("hilo_expand", [dF, lam_R, H, grad, J, X], [dw, stat])
        lam_E, lam_F = kind.sym("lam_E", len(e_all)), kind.sym("lam_F", nF)
        where = np.empty(ng, dtype=int)  # row i of lam_g: its place in (lam_R, lam_E)
        where[rest] = np.arange(len(rest))
        where[e_all] = len(rest) + np.arange(len(e_all))
        self.scatter = ca.Function("hilo_scatter", [lam_R, lam_E, lam_F], [
            ca.vertcat(lam_R, lam_E)[where.tolist()], kind(ca.Sparsity.triplet(nw, 1, list(map(int, free)),
                                                                                 [0] * nF), lam_F)])
