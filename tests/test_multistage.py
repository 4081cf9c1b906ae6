"""Multi-stage robust NMPC: with one scenario it is the nominal NMPC; on a linear system with an uncertain
input gain it equals the scenario tree's least-squares problem written out by hand (inputs shared by the
leaves of a node, each leaf's states from its own realization, costs weighted by the leaves' weights)."""

import itertools

import numpy as np
import pytest

from hilo_cli.control.nmpc import NMPC
from tests.helpers import PROBLEMS, problem_from_text

N = 6
A = np.array([[1.0, 0.1], [-0.2, 0.9]])


def spec(scenarios: str = "", horizon: int = N) -> str:
    return f"""hilo: 1
name: ms
model:
  time: discrete
  dt: 0.1
  states: {{x1: {{}}, x2: {{}}}}
  inputs: {{u: {{}}}}
  parameters: {{b: 1.0, c: 0.5}}
  equations: |
    x1(k+1) = {A[0, 0]}*x1 + {A[0, 1]}*x2 + c*u
    x2(k+1) = {A[1, 0]}*x1 + {A[1, 1]}*x2 + b*u
controller:
  type: nmpc
  horizon: {horizon}
  stage_cost:
    - {{vars: [x1, x2], weight: [2.0, 1.0]}}
    - {{var: u, weight: 0.3}}
  terminal_cost:
    - {{vars: [x1, x2], weight: [4.0, 2.0]}}
{scenarios}"""


def tree_reference(x0, combos, weights, R):
    """The tree's unconstrained problem as linear least squares over the inputs of every node."""
    n = len(combos)
    leaves = list(itertools.product(range(n), repeat=R))
    wl = [np.prod([weights[d] for d in digits]) for digits in leaves]
    wl = np.array(wl) / np.sum(wl)
    nodes = sorted({(k, digits[:min(k, R)]) for digits in leaves for k in range(N)})
    col = {node: i for i, node in enumerate(nodes)}
    rows, rhs = [], []
    for digits, w in zip(leaves, wl):
        G, h = np.zeros((2, len(nodes))), x0.copy()  # x_k = h + G U along the leaf
        for k in range(N + 1):
            q = np.array([4.0, 2.0]) if k == N else np.array([2.0, 1.0])
            rows.append(np.sqrt(w * q)[:, None] * G)
            rhs.append(-np.sqrt(w * q) * h)
            if k == N:
                break
            j = col[(k, digits[:min(k, R)])]
            e = np.zeros(len(nodes))
            e[j] = 1.0
            rows.append(np.sqrt(w * 0.3) * e[None, :])
            rhs.append(np.zeros(1))
            b, c = combos[digits[min(k, R - 1)]]
            Bk = np.array([c, b])
            G = A @ G
            G[:, j] += Bk
            h = A @ h
    U, *_ = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)
    return {node: U[i] for node, i in col.items()}


def test_one_scenario_is_the_nominal_nmpc():
    nominal = problem_from_text(spec())
    single = problem_from_text(spec("  scenarios: {parameters: {b: [1.0]}}\n"))
    a = NMPC(nominal.model, nominal.objective, nominal.spec.controller)
    b = NMPC(single.model, single.objective, single.spec.controller)
    x = np.array([1.0, -0.5])
    for _ in range(3):
        ua, _ = a.solve(x)
        ub, info = b.solve(x)
        assert info.success
        np.testing.assert_allclose(b.predicted_inputs(), a.predicted_inputs(), atol=1e-8)
        x = A @ x + np.array([0.5, 1.0]) * ua[0]


@pytest.mark.parametrize("R, weights", [(1, None), (2, None), (1, [2.0, 1.0, 1.0])])
def test_tree_equals_the_hand_written_least_squares(R, weights):
    wtext = "" if weights is None else f", weights: {weights}"
    p = problem_from_text(spec(f"  scenarios: {{parameters: {{b: [1.0, 1.5, 0.6]}}, robust_horizon: {R}{wtext}}}\n"))
    mpc = NMPC(p.model, p.objective, p.spec.controller)
    x0 = np.array([1.0, -0.5])
    u, info = mpc.solve(x0)
    assert info.success
    ref = tree_reference(x0, [(1.0, 0.5), (1.5, 0.5), (0.6, 0.5)], weights or [1.0, 1.0, 1.0], R)
    assert u[0] == pytest.approx(ref[(0, ())], abs=1e-7)
    # the nominal chain (node 0 at every stage) is the first leaf's
    np.testing.assert_allclose(mpc.predicted_inputs()[:, 0], [ref[(k, (0,) * min(k, R))] for k in range(N)],
                               atol=1e-7)
    nominal = problem_from_text(spec())
    u_nom, _ = NMPC(nominal.model, nominal.objective, nominal.spec.controller).solve(x0)
    assert abs(u[0] - u_nom[0]) > 1e-3  # the tree does change the first move


def test_combine_list_pairs_the_values():
    p = problem_from_text(spec("  scenarios: {parameters: {b: [1.0, 1.5], c: [0.5, 0.2]}, combine: list}\n"))
    mpc = NMPC(p.model, p.objective, p.spec.controller)
    x0 = np.array([1.0, -0.5])
    u, _ = mpc.solve(x0)
    ref = tree_reference(x0, [(1.0, 0.5), (1.5, 0.2)], [1.0, 1.0], 1)
    assert u[0] == pytest.approx(ref[(0, ())], abs=1e-7)


def test_worst_margin_is_reported_per_step():
    text = spec("  scenarios: {parameters: {b: [1.0, 1.5, 0.6]}}\n").replace(
        "  terminal_cost:", "  constraints: ['x2 >= -0.6']\n  terminal_cost:")
    p = problem_from_text(text)
    mpc = NMPC(p.model, p.objective, p.spec.controller)
    x0 = np.array([1.0, -0.5])
    _, info = mpc.solve(x0)
    leaves = mpc.tr.leaf_states(mpc.last_solution, mpc.tr.parameters(x0, p.controller_model.p_values, 0.0,
                                                                      np.zeros(1)))
    x2 = np.array([np.array(leaf)[1, 1:] for leaf in leaves])  # x2 at stages 1..N of every leaf
    assert x2.shape == (3, N)
    assert info.extra["worst_margin"] == pytest.approx(np.min(x2 + 0.6), abs=1e-9)
    assert -1e-8 <= info.extra["worst_margin"] < 0.05  # the bound is active in some scenario


def test_every_scenario_of_the_robust_cstr_keeps_within_its_reported_slack():
    """T_R <= 140 is soft: in each scenario and stage the predicted T_R exceeds 140 by at most that node's
    slack (the slack the step reports as max_slack is the largest of them)."""
    from hilo_cli.loop.problem import load_problem

    p = load_problem(PROBLEMS / "cstr_robust.yaml", ["controller.solver.name=ipopt"])
    mpc = NMPC.from_problem(p)
    x = p.model.x0.copy()
    x[2] = 145.0  # too hot to get below 140 at once: the slacks are used
    _, info = mpc.solve(x)
    assert info.success
    tr, w = mpc.tr, mpc.last_solution
    slack = {(k, name.split(".")[1] if "." in name else "0"): w[i] for i, (k, name, j) in enumerate(tr.w.labels)
             if name.startswith("spath")}
    leaves = tr.leaf_states(w, tr.parameters(x, p.model.p_values, 0.0, mpc._u_prev0))
    worst = 0.0
    for leaf, X in zip(tr.leaves, leaves):
        T = np.array(X)[2]
        for k in range(1, tr.N + 1):
            excess = T[k] - 140.0
            assert excess <= slack[(k, str(leaf.nodes[k]))] + 1e-6
            worst = max(worst, excess)
    assert info.extra["max_slack"] == pytest.approx(max(slack.values()), abs=1e-9)
    assert info.extra["max_slack"] > 1.0 and worst == pytest.approx(info.extra["max_slack"], abs=1e-6)
    assert info.extra["worst_margin"] == pytest.approx(-info.extra["max_slack"], abs=1e-6)
