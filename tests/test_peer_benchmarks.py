"""The shipped do-mpc CSTR, batch bioreactor and cart-pole swing-up problems against the peers' recorded closed
loops.

The references are the runs of bench/peers/cstr_dompc.py (do-mpc 5.1.2's CSTR example),
bench/peers/batch_dompc.py (do-mpc's batch bioreactor example) and bench/peers/cartpole.py (rockit with IPOPT
and FATROP, do-mpc), written to bench/results/*.csv by those
modules in the bench venv: the same OCPs built by the peers, on their own plants (do-mpc's simulator, or a
CVODES plant of the module's own).
"""

import csv

import numpy as np
import pytest

from hilo_cli.loop.closed_loop import run_closed_loop
from hilo_cli.loop.metrics import closed_loop_cost
from hilo_cli.loop.problem import load_problem

from helpers import PROBLEMS, ROOT

RESULTS = ROOT / "bench" / "results"


def recorded(name: str, states: tuple, inputs: tuple):
    rows = list(csv.DictReader(open(RESULTS / name)))
    X = np.array([[float(r[s]) for s in states] for r in rows])
    U = np.array([[float(r[u]) for u in inputs] for r in rows[:-1]])
    return X, U


CSTR_STATES, CSTR_INPUTS = ("C_a", "C_b", "T_R", "T_K"), ("F", "Q_dot")


def dompc_cost(X, U, u0):
    """do-mpc's objective terms along its loop, counted as hilo counts its closed-loop cost: (C_b - 0.6)^2 at
    k = 0..49 plus set_rterm(F=0.1, Q_dot=1e-3) on the inputs scaled by 100 and 2000."""
    dU = np.diff(np.vstack([u0, U]), axis=0) / np.array([100.0, 2000.0])
    return float(np.sum((X[:-1, 1] - 0.6) ** 2) + np.sum(dU ** 2 @ np.array([0.1, 1e-3])))


def test_cstr_nominal_is_dompcs_closed_loop():
    """hilo's rate cost (do-mpc's rterm on scaled inputs, as a physical weight w/scale^2), scaling, Radau
    collocation of degree 2 and the linear soft constraint give do-mpc's closed loop (both start their
    rate terms from u0 = 0, do-mpc's default): the concentrations within 4e-6, the feed within 0.012, the cost within 2e-5 relative. The cooling
    Q_dot is a nearly flat direction of the NLP (its weight is 2.5e-10): hilo's own Q_dot moves by up to
    19 kW when IPOPT's tol goes from 1e-8 to 1e-12, and it stays within 21 kW (of 8500) of do-mpc's, T_R
    within 0.017 K. Both ride on the soft limit T_R <= 140 without crossing it."""
    p = load_problem(PROBLEMS / "cstr_nominal.yaml", [])
    res = run_closed_loop(p)
    assert res.success and res.steps == 50
    X, U = recorded("cstr_dompc_nominal.csv", CSTR_STATES, CSTR_INPUTS)
    dX, dU = np.abs(res.X - X).max(axis=0), np.abs(res.U - U).max(axis=0)
    assert dX[0] < 1e-5 and dX[1] < 1e-5
    assert dX[2] < 0.05 and dX[3] < 0.1
    assert dU[0] < 0.05 and dU[1] < 50
    ref = dompc_cost(X, U, np.zeros(2))
    assert closed_loop_cost(p, res) == pytest.approx(ref, rel=1e-4)
    assert 139.9 < res.X[:, 2].max() <= 140 + 1e-3 and X[:, 2].max() <= 140 + 1e-3
    assert abs(res.X[-1, 1] - 0.6) < 1e-4


def test_cstr_robust_keeps_clear_of_the_limit_as_dompc():
    """do-mpc's multi-stage NMPC (9 scenarios, robust horizon 1, the tree's costs averaged, every scenario's
    slack at full price) keeps the true plant 3.7 K below the soft limit (T_R max 136.28), where the nominal
    controller rides on it (139.99). hilo's scenario tree gives do-mpc's closed loop: C_a and C_b within
    1.6e-5, T_R max within 0.007 K, the cost within 3e-5 relative. The reference is do-mpc solved to IPOPT
    tol 1e-12: the robust NLP is so flat that at do-mpc's default 1e-8 its loop drifts to T_R max 136.11."""
    p = load_problem(PROBLEMS / "cstr_robust.yaml", [])
    res = run_closed_loop(p)
    assert res.success and res.steps == 50
    X, U = recorded("cstr_dompc_robust_tol12.csv", CSTR_STATES, CSTR_INPUTS)
    dX = np.abs(res.X - X).max(axis=0)
    # the measure: states within 1 % of their range along do-mpc's loop, inputs within 5 %
    assert np.all(dX / np.ptp(X, axis=0) < 0.01) and np.all(np.abs(res.U - U).max(axis=0) / np.ptp(U, axis=0) < 0.05)
    assert dX[0] < 5e-5 and dX[1] < 5e-5
    assert res.X[:, 2].max() == pytest.approx(X[:, 2].max(), abs=0.02)
    assert res.X[:, 2].max() < 136.5
    assert closed_loop_cost(p, res) == pytest.approx(dompc_cost(X, U, np.zeros(2)), rel=2e-4)


@pytest.mark.parametrize("peer", ["rockit_ipopt", "rockit_fatrop", "dompc"])
def test_cartpole_swings_up_as_the_peers_do(peer):
    """The same OCP (RK4 multiple shooting, N 50) solved by rockit (IPOPT, FATROP) and do-mpc: hilo's closed
    loop equals each within 2e-7 in the states and 3e-6 N in the force; the pendulum is upright from step
    30 on within 0.15 rad and within 0.005 at the end, the force saturates at 10 N, the cart stays within
    its bound."""
    p = load_problem(PROBLEMS / "cartpole_swingup.yaml", [])
    res = run_closed_loop(p)
    assert res.success and res.steps == 80
    X, U = recorded(f"cartpole_{peer}.csv", ("p", "theta", "dp", "dtheta"), ("F",))
    assert np.abs(res.X - X).max() < 1e-5
    assert np.abs(res.U - U).max() < 1e-4
    e = 10 * X[:-1, 0] ** 2 + 10 * (X[:-1, 1] - np.pi) ** 2 + 0.1 * X[:-1, 2] ** 2 + 0.1 * X[:-1, 3] ** 2 \
        + 0.01 * U[:, 0] ** 2
    assert closed_loop_cost(p, res) == pytest.approx(float(np.sum(e)), rel=1e-6)
    assert np.all(np.abs(res.X[30:, 1] - np.pi) < 0.15) and abs(res.X[-1, 1] - np.pi) < 0.005
    assert np.abs(res.U).max() == pytest.approx(10.0, abs=1e-6)
    assert np.abs(res.X[:, 0]).max() < 1.5


BATCH_STATES = ("X_s", "S_s", "P_s", "V_s")


@pytest.mark.parametrize("case", ["nominal", "robust"])
def test_batch_bioreactor_is_dompcs_closed_loop(case):
    """do-mpc's batch bioreactor example, nominal and as it ships (9 scenarios of Y_x and S_in, robust horizon 1),
    written as specs with nothing but the example's own settings: hilo's closed loop lies within 1 % of each
    state's range along do-mpc's loop and within 5 % of the feed's (the issue-14 measure of the robust CSTR).
    The biomass rides on its bound 3.7 from step ~60 in both (the robust loops 4e-5 and 5e-4 below it); the
    product at the end, what the objective maximizes, agrees to 1e-4 relative."""
    spec = "batch_bioreactor" + ("_robust" if case == "robust" else "")
    res = run_closed_loop(load_problem(PROBLEMS / f"{spec}.yaml", []))
    assert res.success and res.steps == 100
    X, U = recorded(f"batch_dompc_{case}.csv", BATCH_STATES, ("inp",))
    assert np.all(np.abs(res.X - X).max(axis=0) / np.ptp(X, axis=0) < 0.01)
    assert np.abs(res.U - U).max() / np.ptp(U) < 0.05
    assert res.X[-1, 2] == pytest.approx(X[-1, 2], rel=1e-4)
    for peak in (res.X[:, 0].max(), X[:, 0].max()):  # on the bound, never past it by more than the tolerance
        assert 3.7 - 1e-3 < peak <= 3.7 + 1e-4
