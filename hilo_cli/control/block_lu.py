"""Small sparse LU factorizations unrolled in SX, for the per-interval solves of control/eliminated_sqp.py.

A collocation interval's Jacobian dG_k/dV_k is a small square matrix (12 x 12 on the bike set point, half of it
structurally zero). CasADi's symbolic solve factorizes it by QR with every entry treated as nonzero, and a
transposed solve factorizes it again: 2 x 6,800 instructions an interval. An LU unrolled on the matrix's own
sparsity, whose factors serve the transposed solve too, takes 2,600 + 370 (20.5 against 85 us for the bike's
20 intervals, compiled).

Unrolled code cannot pivot at run time, so the row order is fixed when the function is built: partial pivoting
on the matrix at a reference point (the first step's initial guess). At run time each factorization reports
its largest multiplier |l_ik|; threshold pivoting (Duff, Erisman and Reid) accepts a pivot when no multiplier
below it exceeds 1/u, and a factorization that breaks the bound (here u = 1e-4) is not used: its SQP step fails
and IPOPT solves the sample, as for any failed step.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import scipy.linalg

MAX_MULTIPLIER = 1e4  # 1/u for threshold pivoting's u = 1e-4: beyond it the fixed row order is rejected


def pivot_order(A: np.ndarray) -> np.ndarray:
    """The row order partial pivoting picks for A (P A = L U), as indices into A's rows."""
    p, _, _ = scipy.linalg.lu(A)  # A = p l u, so p.T A = l u
    return np.argmax(p, axis=0)


class BlockLU:
    """For one sparsity pattern (rows already in pivot order): ``solve`` (A, b, B) -> (A^-1 [b B], the factors,
    the largest |multiplier|) and ``solve_t`` (factors, y) -> A^-T y, from the same factors."""

    def __init__(self, sp: ca.Sparsity, m: int, tag: str):
        n = sp.size1()
        A, b, B = ca.SX.sym("A", sp), ca.SX.sym("b", n), ca.SX.sym("B", n, m)
        nz = np.array(ca.DM(sp, 1.0).full(), dtype=bool)
        F = [[A[i, j] for j in range(n)] for i in range(n)]
        inv, mult = [], []
        for k in range(n):  # right-looking elimination, on the structural nonzeros and their fill only
            inv.append(1 / F[k][k])
            for i in range(k + 1, n):
                if not nz[i, k]:
                    continue
                F[i][k] = F[i][k] * inv[k]
                mult.append(ca.fabs(F[i][k]))
                for j in range(k + 1, n):
                    if nz[k, j]:
                        F[i][j] = F[i][j] - F[i][k] * F[k][j]
                        nz[i, j] = True
        self.pattern = nz
        cells = [(i, j) for j in range(n) for i in range(n) if nz[i, j]]
        factors = ca.vertcat(*[F[i][j] for i, j in cells], *inv)
        X = ca.horzcat(*[self._forward(F, inv, nz, ca.horzcat(b, B)[:, c]) for c in range(m + 1)])
        biggest = ca.mmax(ca.vertcat(*mult)) if mult else ca.SX(0)
        self.solve = ca.Function(f"block_lu_{tag}", [A, b, B], [X, factors, biggest])
        Fs, y = ca.SX.sym("F", factors.shape[0]), ca.SX.sym("y", n)
        G = [[ca.SX(0)] * n for _ in range(n)]
        for at, (i, j) in enumerate(cells):
            G[i][j] = Fs[at]
        self.solve_t = ca.Function(f"block_lu_t_{tag}", [Fs, y], [
            self._transposed(G, [Fs[len(cells) + k] for k in range(n)], nz, y)])

    @staticmethod
    def _forward(F, inv, nz, b):
        """A^-1 b from A = L U: L y = b, then U x = y."""
        x = [b[i] for i in range(len(F))]
        entry = lambda i, j: F[i][j] if nz[i, j] else None  # noqa: E731
        _sweep(x, True, entry)
        _sweep(x, False, entry, inv)
        return ca.vertcat(*x)

    @staticmethod
    def _transposed(F, inv, nz, b):
        """A^-T b from A = L U: U' y = b, then L' x = y."""
        x = [b[i] for i in range(len(F))]
        entry = lambda i, j: F[j][i] if nz[j, i] else None  # noqa: E731
        _sweep(x, True, entry, inv)
        _sweep(x, False, entry)
        return ca.vertcat(*x)


def _sweep(x: list, forward: bool, entry, inv=None) -> None:
    """A triangular solve in place: x_i -= sum_j entry(i, j) x_j over the j already done (j < i forward, j > i
    backward), then x_i *= inv_i where a diagonal's inverse is given (a unit diagonal otherwise)."""
    n = len(x)
    for i in (range(n) if forward else reversed(range(n))):
        for j in (range(i) if forward else range(i + 1, n)):
            c = entry(i, j)
            if c is not None:
                x[i] = x[i] - c * x[j]
        if inv is not None:
            x[i] = x[i] * inv[i]


_CACHE: dict = {}


def block_lu(sp: ca.Sparsity, m: int) -> BlockLU:
    """The (cached) factorization functions for pattern ``sp`` and m right-hand sides besides b: one copy in
    the generated C however many intervals share the pattern."""
    key = (sp.size1(), tuple(sp.colind()), tuple(sp.row()), m)
    if key not in _CACHE:
        _CACHE[key] = BlockLU(sp, m, str(len(_CACHE)))
    return _CACHE[key]
