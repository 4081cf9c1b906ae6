"""The generated dual active-set solver reports infeasibility (status 2) on states infeasible by a known margin,
and never on feasible states just inside the feasible set, in single and double precision, from a cold start and
from a warm start left by a feasible solve.

The reference is independent of the solver: eps*(x), the least uniform relaxation of every constraint (input box
and state rows) that makes the QP at x feasible, is a linear program (scipy's HiGHS). It is convex and piecewise
linear along a ray x = t d, so Newton's method from the right (its slope from the LP's duals) gives a state with
eps* in [margin, 1.05 margin]: infeasible by at least the margin."""

import shutil

import numpy as np
import pytest
from scipy.optimize import linprog

from hilo_cli.control.condensing import condense_controller
from hilo_cli.embedded.binding import load_generated
from hilo_cli.embedded.codegen import Settings
from hilo_cli.loop.problem import load_problem

from helpers import PROBLEMS

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")

MARGINS = (1e-4, 1e-3, 1e-2, 1e-1)
HALF = np.array([0.5, 0.1, 1.5])  # the benchmark's box of states: the directions are scaled like it


class Relaxation:
    """eps*(x) = min eps s.t. u_lb - eps <= U <= u_ub + eps, lb(x) - eps <= E U <= ub(x) + eps, and its slope
    along d: d eps*/dt at x = t d, from the duals of the bound rows."""

    def __init__(self, qp):
        nv = qp.H.shape[0]
        C = np.vstack([np.eye(nv), qp.E])
        m = C.shape[0]
        self.qp, self.nv = qp, nv
        self.A = np.block([[C, -np.ones((m, 1))], [-C, -np.ones((m, 1))]])
        self.cost = np.zeros(nv + 1)
        self.cost[-1] = 1.0

    def __call__(self, x, d=None):
        qp = self.qp
        lb, ub = qp.bounds(x)
        b = np.concatenate([qp.u_ub, ub, -qp.u_lb, -lb])
        rows = np.isfinite(b)  # an infinite bound is no row
        r = linprog(self.cost, A_ub=self.A[rows], b_ub=b[rows], bounds=[(None, None)] * (self.nv + 1),
                    method="highs")
        assert r.status == 0, r.message
        if d is None:
            return r.fun
        z = np.zeros(self.nv)
        db = np.concatenate([z, qp.L @ d, z, -qp.L @ d])[rows]  # b(t d) = b(0) + t db
        return r.fun, float(r.ineqlin.marginals @ db)


def state_at_margin(eps, d, margin):
    """t d with eps*(t d) in [margin, 1.05 margin] (None if eps* stays below margin on the ray). Newton from the
    right on a convex function never crosses the root, so every iterate stays infeasible by the margin."""
    t = 1.0
    while eps(t * d) < margin:
        t *= 2.0
        if t > 1e6:
            return None
    for _ in range(60):
        f, slope = eps(t * d, d)
        if f <= 1.05 * margin:
            return t * d
        t -= (f - margin) / slope
    raise AssertionError("no convergence")


def violation(qp, U, x):
    lb, ub = qp.bounds(x)
    EU = qp.E @ U
    return max(0.0, np.max(EU - ub), np.max(lb - EU), np.max(U - qp.u_ub), np.max(qp.u_lb - U))


@pytest.fixture(scope="module")
def cases(qp):
    """Per margin, states infeasible by it along random rays (two seeds) and the axes of psi and omega; and, per
    ray, a state just inside: the boundary state (eps* = 0) scaled back by 1e-3, whose eps* is negative by
    convexity since eps*(0) < 0."""
    eps = Relaxation(qp)
    assert eps(np.zeros(3)) < -0.05
    dirs = [rng.normal(size=3) * HALF for seed in (1, 2) for rng in [np.random.default_rng(seed)] for _ in range(5)]
    dirs += [np.array(v, float) * HALF for v in ((0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1))]
    out = {m: [] for m in MARGINS}
    inside = []
    for d in dirs:
        edge = state_at_margin(eps, d, 1e-9)
        assert edge is not None
        inside.append(edge * (1 - 1e-3))
        for m in MARGINS:
            out[m].append(state_at_margin(eps, d, m))
    for x in inside:  # what a float board receives is still feasible
        assert eps(x.astype(np.float32).astype(float)) < -1e-6
    return out, inside


@pytest.mark.parametrize("precision", ["single", "double"])
def test_infeasible_by_a_margin_is_reported_cold_and_warm(qp, cases, precision):
    solver = load_generated(qp, "inf_" + precision, Settings(precision=precision))
    real = np.float32 if precision == "single" else np.float64  # the box as the solver holds it
    lo, hi = qp.u_lb.astype(real), qp.u_ub.astype(real)
    by_margin, inside = cases
    for m in MARGINS:
        for x, x_in in zip(by_margin[m], inside):
            for warm in (False, True):
                solver.init()
                if warm:  # the warm start a feasible solve leaves behind
                    assert solver.solve(0.9 * x_in)[1] == 0
                U, status, iters = solver.solve(x)
                assert status == 2, (m, x, warm, status, iters)
                assert np.all(U >= lo) and np.all(U <= hi)


@pytest.mark.parametrize("precision", ["single", "double"])
def test_feasible_just_inside_is_solved(qp, cases, precision):
    solver = load_generated(qp, "ins_" + precision, Settings(precision=precision))
    tol = 1e-4 if precision == "single" else 1e-6
    _, inside = cases
    for x in inside:
        solver.init()
        U, status, _ = solver.solve(x)
        assert status == 0, x
        assert violation(qp, U, x) <= tol
    for x in inside:  # one warm start from the other
        U, status, _ = solver.solve(x)
        assert status == 0 and violation(qp, U, x) <= tol


def other_qps():
    """Problems of other shapes than the lateral car: two inputs and a state bound, a badly scaled double
    integrator (R = 0.01, N 30), an affine model (a set point that is no equilibrium)."""
    from test_condensing import AFFINE
    from test_multi_input_embedded import SPEC as TWO_INPUTS

    from helpers import problem_from_text

    return {"two_inputs": (condense_controller(problem_from_text(TWO_INPUTS)), np.array([3.0, 1.0, 2.0])),
            "double_integrator": (condense_controller(load_problem(PROBLEMS / "lmpc_double_integrator.yaml")),
                                  np.array([3.0, 1.5])),
            "affine": (condense_controller(problem_from_text(AFFINE)), np.array([2.0, 0.6]))}


@pytest.mark.parametrize("name", ["two_inputs", "double_integrator", "affine"])
@pytest.mark.parametrize("precision", ["single", "double"])
def test_the_status_is_right_on_other_problems(name, precision):
    """Random states of a box around each problem's feasible set, classified by eps* (the LP): every feasible
    one (eps* < -1e-6) is solved (status 0, within tolerance), every infeasible one (eps* > 1e-4) reported
    infeasible, cold and warm (the states in a row, each from the last one's working set)."""
    qp, half = other_qps()[name]
    eps = Relaxation(qp)
    solver = load_generated(qp, f"{name}_{precision}", Settings(precision=precision))
    tol = 1e-4 if precision == "single" else 1e-6
    rng = np.random.default_rng(7)
    seen = {0: 0, 2: 0}
    for warm in (False, True):
        solver.init()
        for _ in range(60):
            x = (rng.uniform(-1, 1, size=len(half)) * half).astype(np.float32).astype(float)
            e = eps(x)
            if -1e-6 <= e <= 1e-4:
                continue  # too close to the boundary for the tolerance to tell
            if not warm:
                solver.init()
            U, status, _ = solver.solve(x)
            assert status == (0 if e < 0 else 2), (x, e, status)
            if status == 0:
                assert violation(qp, U, x) <= tol
            seen[status] += 1
    assert seen[0] >= 20 and seen[2] >= 10  # both kinds of state were there
