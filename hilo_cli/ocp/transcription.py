"""Builder: the NMPC's optimal control problem transcribed by multiple (or single) shooting into an NLP.

Decision variables, stage by stage k = 0..N-1: x_k, then z_k (DAEs), u_k (only k < Nc: the input is held
after the control horizon), the collocation values V_k, the interval dt_k (when optimized) and the slacks
of soft path constraints; then x_N, z_N and the terminal slacks. Constraints per stage: x_0 = x_hat (k = 0),
the algebraic equations at the node, path constraints (with inputs at k = 0..N-1, without at k = 1..N),
the collocation equations and the gap x_{k+1} - F(x_k, ...) = 0 (listed first in each stage); then the
terminal constraints. The cost is
sum_k l(t_k, x_k, z_k, u_k, p, dt_k) + e(t_N, x_N, z_N, p) + the slack penalties. Every entry of w and g
carries a label (stage, kind, index) so that a solution can be shifted by one stage for the warm start.
Single shooting keeps only the inputs (and intervals, slacks) as variables: the states are the step
function applied from x_0, and their bounds become constraints. Smaller, denser QPs: on small problems the
fastest choice for the SQP method.

Scaling (a `scale:` on states, algebraic variables or inputs): the NLP's variables are value/scale, and the
gap and collocation rows of the states are divided by the state's scale; ``w_scale`` turns a solution back
into physical units (w * w_scale). Without scales the NLP is the unscaled one, expression for expression.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from hilo_cli.model.discretization import Collocation, step_function
from hilo_cli.model.dynamic_model import DynamicModel
from hilo_cli.ocp.constraints import Constraints
from hilo_cli.ocp.layout import Layout
from hilo_cli.ocp.objective import ControlObjective


class Transcription:
    """``fix_x0``: x_0 is the parameter itself rather than a variable held by an equality (fewer variables;
    fatrop's structure detection wants the variable)."""

    def __init__(self, model: DynamicModel, objective: ControlObjective, ctrl, fix_x0: bool = False):
        m = self.model = model
        N = self.N = ctrl.horizon
        Nc = self.Nc = ctrl.control_horizon or N
        self.free_dt = ctrl.free_dt
        disc = m.discretization
        self.colloc = m.time == "continuous" and disc.method == "collocation"
        self.uses_rootfinder = bool(m.nz and not self.colloc)
        self.collocation = Collocation(m, disc.degree, disc.scheme, disc.substeps) if self.colloc else None
        self._step = None if self.colloc else step_function(m)
        self._x0p, self._pp, t0p = ca.MX.sym("x0", m.nx), ca.MX.sym("p", m.np_), ca.MX.sym("t0")
        self._uprev = ca.MX.sym("u_prev", m.nu)
        self._rates = objective.rates
        self._sx, self._su, self._sz = m.scales("x"), m.scales("u"), m.scales("z")
        self.scaled = bool(np.any(self._sx != 1) or np.any(self._su != 1) or np.any(self._sz != 1))
        self._symbols: dict = {}  # id of a physical expression -> the NLP's (scaled) symbol behind it
        X = self._X = [self._var(f"x_{k}", self._sx) for k in range(N + 1)]
        # single shooting: the states are expressions of x_0 and the inputs, not variables
        self.single = ctrl.transcription == "single_shooting"
        self.fix_x0 = fix_x0 or self.single
        if self.fix_x0:
            X[0] = self._x0p
        self._Z = [self._var(f"z_{k}", self._sz) for k in range(N + 1)]
        self._U = [self._var(f"u_{k}", self._su) for k in range(Nc)]
        self.w, self.g = Layout(), Layout()
        self._galg = ca.Function("galg", [m.t, m.x, m.z, m.u, m.p], [m.g])
        self._objective = objective
        self.slack_idx: list[np.ndarray] = []
        self.x_idx, self.u_idx, self.dt_idx = [], [], []
        xlb, xub = m.bounds["x"]
        self._bounded = np.flatnonzero(np.isfinite(xlb) | np.isfinite(xub)).tolist()
        J, t = 0, t0p
        for k in range(N):
            J, t = self._stage(k, J, t)
        J = self._end(J, t)
        self.x_idx = np.array(self.x_idx)  # rows x_0..x_N, or x_1..x_N when x_0 is fixed
        self.u_idx = np.array(self.u_idx)
        self.dt_idx = np.array(self.dt_idx, dtype=int)
        self.w_scale = self._scales_of(self.w.labels)
        lbw, ubw = self.w.bounds()
        self.lbw, self.ubw = lbw / self.w_scale, ubw / self.w_scale
        self.lbg, self.ubg = self.g.bounds()
        self.nlp = {"x": ca.vertcat(*self.w.parts), "p": ca.vertcat(self._x0p, self._pp, t0p, self._uprev), "f": J,
                    "g": ca.vertcat(*self.g.parts)}
        # the predicted states x_0..x_N (columns) from the decision variables, for either transcription
        self.states = ca.Function("states", [self.nlp["x"], self.nlp["p"]], [ca.horzcat(*X)])
        self.equality = [bool(lo == hi) for lo, hi in zip(self.lbg, self.ubg)]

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
        table = {"x": self._sx, "u": self._su, "z": self._sz}
        if self.collocation is not None:
            table["v"] = np.tile(np.concatenate([self._sx, self._sz]), self.collocation.nv // max(m.nx + m.nz, 1))
        return np.array([table[name][j] if name in table else 1.0 for _, name, j in labels], dtype=float)

    def _rows(self, residual, with_z: bool = False):
        """State rows (gaps, collocation residuals) divided by the state's scale."""
        if not self.scaled:
            return residual
        sc = self._sx if not with_z else np.tile(np.concatenate([self._sx, np.ones(self.model.nz)]),
                                                   residual.shape[0] // max(self.model.nx + self.model.nz, 1))
        return residual / ca.DM(sc)

    def _stage(self, k: int, J, t):
        """Stage k's variables, constraints and cost (added to J); returns J and the time at stage k + 1."""
        m, w, g, X, Z, pp = self.model, self.w, self.g, self._X, self._Z, self._pp
        xlb, xub = m.bounds["x"]
        bounded, path = self._bounded, self._objective.path
        if self.single:
            if k > 0 and bounded:
                g.add(X[k][bounded], k, "xbound", xlb[bounded], xub[bounded])
        elif k > 0 or not self.fix_x0:
            free_inf = np.full(m.nx, np.inf)
            self.x_idx.append(w.add(self._symbol(X[k]), k, "x", -free_inf if k == 0 else xlb,
                                    free_inf if k == 0 else xub))
        if m.nz:
            w.add(self._symbol(Z[k]), k, "z", *m.bounds["z"])
        if k < self.Nc:
            self.u_idx.append(w.add(self._symbol(self._U[k]), k, "u", *m.bounds["u"]))
        uk = self._U[min(k, self.Nc - 1)]
        V = None
        if self.colloc:
            vs = self._scales_of([(k, "v", j) for j in range(self.collocation.nv)])
            V = self._var(f"v_{k}", vs)
            w.add(self._symbol(V), k, "v", -np.inf, np.inf)
        if self.free_dt is not None:
            dtk = ca.MX.sym(f"dt_{k}")
            self.dt_idx.append(w.add(dtk, k, "dt", self.free_dt.min, self.free_dt.max)[0])
        else:
            dtk = m.dt
        # the gap first: fatrop's structure detection reads each stage's constraints in this order
        if self.colloc:
            res, xf, _ = self.collocation.equations(X[k], V, uk, pp, t, dtk)
        else:
            xf = self._step(X[k], Z[k], uk, pp, t, dtk)[0]
        if self.single:
            X[k + 1] = xf
        else:
            g.add(self._rows(X[k + 1] - xf), k, "gap", 0.0, 0.0)
        if self.colloc:
            g.add(self._rows(res, with_z=True), k, "coll", 0.0, 0.0)
        if k == 0 and not self.fix_x0:
            g.add(self._rows(X[0] - self._x0p), 0, "init", 0.0, 0.0)
        if m.nz:
            g.add(self._galg(t, X[k], Z[k], uk, pp), k, "alg", 0.0, 0.0)
        if path.n:
            rows = path.uses_input if k == 0 else np.ones(path.n, dtype=bool)
            J = J + self._constrain(path, rows, path.fn(t, X[k], Z[k], uk, pp, dtk), k, "path0" if k == 0 else "path")
        J = J + self._objective.stage(t, X[k], Z[k], uk, pp, dtk)
        if self._rates is not None and self._rates.any and k < self.Nc:
            du = uk - (self._U[k - 1] if k > 0 else self._uprev)
            J = J + self._rates.cost(du)
            rb = self._rates.bounds
            if rb.n:
                J = J + self._constrain(rb, np.ones(rb.n, dtype=bool), rb.fn(du), k, "rate")
        return J, t + dtk

    def _end(self, J, t):
        """The end of the horizon: x_N (z_N), the path constraints without inputs, the terminal constraints
        and cost (added to J)."""
        m, w, g, N, pp = self.model, self.w, self.g, self.N, self._pp
        XN, ZN, Ulast = self._X[N], self._Z[N], self._U[self.Nc - 1]
        xlb, xub = m.bounds["x"]
        path, final = self._objective.path, self._objective.final
        if self.single:
            if self._bounded:
                g.add(XN[self._bounded], N, "xbound", xlb[self._bounded], xub[self._bounded])
        else:
            self.x_idx.append(w.add(self._symbol(XN), N, "x", *m.bounds["x"]))
        if m.nz:
            w.add(self._symbol(ZN), N, "z", *m.bounds["z"])
            g.add(self._galg(t, XN, ZN, Ulast, pp), N, "alg", 0.0, 0.0)
        if path.n and (~path.uses_input).any():
            J = J + self._constrain(path, ~path.uses_input, path.fn(t, XN, ZN, Ulast, pp, 0.0), N, "pathN")
        if final.n:
            J = J + self._constrain(final, np.ones(final.n, dtype=bool), final.fn(t, XN, ZN, pp), N, "final")
        return J + self._objective.terminal(t, XN, ZN, pp)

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
        vals = {"x": x0, "z": z0, "u": m.u_rest}
        if self.collocation is not None:
            vals["v"] = np.array(self.collocation.guess(x0, z0)).ravel()
        out = np.zeros(len(self.w.labels))
        lbw, ubw = self.lbw, self.ubw
        for i, (k, name, j) in enumerate(self.w.labels):
            if name in vals:
                out[i] = vals[name][j]
            elif name == "dt":
                out[i] = np.clip(m.dt, lbw[i], ubw[i])
        return out / self.w_scale
