"""`solver: auto` on an NMPC whose NLP is a QP (a linear time-invariant model, a quadratic cost, linear
constraints): the same NLP, condensed onto its free variables and solved exactly as one QP a sample.

The transcription (ocp/transcription.py, x_0 a parameter) is expanded to SX and checked: the objective
quadratic and the constraints affine jointly in the variables w and the parameters theta = (x_0, u_prev), and
nothing depending on the time t_0 (the model's parameters are fixed at their values). Then

    f = 1/2 w'H w + (c0 + C theta)'w + ...,    g = J w + g0 + G theta,

the equality rows (gaps, collocation equations, input copies) determine the dependent variables (states,
algebraic and collocation values) from the free ones U (the inputs, and the slacks of soft rows):
w = S U + s0 + T theta through one sparse LU of their block. What is left is a dense QP in U with the
dependent variables' bounds and the inequality rows as its rows: the collocation values, carried as variables
by the NLP, cost nothing at run time. Its optimum is the NLP's optimum (no discretization or formulation
changes), solved by the generated dual active-set C solver (the code of `hilo codegen`, warm started; needs a
C compiler, x_0 as the only parameter and one input block a stage) or else by DAQP on the dense QP when U is
small. Larger or other problems keep auto's NLP modes (control/solver_auto.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from hilo_cli.control.condensing import CondensedQP
from hilo_cli.control.lmpc_auto import CONDENSED_MAX_INPUTS, GENERATED_MAX_GRAM, compile_refusal, host_settings
from hilo_cli.control.qp_options import qp_options

MAX_CONDENSED_ENTRIES = 20_000_000  # the dense map S (dependent x free variables): 160 MB


@dataclass
class LinearQuadratic:
    """The NLP as a parametric QP, and its condensed form in the free variables."""

    H: np.ndarray  # nU x nU
    F: np.ndarray  # nU x ntheta: the linear term F theta + f0
    f0: np.ndarray
    E: np.ndarray  # rows x nU: lb0 + L theta <= E U <= ub0 + L theta
    lb0: np.ndarray
    ub0: np.ndarray
    L: np.ndarray
    u_lb: np.ndarray  # the free variables' own bounds
    u_ub: np.ndarray
    S: np.ndarray  # nw x nU: w = S U + s0 + T theta
    s0: np.ndarray
    T: np.ndarray
    cost: ca.Function  # (w, theta) -> the NLP's objective

    def primal(self, U: np.ndarray, theta: np.ndarray) -> np.ndarray:
        return self.S @ U + self.s0 + self.T @ theta


def linear_model(model) -> bool:
    """The cheap test before any NLP is expanded: dx/dt (or x+) and the algebraic residuals affine in
    (x, z, u) with constant coefficients, and the model not time-variant."""
    if model.time_variant:
        return False
    v = ca.vertcat(model.x, model.z, model.u)
    exprs = ca.vertcat(model.f, model.g)
    return not ca.depends_on(exprs, model.t) and bool(ca.is_linear(exprs, v))


def free_variable(label: tuple) -> bool:
    """Inputs ('u', 'u.<node>') and the slacks of soft rows ('s<row name>') are free; states, algebraic and
    collocation values and input copies ('x', 'z', 'v', 'uc') follow from them through the equality rows."""
    return label[1].split(".")[0] == "u" or label[1].startswith("s")


def _sparse(dm) -> sp.csc_matrix:
    return sp.csc_matrix(ca.DM(dm).sparse())


def extract(tr, p_values: np.ndarray, rate: bool):  # long: the QP's data, then its checks
    """(H, C, c0, J, Gth, g00, cost) of the NLP over theta = x_0 (and u_prev where ``rate``), cost(w, theta)
    its objective, or a reason why the NLP is not a QP of that form."""
    nlp = ca.Function("nlp", [tr.nlp["x"], tr.nlp["p"]], [tr.nlp["f"], tr.nlp["g"]])
    try:
        nlp = nlp.expand()
    except RuntimeError:
        return "its functions do not expand to SX"
    m = tr.model
    w = ca.SX.sym("w", nlp.size1_in(0))
    x0, t0, up = ca.SX.sym("x0", m.nx), ca.SX.sym("t0"), ca.SX.sym("u_prev", m.nu)
    f, g = nlp(w, ca.vertcat(x0, ca.DM(p_values), t0, up))
    if ca.depends_on(ca.vertcat(f, g), t0):
        return "it depends on the time (references, time-variant terms)"
    if not rate and ca.depends_on(ca.vertcat(f, g), up):
        return "it depends on the previous input"
    th = ca.vertcat(x0, up) if rate else x0
    wt = ca.vertcat(w, th)
    if not ca.is_quadratic(f, wt) or not ca.is_linear(g, wt):
        return "its cost is not quadratic or its constraints are not linear"
    c = ca.gradient(f, w)
    zero = [ca.DM.zeros(w.shape[0]), ca.DM.zeros(th.shape[0])]
    data = ca.Function("qp_data", [w, th], [ca.jacobian(c, w), ca.jacobian(c, th), c, ca.jacobian(g, w),
                                             ca.jacobian(g, th), g])
    H, C, c0, J, Gth, g00 = data(*zero)
    return _sparse(H), np.array(ca.densify(C)), np.array(c0).ravel(), _sparse(J), \
        np.array(ca.densify(Gth)), np.array(g00).ravel(), ca.Function("qp_cost", [w, th], [f])


def condense_nlp(tr, p_values: np.ndarray, rate: bool):  # long: the elimination, the cost, then the rows
    """A LinearQuadratic of the transcription ``tr``, or the reason it has none."""
    labels = tr.w.labels
    free = np.array([free_variable(lab) for lab in labels])
    eq = np.asarray(tr.lbg == tr.ubg)
    dep, ind = np.flatnonzero(~free), np.flatnonzero(free)
    if int(eq.sum()) != len(dep):
        return f"{int(eq.sum())} equality rows for {len(dep)} dependent variables"
    if len(dep) * max(len(ind), 1) > MAX_CONDENSED_ENTRIES:
        return f"{len(dep)} x {len(ind)} entries to condense, over {MAX_CONDENSED_ENTRIES:,}"
    got = extract(tr, p_values, rate)
    if isinstance(got, str):
        return got
    H, C, c0, J, Gth, g00, cost = got
    Je = J[np.flatnonzero(eq)]
    ED, EI = Je[:, dep].tocsc(), Je[:, ind].toarray()
    try:
        lu = spla.splu(ED)
    except RuntimeError:
        return "the equality rows do not determine the states"
    rhs = np.column_stack([EI, Gth[eq], g00[eq] - tr.lbg[eq]])
    sol = -lu.solve(rhs)
    if not np.all(np.isfinite(sol)) or np.max(np.abs(ED @ sol + rhs), initial=0.0) > 1e-8 * (
            1.0 + np.max(np.abs(rhs), initial=0.0)):
        return "the equality rows do not determine the states"
    nw, nU, nth = len(labels), len(ind), Gth.shape[1]
    S, T, s0 = np.zeros((nw, nU)), np.zeros((nw, nth)), np.zeros(nw)
    S[dep], T[dep], s0[dep] = sol[:, :nU], sol[:, nU:nU + nth], sol[:, -1]
    S[ind, np.arange(nU)] = 1.0
    HS = H @ S
    Hc = S.T @ HS
    Hc = 0.5 * (Hc + Hc.T)
    F = S.T @ (H @ T + C)
    f0 = S.T @ (H @ s0 + c0)
    rows, lb0, ub0, L = [], [], [], []
    lbw, ubw = tr.lbw, tr.ubw
    for i in dep:  # bounded dependent variables (the states' bounds)
        if np.isfinite(lbw[i]) or np.isfinite(ubw[i]):
            rows.append(S[i])
            lb0.append(lbw[i] - s0[i])
            ub0.append(ubw[i] - s0[i])
            L.append(-T[i])
    ineq = np.flatnonzero(~eq)
    if len(ineq):
        Ji = J[ineq]
        rows.extend(Ji @ S)
        lb0.extend(tr.lbg[ineq] - Ji @ s0 - g00[ineq])
        ub0.extend(tr.ubg[ineq] - Ji @ s0 - g00[ineq])
        L.extend(-(Ji @ T + Gth[ineq]))
    m = len(rows)
    return LinearQuadratic(Hc, F, f0, np.array(rows).reshape(m, nU), np.array(lb0), np.array(ub0),
                           np.array(L).reshape(m, nth), lbw[ind].copy(), ubw[ind].copy(), S, s0, T, cost)


def positive_definite(H: np.ndarray) -> bool:
    ev = np.linalg.eigvalsh(H) if H.size else np.ones(1)
    return bool(ev[0] > 1e-10 * max(ev[-1], 1e-300))


class GeneratedBackend:
    """hilo's generated dual active-set solver on the condensed QP (theta = x_0)."""

    kind = "generated C (dual active set, double)"

    def __init__(self, lq: LinearQuadratic, N: int, nx: int):
        from hilo_cli.embedded.binding import STATUS, load_generated

        nU = lq.H.shape[0]
        # Phi and Gamma only give the generated code its N (and nx); the loop reads states from w
        qp = CondensedQP(H=lq.H, F=lq.F, f0=lq.f0, u_lb=lq.u_lb, u_ub=lq.u_ub, E=lq.E, lb0=lq.lb0, ub0=lq.ub0,
                         L=lq.L, Phi=np.zeros(((N + 1) * nx, nx)), Gamma=np.zeros(((N + 1) * nx, nU)),
                         w=np.zeros((N + 1) * nx), const=np.zeros((nx, nx)), c1=np.zeros(nx), c0=0.0,
                         _nu=nU // N)
        self.solver = load_generated(qp, "hilo_nmpc_qp", host_settings(), "an NMPC whose NLP is a QP")
        self.solver.init()
        self.status_words = STATUS

    def reset(self) -> None:
        self.solver.init()

    def solve(self, theta: np.ndarray):
        U, status, iters = self.solver.solve(theta)
        return U, status == 0, self.status_words.get(status, f"status {status}"), iters


class DaqpBackend:
    """DAQP (CasADi) on the dense condensed QP, warm started from the last solution."""

    kind = "condensed QP, daqp"

    def __init__(self, lq: LinearQuadratic):
        self.lq = lq
        self._H, self._E = ca.DM(lq.H), ca.DM(lq.E)
        self.solver = ca.conic("nmpc_qp", "daqp", {"h": self._H.sparsity(), "a": self._E.sparsity()},
                               qp_options("daqp"))
        self.last = None

    def reset(self) -> None:
        self.last = None

    def solve(self, theta: np.ndarray):
        lq = self.lq
        shift = lq.L @ theta
        args = dict(h=self._H, g=lq.F @ theta + lq.f0, a=self._E, lba=lq.lb0 + shift, uba=lq.ub0 + shift,
                    lbx=lq.u_lb, ubx=lq.u_ub)
        if self.last is not None:
            args["x0"] = self.last
        sol = self.solver(**args)
        stats = self.solver.stats()
        U = np.array(sol["x"]).ravel()
        ok = bool(stats.get("success", False))
        self.last = U if ok else None
        return U, ok, str(stats.get("return_status", "solved" if ok else "failed")), int(stats.get("iter_count", -1))


class QPRoute:
    """The NLP solved as its condensed QP: ``solve(theta)`` -> (w, ok, status, iterations); ``label`` for
    summary.json's solver_mode."""

    def __init__(self, lq: LinearQuadratic, backend, rate: bool):
        self.lq, self.backend, self.rate = lq, backend, rate
        self.label = f"QP ({backend.kind}; the NLP is a QP: linear model, quadratic cost, linear constraints)"

    def reset(self) -> None:
        self.backend.reset()

    def theta(self, x0: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        return np.concatenate([x0, u_prev]) if self.rate else np.asarray(x0, float)

    def solve(self, x0: np.ndarray, u_prev: np.ndarray):
        th = self.theta(x0, u_prev)
        U, ok, status, iters = self.backend.solve(th)
        w = self.lq.primal(U, th)
        return w, float(self.lq.cost(w, th)), ok, ("Solve_Succeeded" if ok else status), iters


def qp_route(model, tr, p_values: np.ndarray) -> tuple[QPRoute | None, str]:
    """The QP route of an auto NMPC, or None and why not (a cheap refusal first: most NLPs are not QPs)."""
    if tr.free_dt is not None or tr.single or not tr.fix_x0:
        return None, "not a fixed-step multiple-shooting NLP"
    if not linear_model(model):
        return None, "the model is not linear"
    rate = tr.rates_any
    lq = condense_nlp(tr, p_values, rate)
    if isinstance(lq, str):
        return None, lq
    nU = lq.H.shape[0]
    if not positive_definite(lq.H):
        return None, "the condensed Hessian is singular (a free variable without a quadratic weight)"
    nr = nU + lq.E.shape[0]
    one_block = tr.tree is None and tr.Nc == tr.N and nU == tr.N * model.nu
    if not rate and one_block and nr * (nr + 1) // 2 <= GENERATED_MAX_GRAM and not compile_refusal():
        return QPRoute(lq, GeneratedBackend(lq, tr.N, model.nx), rate), ""
    if nU <= CONDENSED_MAX_INPUTS:
        return QPRoute(lq, DaqpBackend(lq), rate), ""
    return None, f"{nU} free variables: too many for the dense QP"
