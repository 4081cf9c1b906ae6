"""Builder: the NMPC's optimal control problem transcribed by multiple (or single) shooting into an NLP.

Decision variables, stage by stage k = 0..N-1: x_k, then z_k (DAEs), u_k (only k < Nc: the input is held
after the control horizon), the collocation values V_k, the interval dt_k (when optimized) and the slacks
of soft path constraints; then x_N, z_N and the terminal slacks. Constraints per stage: x_0 = x_hat (k = 0),
the algebraic equations at the node, path constraints (with inputs at k = 0..N-1, without at k = 1..N),
the collocation equations and the gap x_{k+1} - F(x_k, ...) = 0 (listed first in each stage); then the terminal constraints. The cost is
sum_k l(t_k, x_k, z_k, u_k, p, dt_k) + e(t_N, x_N, z_N, p) + the slack penalties. Every entry of w and g
carries a label (stage, kind, index) so that a solution can be shifted by one stage for the warm start.
Single shooting keeps only the inputs (and intervals, slacks) as variables: the states are the step
function applied from x_0, and their bounds become constraints. Smaller, denser QPs: on small problems the
fastest choice for the SQP method.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from hilo_cli.discretization import Collocation, step_function
from hilo_cli.dynamics import DynamicModel
from hilo_cli.objective import Constraints, ControlObjective


class Layout:
    """Labels of the entries of a stacked vector, for slicing and for the warm-start shift."""

    def __init__(self):
        self.labels: list[tuple] = []
        self.parts: list = []
        self.lb: list = []
        self.ub: list = []

    def add(self, expr, k: int, name: str, lb, ub) -> np.ndarray:
        start = len(self.labels)
        n = expr.shape[0]
        self.labels.extend((k, name, j) for j in range(n))
        self.parts.append(expr)
        self.lb.append(np.broadcast_to(np.asarray(lb, float), (n,)))
        self.ub.append(np.broadcast_to(np.asarray(ub, float), (n,)))
        return np.arange(start, start + n)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        if not self.lb:
            return np.zeros(0), np.zeros(0)
        return np.concatenate(self.lb), np.concatenate(self.ub)

    def shift_map(self) -> np.ndarray:
        """For each entry the index of the entry one stage later with the same name, else itself."""
        index = {lab: i for i, lab in enumerate(self.labels)}
        return np.array([index.get((k + 1, name, j), i) for i, (k, name, j) in enumerate(self.labels)], dtype=int)


class Transcription:
    """``fix_x0``: x_0 is the parameter itself rather than a variable held by an equality (fewer variables;
    fatrop's structure detection wants the variable)."""

    def __init__(self, model: DynamicModel, objective: ControlObjective, ctrl, fix_x0: bool = False):
        m = self.model = model
        N = self.N = ctrl.horizon
        Nc = self.Nc = ctrl.control_horizon or N
        free = ctrl.free_dt
        disc = m.discretization
        colloc = m.time == "continuous" and disc.method == "collocation"
        self.uses_rootfinder = bool(m.nz and not colloc)
        coll = Collocation(m, disc.degree, disc.scheme, disc.substeps) if colloc else None
        step = None if colloc else step_function(m)
        self.collocation = coll
        x0p, pp, t0p = ca.MX.sym("x0", m.nx), ca.MX.sym("p", m.np_), ca.MX.sym("t0")
        X = [ca.MX.sym(f"x_{k}", m.nx) for k in range(N + 1)]
        # single shooting: the states are expressions of x_0 and the inputs, not variables
        single = self.single = ctrl.transcription == "single_shooting"
        self.fix_x0 = fix_x0 = fix_x0 or single
        if fix_x0:
            X[0] = x0p
        Z = [ca.MX.sym(f"z_{k}", m.nz) for k in range(N + 1)]
        U = [ca.MX.sym(f"u_{k}", m.nu) for k in range(Nc)]
        w, g = self.w, self.g = Layout(), Layout()
        galg = ca.Function("galg", [m.t, m.x, m.z, m.u, m.p], [m.g])
        path, final = objective.path, objective.final
        free_inf = np.full(m.nx, np.inf)
        self.slack_idx: list[np.ndarray] = []
        J = 0
        t = t0p
        self.x_idx, self.u_idx, self.dt_idx = [], [], []
        xlb, xub = m.bounds["x"]
        bounded = np.flatnonzero(np.isfinite(xlb) | np.isfinite(xub)).tolist()
        for k in range(N):
            if single:
                if k > 0 and bounded:
                    g.add(X[k][bounded], k, "xbound", xlb[bounded], xub[bounded])
            elif k > 0 or not fix_x0:
                self.x_idx.append(w.add(X[k], k, "x", -free_inf if k == 0 else xlb, free_inf if k == 0 else xub))
            if m.nz:
                w.add(Z[k], k, "z", *m.bounds["z"])
            if k < Nc:
                self.u_idx.append(w.add(U[k], k, "u", *m.bounds["u"]))
            uk = U[min(k, Nc - 1)]
            V = None
            if colloc:
                V = ca.MX.sym(f"v_{k}", coll.nv)
                w.add(V, k, "v", -np.inf, np.inf)
            if free is not None:
                dtk = ca.MX.sym(f"dt_{k}")
                self.dt_idx.append(w.add(dtk, k, "dt", free.min, free.max)[0])
            else:
                dtk = m.dt
            # the gap first: fatrop's structure detection reads each stage's constraints in this order
            if colloc:
                res, xf, _ = coll.equations(X[k], V, uk, pp, t, dtk)
            else:
                xf = step(X[k], Z[k], uk, pp, t, dtk)[0]
            if single:
                X[k + 1] = xf
            else:
                g.add(X[k + 1] - xf, k, "gap", 0.0, 0.0)
            if colloc:
                g.add(res, k, "coll", 0.0, 0.0)
            if k == 0 and not fix_x0:
                g.add(X[0] - x0p, 0, "init", 0.0, 0.0)
            if m.nz:
                g.add(galg(t, X[k], Z[k], uk, pp), k, "alg", 0.0, 0.0)
            if path.n:
                rows = path.uses_input if k == 0 else np.ones(path.n, dtype=bool)
                J = J + self._constrain(path, rows, path.fn(t, X[k], Z[k], uk, pp, dtk), k,
                                        "path0" if k == 0 else "path")
            J = J + objective.stage(t, X[k], Z[k], uk, pp, dtk)
            t = t + dtk
        if single:
            if bounded:
                g.add(X[N][bounded], N, "xbound", xlb[bounded], xub[bounded])
        else:
            self.x_idx.append(w.add(X[N], N, "x", *m.bounds["x"]))
        if m.nz:
            w.add(Z[N], N, "z", *m.bounds["z"])
            g.add(galg(t, X[N], Z[N], U[Nc - 1], pp), N, "alg", 0.0, 0.0)
        if path.n and (~path.uses_input).any():
            J = J + self._constrain(path, ~path.uses_input, path.fn(t, X[N], Z[N], U[Nc - 1], pp, 0.0), N, "pathN")
        if final.n:
            J = J + self._constrain(final, np.ones(final.n, dtype=bool), final.fn(t, X[N], Z[N], pp), N, "final")
        J = J + objective.terminal(t, X[N], Z[N], pp)
        self.x_idx = np.array(self.x_idx)  # rows x_0..x_N, or x_1..x_N when x_0 is fixed
        self.u_idx = np.array(self.u_idx)
        self.dt_idx = np.array(self.dt_idx, dtype=int)
        self.lbw, self.ubw = w.bounds()
        self.lbg, self.ubg = g.bounds()
        self.nlp = {"x": ca.vertcat(*w.parts), "p": ca.vertcat(x0p, pp, t0p), "f": J, "g": ca.vertcat(*g.parts)}
        # the predicted states x_0..x_N (columns) from the decision variables, for either transcription
        self.states = ca.Function("states", [self.nlp["x"], self.nlp["p"]], [ca.horzcat(*X)])
        self.equality = [bool(lo == hi) for lo, hi in zip(self.lbg, self.ubg)]

    def _constrain(self, c: Constraints, rows: np.ndarray, gvec, k: int, name: str):
        """Add the chosen rows of a constraint block; soft rows get slacks. Returns their penalty."""
        hard = np.flatnonzero(rows & ~c.soft).tolist()
        soft = np.flatnonzero(rows & c.soft).tolist()
        penalty = 0
        if hard:
            self.g.add(gvec[hard], k, name, c.lb[hard], c.ub[hard])
        if soft:
            s = ca.MX.sym(f"s_{name}_{k}", len(soft))
            self.slack_idx.append(self.w.add(s, k, "s" + name, 0.0, c.soft_max[soft]))
            lo, hi = c.lb[soft], c.ub[soft]
            gs = gvec[soft]
            low_rows = np.flatnonzero(np.isfinite(lo)).tolist()
            high_rows = np.flatnonzero(np.isfinite(hi)).tolist()
            if low_rows:
                self.g.add(gs[low_rows] + s[low_rows], k, name + "_lo", lo[low_rows], np.inf)
            if high_rows:
                self.g.add(gs[high_rows] - s[high_rows], k, name + "_hi", -np.inf, hi[high_rows])
            penalty = ca.dot(ca.DM(c.soft_w2[soft]), s ** 2) + ca.dot(ca.DM(c.soft_w1[soft]), s)
        return penalty

    def initial_guess(self, x0: np.ndarray, z0: np.ndarray) -> np.ndarray:
        m = self.model
        vals = {"x": x0, "z": z0, "u": np.clip(np.zeros(m.nu), *m.bounds["u"])}
        if self.collocation is not None:
            vals["v"] = np.array(self.collocation.guess(x0, z0)).ravel()
        out = np.zeros(len(self.w.labels))
        lbw, ubw = self.lbw, self.ubw
        for i, (k, name, j) in enumerate(self.w.labels):
            if name in vals:
                out[i] = vals[name][j]
            elif name == "dt":
                out[i] = np.clip(m.dt, lbw[i], ubw[i])
        return out
