"""Builder: the NMPC's optimal control problem transcribed by multiple (or single) shooting into an NLP.

Decision variables, stage by stage k = 0..N-1: x_k, then z_k (DAEs), u_k (only k < Nc: the input is held
after the control horizon), the collocation values V_k, the interval dt_k (when optimized) and the slacks
of soft path constraints; then x_N, z_N and the terminal slacks. Constraints per stage: x_0 = x_hat (k = 0),
the algebraic equations at the node, path constraints (with inputs at k = 0..N-1, without at k = 1..N),
the collocation equations and the gap x_{k+1} - F(x_k, ...) = 0 (listed first in each stage), the input-rate
bounds on du_k = u_k - u_{k-1} (k < Nc; u_{-1} is the parameter u_prev, the input applied at the previous
sample); then the terminal constraints. The cost is
sum_k l(t_k, x_k, z_k, u_k, p, dt_k) + du_k' S du_k + e(t_N, x_N, z_N, p) + the slack penalties, and the
NLP's parameter is (x_hat, p, t_0, u_prev). Every entry of w and g carries a label (stage, kind, index) so
that a solution can be shifted by one stage for the warm start. Single shooting keeps only the inputs (and
intervals, slacks) as variables: the states are the step function applied from x_0, and their bounds become
constraints. Smaller, denser QPs: on small problems the fastest choice for the SQP method.

Scaling (a `scale:` on states, algebraic variables or inputs): the NLP's variables are value/scale, and the
gap and collocation rows of the states are divided by the state's scale; ``w_scale`` turns a solution back
into physical units (w * w_scale). Without scales the NLP is the unscaled one, expression for expression.

Multi-stage (a scenario tree, ocp/scenario_tree.py): the horizon is built along every leaf, each node's
variables, constraints and costs once. A node's stage cost and rate term are weighted by its probability, a
leaf's terminal cost by its weight; slack penalties are not weighted (a soft bound costs the same in every
scenario). A node's own constraints see the parameters of the branch that reached it (the root: the nominal
ones). Labels of nodes other than node 0 carry '.<node>', so node 0's chain is the nominal prediction and the
warm-start shift keeps every branch on its own.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from hilo_cli.model.discretization import Collocation, step_function
from hilo_cli.model.dynamic_model import DynamicModel
from hilo_cli.ocp.constraints import Constraints
from hilo_cli.ocp.layout import Layout
from hilo_cli.ocp.objective import ControlObjective
from hilo_cli.ocp.scenario_tree import Leaf


class Transcription:
    """``fix_x0``: x_0 is the parameter itself rather than a variable held by an equality (fewer variables;
    fatrop's structure detection wants the variable)."""

    def __init__(self, model: DynamicModel, objective: ControlObjective, ctrl, fix_x0: bool = False):
        m = self.model = model
        N = self.N = ctrl.horizon
        self.Nc = ctrl.control_horizon or N
        self.free_dt = ctrl.free_dt
        disc = m.discretization
        self.colloc = m.time == "continuous" and disc.method == "collocation"
        self.uses_rootfinder = bool(m.nz and not self.colloc)
        self.collocation = Collocation(m, disc.degree, disc.scheme, disc.substeps) if self.colloc else None
        self._step = None if self.colloc else step_function(m)
        self._x0p, self._pp, t0p = ca.MX.sym("x0", m.nx), ca.MX.sym("p", m.np_), ca.MX.sym("t0")
        self._uprev = ca.MX.sym("u_prev", m.nu)
        self._objective, self._rates, self.tree = objective, objective.rates, objective.scenarios
        self.rates_any = self._rates is not None and bool(self._rates.any)  # u_prev is then a parameter
        self._sx, self._su, self._sz = m.scales("x"), m.scales("u"), m.scales("z")
        self.scaled = bool(np.any(self._sx != 1) or np.any(self._su != 1) or np.any(self._sz != 1))
        self._symbols: dict = {}  # id of a physical expression -> the NLP's (scaled) symbol behind it
        self._combo_params: dict = {}  # a tree combination -> its parameter vector
        # single shooting: the states are expressions of x_0 and the inputs, not variables
        self.single = ctrl.transcription == "single_shooting"
        self.fix_x0 = fix_x0 or self.single
        self.leaves = self.tree.leaves(N) if self.tree is not None else [Leaf([0] * (N + 1), [-1] * N, 1.0)]
        self._prob: dict = {}  # (stage, node) -> probability
        for leaf in self.leaves:
            for k, node in enumerate(leaf.nodes):
                self._prob[k, node] = self._prob.get((k, node), 0.0) + leaf.weight
        self._X, self._Z, self._U = {}, {}, {}  # (stage, node) -> physical expression
        if self.colloc:  # the collocation values' scales, the same in every interval
            self._v_scale = self._scales_of([(0, "v", j) for j in range(self.collocation.nv)])
        self._seen: set = set()
        self.w, self.g = Layout(), Layout()
        self._galg = ca.Function("galg", [m.t, m.x, m.z, m.u, m.p], [m.g])
        self.slack_idx: list[np.ndarray] = []
        self.x_idx, self.u_idx, self.dt_idx = [], [], []
        self._margins: list = []  # (g, lb, ub) of the path constraints of every node, for the worst margin
        xlb, xub = m.bounds["x"]
        self._bounded = np.flatnonzero(np.isfinite(xlb) | np.isfinite(xub)).tolist()
        J = 0
        for leaf in self.leaves:
            t = t0p
            for k in range(N):
                J, t = self._stage(leaf, k, J, t)
            J = self._end(leaf, J, t)
        self.x_idx = np.array(self.x_idx)  # rows x_0..x_N, or x_1..x_N when x_0 is fixed
        self.u_idx = np.array(self.u_idx)
        self.dt_idx = np.array(self.dt_idx, dtype=int)
        self.w_scale = self._scales_of(self.w.labels)
        lbw, ubw = self.w.bounds()
        self.lbw, self.ubw = lbw / self.w_scale, ubw / self.w_scale
        self.lbg, self.ubg = self.g.bounds()
        self.nlp = {"x": ca.vertcat(*self.w.parts), "p": ca.vertcat(self._x0p, self._pp, t0p, self._uprev), "f": J,
                    "g": ca.vertcat(*self.g.parts)}
        args = [self.nlp["x"], self.nlp["p"]]
        # the predicted states x_0..x_N (columns) from the decision variables, for either transcription
        self.states = ca.Function("states", args, [self._chain(self.leaves[0])])
        self.leaf_states = ca.Function("leaf_states", args, [self._chain(leaf) for leaf in self.leaves])
        self.margin = None if not self._margins else ca.Function("margin", args, [ca.mmin(ca.vertcat(*[
            self._margin_rows(*m) for m in self._margins]))])
        self.equality = [bool(lo == hi) for lo, hi in zip(self.lbg, self.ubg)]

    @property
    def step_function(self) -> ca.Function | None:
        """The explicit step F(x, z, u, p, t0, dt) of each interval; None with collocation."""
        return self._step

    @staticmethod
    def _margin_rows(g, lb, ub):
        """How far each finite side of the rows lies inside its bound (negative: violated)."""
        lo, hi = np.flatnonzero(np.isfinite(lb)).tolist(), np.flatnonzero(np.isfinite(ub)).tolist()
        parts = ([g[lo] - ca.DM(lb[lo].reshape(-1, 1))] if lo else []) + \
            ([ca.DM(ub[hi].reshape(-1, 1)) - g[hi]] if hi else [])
        return ca.vertcat(*parts)

    def _chain(self, leaf: Leaf):
        return ca.horzcat(*[self._X[k, n] for k, n in enumerate(leaf.nodes)])

    def _var(self, name: str, scale: np.ndarray):
        """A block of NLP variables in physical units: the symbol itself, or symbol * scale (the symbol is
        what the NLP sees; ``_symbol`` finds it again)."""
        sym = ca.MX.sym(name, len(scale))
        if not self.scaled:
            return sym
        phys = sym * ca.DM(scale)
        self._symbols[id(phys)] = sym
        return phys

    def _symbol(self, expr):
        return self._symbols.get(id(expr), expr)

    def _scales_of(self, labels) -> np.ndarray:
        """The scale of every NLP variable by its label (collocation values take their variable's)."""
        m = self.model
        table = {"x": self._sx, "u": self._su, "uc": self._su, "z": self._sz}
        if self.collocation is not None:
            table["v"] = np.tile(np.concatenate([self._sx, self._sz]), self.collocation.nv // max(m.nx + m.nz, 1))
        kinds = [name.split(".")[0] for _, name, _ in labels]
        return np.array([table[kind][j] if kind in table else 1.0 for kind, (_, _, j) in zip(kinds, labels)],
                        dtype=float)

    def _rows(self, residual, with_z: bool = False):
        """State rows (gaps, collocation residuals) divided by the state's scale."""
        if not self.scaled:
            return residual
        sc = self._sx if not with_z else np.tile(np.concatenate([self._sx, np.ones(self.model.nz)]),
                                                   residual.shape[0] // max(self.model.nx + self.model.nz, 1))
        return residual / ca.DM(sc)

    def _rows_u(self, residual):
        return residual / ca.DM(self._su) if self.scaled else residual

    def _params(self, combo: int):
        """The parameter vector of a combination of the tree (-1: the nominal parameters)."""
        if combo < 0:
            return self._pp
        if combo not in self._combo_params:
            values = dict(zip(self.tree.index.tolist(), self.tree.values[combo]))
            self._combo_params[combo] = ca.vertcat(*[ca.MX(values[i]) if i in values else self._pp[i]
                                                     for i in range(self.model.np_)])
        return self._combo_params[combo]

    def _node(self, kind: str, k: int, node: int, n: int, scale):
        """The variables of a node, made on first use (x_0 may be the parameter itself)."""
        store = {"x": self._X, "z": self._Z, "u": self._U}[kind]
        if (k, node) not in store:
            if kind == "x" and k == 0 and self.fix_x0:
                store[k, node] = self._x0p
            else:
                store[k, node] = self._var(f"{kind}_{k}" + (f"_{node}" if node else ""), scale)
        return store[k, node]

    def _weighted(self, weight: float, expr):
        return expr if weight == 1.0 else weight * expr

    def _stage(self, leaf: Leaf, k: int, J, t):
        """Stage k of a leaf: the node's variables, constraints and cost (once per node) and the interval to
        the leaf's next node (once per child); returns J and the time at stage k + 1."""
        # long: one stage of one branch, its blocks in the order the structure-detecting solvers read
        m, w, g = self.model, self.w, self.g
        node, child = leaf.nodes[k], leaf.nodes[k + 1]
        new_node, new_child = ("node", k, node) not in self._seen, ("into", k + 1, child) not in self._seen
        self._seen.update({("node", k, node), ("into", k + 1, child)})
        tag, ctag = (f".{node}" if node else ""), (f".{child}" if child else "")
        xlb, xub = m.bounds["x"]
        bounded, path = self._bounded, self._objective.path
        Xk = self._node("x", k, node, m.nx, self._sx)
        Zk = self._node("z", k, node, m.nz, self._sz)
        kc = min(k, self.Nc - 1)
        uk = self._node("u", kc, leaf.nodes[kc], m.nu, self._su)
        pnode = self._params(leaf.combos[k - 1] if k > 0 else -1)
        if new_node:
            if self.single:
                if k > 0 and bounded:
                    g.add(Xk[bounded], k, "xbound", xlb[bounded], xub[bounded])
            elif k > 0 or not self.fix_x0:
                free_inf = np.full(m.nx, np.inf)
                idx = w.add(self._symbol(Xk), k, "x" + tag, -free_inf if k == 0 else xlb, free_inf if k == 0 else xub)
                if node == 0:
                    self.x_idx.append(idx)
            if m.nz:
                w.add(self._symbol(Zk), k, "z" + tag, *m.bounds["z"])
            if k < self.Nc:
                idx = w.add(self._symbol(uk), k, "u" + tag, *m.bounds["u"])
                if node == 0:
                    self.u_idx.append(idx)
        V = None
        if self.colloc and new_child:
            V = self._var(f"v_{k}" + (f"_{child}" if child else ""), self._v_scale)
            w.add(self._symbol(V), k, "v" + ctag, -np.inf, np.inf)
        if self.free_dt is not None:
            dtk = ca.MX.sym(f"dt_{k}")
            self.dt_idx.append(w.add(dtk, k, "dt", self.free_dt.min, self.free_dt.max)[0])
        else:
            dtk = m.dt
        pk = self._params(leaf.combos[k])
        if new_child:  # the gap first: fatrop's structure detection reads each stage's constraints in this order
            if self.colloc:
                res, xf, _ = self.collocation.equations(Xk, V, uk, pk, t, dtk)
            else:
                xf = self._step(Xk, Zk, uk, pk, t, dtk)[0]
            if self.single:
                self._X[k + 1, child] = xf
            else:
                g.add(self._rows(self._node("x", k + 1, child, m.nx, self._sx) - xf), k, "gap" + ctag, 0.0, 0.0)
            if self.colloc:
                g.add(self._rows(res, with_z=True), k, "coll" + ctag, 0.0, 0.0)
        if not new_node:
            return J, t + dtk
        if k == 0 and not self.fix_x0:
            g.add(self._rows(Xk - self._x0p), 0, "init", 0.0, 0.0)
        if m.nz:
            g.add(self._galg(t, Xk, Zk, uk, pnode), k, "alg" + tag, 0.0, 0.0)
        if path.n:
            rows = path.uses_input if k == 0 else np.ones(path.n, dtype=bool)
            gk = path.fn(t, Xk, Zk, uk, pnode, dtk)
            J = J + self._constrain(path, rows, gk, k, ("path0" if k == 0 else "path") + tag)
            if self.tree is not None and k > 0:
                self._margins.append((gk, path.lb, path.ub))
        prob = self._prob[k, node]
        J = J + self._weighted(prob, self._objective.stage(t, Xk, Zk, uk, pnode, dtk))
        if self.rates_any and k < self.Nc:
            # u_{k-1} enters stage k as a copy held by an equality: the rate term's curvature then stays inside
            # the stage (a Hessian of stage blocks, which the SQP's block-wise convexification needs)
            before = self._uprev
            if k > 0:
                before = self._var(f"uc_{k}" + (f"_{node}" if node else ""), self._su)
                w.add(self._symbol(before), k, "uc" + tag, -np.inf, np.inf)
                g.add(self._rows_u(before - self._U[k - 1, leaf.nodes[k - 1]]), k, "ucopy" + tag, 0.0, 0.0)
            du = uk - before
            J = J + self._weighted(prob, self._rates.cost(du))
            rb = self._rates.bounds
            if rb.n:
                J = J + self._constrain(rb, np.ones(rb.n, dtype=bool), rb.fn(du), k, "rate" + tag)
        return J, t + dtk

    def _end(self, leaf: Leaf, J, t):
        """The end of the horizon of a leaf: x_N (z_N), the path constraints without inputs, the terminal
        constraints and cost (added to J)."""
        m, w, g, N = self.model, self.w, self.g, self.N
        node = leaf.nodes[N]
        tag = f".{node}" if node else ""
        pp = self._params(leaf.combos[N - 1])
        XN = self._X[N, node]
        ZN = self._node("z", N, node, m.nz, self._sz)
        Ulast = self._U[self.Nc - 1, leaf.nodes[self.Nc - 1]]
        xlb, xub = m.bounds["x"]
        path, final = self._objective.path, self._objective.final
        if self.single:
            if self._bounded:
                g.add(XN[self._bounded], N, "xbound", xlb[self._bounded], xub[self._bounded])
        else:
            idx = w.add(self._symbol(XN), N, "x" + tag, *m.bounds["x"])
            if node == 0:
                self.x_idx.append(idx)
        if m.nz:
            w.add(self._symbol(ZN), N, "z" + tag, *m.bounds["z"])
            g.add(self._galg(t, XN, ZN, Ulast, pp), N, "alg" + tag, 0.0, 0.0)
        if path.n and (~path.uses_input).any():
            gN = path.fn(t, XN, ZN, Ulast, pp, 0.0)
            J = J + self._constrain(path, ~path.uses_input, gN, N, "pathN" + tag)
            if self.tree is not None:
                rows = np.flatnonzero(~path.uses_input).tolist()
                self._margins.append((gN[rows], path.lb[rows], path.ub[rows]))
        if final.n:
            J = J + self._constrain(final, np.ones(final.n, dtype=bool), final.fn(t, XN, ZN, pp), N, "final" + tag)
        return J + self._weighted(leaf.weight, self._objective.terminal(t, XN, ZN, pp))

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

    def parameters(self, x0: np.ndarray, p: np.ndarray, t: float, u_prev: np.ndarray) -> np.ndarray:
        """The NLP's parameter vector."""
        return np.concatenate([x0, p, [t], u_prev])

    def initial_guess(self, x0: np.ndarray, z0: np.ndarray) -> np.ndarray:
        m = self.model
        vals = {"x": x0, "z": z0, "u": m.u_rest, "uc": m.u_rest}
        if self.collocation is not None:
            vals["v"] = np.array(self.collocation.guess(x0, z0)).ravel()
        out = np.zeros(len(self.w.labels))
        lbw, ubw = self.lbw, self.ubw
        for i, (k, name, j) in enumerate(self.w.labels):
            kind = name.split(".")[0]
            if kind in vals:
                out[i] = vals[kind][j]
            elif name == "dt":
                out[i] = np.clip(m.dt, lbw[i], ubw[i])
        return out / self.w_scale
