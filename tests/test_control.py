"""Control formulations against independent references: python-control's LQR, an exact QP, analytic
steady states and optimal times, and cross-checks between solvers."""

import control
import numpy as np
import pytest

from hilo_cli.control.base import build_controller
from hilo_cli.loop.closed_loop import run_closed_loop
from hilo_cli.loop.problem import load_problem

from helpers import LQ_A, LQ_B, LQ_Q, LQ_R, PROBLEMS, bvls_reference, linear_spec, matrix_text, problem_from_text

A, B, Q, R = (np.array(M) for M in (LQ_A, LQ_B, LQ_Q, LQ_R))



LMPC = f"""  type: lmpc
  horizon: 10
  Q: {matrix_text(Q)}
  R: {matrix_text(R)}
  P: dare
  solver: {{name: SOLVER}}"""


@pytest.mark.parametrize("solver", ["daqp", "qpoases", "osqp", "qrqp", "hpipm"])
def test_unconstrained_linear_mpc_is_lqr(solver):
    K, _, _ = control.dlqr(A, B, Q, R)
    c = build_controller(problem_from_text(linear_spec(LMPC.replace("SOLVER", solver))))
    rng = np.random.default_rng(3)
    for _ in range(4):
        x = rng.normal(size=3)
        u, info = c.solve(x)
        assert info.success
        np.testing.assert_allclose(u, -K @ x, atol=1e-6)


@pytest.mark.parametrize("solver,atol", [("daqp", 1e-6), ("qpoases", 1e-6), ("hpipm", 1e-4)])
def test_linear_mpc_with_active_bounds_equals_exact_qp(solver, atol):
    """hpipm, an interior-point method, stops at its residual tolerance 1e-6 (it failed to set up before: an
    option it does not know, and a structure it cannot read from the sparse rows)."""
    _, P, _ = control.dlqr(A, B, Q, R)
    c = build_controller(problem_from_text(linear_spec(LMPC.replace("SOLVER", solver), "min: -0.4, max: 0.3")))
    lb, ub = np.array([-0.4, -np.inf]), np.array([0.3, np.inf])
    for x0 in ([3.0, -1.0, 2.0], [-2.5, 0.5, -1.0]):
        c.last = None
        u, info = c.solve(np.array(x0))
        assert info.success
        ref = bvls_reference(A, B, Q, R, P, np.array(x0), 10, lb, ub)
        assert np.sum(np.isclose(ref[:, 0], lb[0]) | np.isclose(ref[:, 0], ub[0])) >= 2  # the bounds bind
        np.testing.assert_allclose(c.predicted_inputs(), ref, atol=atol)


@pytest.mark.parametrize("solver", ["daqp", "qpoases", "qrqp", "osqp", "hpipm"])
def test_linear_mpc_with_weightless_states_equals_exact_qp(solver):
    """Q and P singular (no weight on x2, a terminal weight on x1 only): the QP is convex only where the
    dynamics hold. DAQP, the default, failed on it (status '0') and with it every step."""
    Qs, Ps = np.diag([2.0, 0.0, 0.5]), np.diag([4.0, 0.0, 0.0])
    spec = linear_spec(LMPC.replace("SOLVER", solver).replace(f"Q: {matrix_text(Q)}", f"Q: {matrix_text(Qs)}")
                       .replace("P: dare", f"P: {matrix_text(Ps)}"), "min: -0.4, max: 0.3")
    c = build_controller(problem_from_text(spec))
    lb, ub = np.array([-0.4, -np.inf]), np.array([0.3, np.inf])
    for x0 in ([3.0, -1.0, 2.0], [-2.5, 0.5, -1.0], [0.1, 0.2, -0.1]):
        c.last = None
        u, info = c.solve(np.array(x0))
        assert info.success, info.status
        ref = bvls_reference(A, B, Qs, R, Ps, np.array(x0), 10, lb, ub)
        np.testing.assert_allclose(c.predicted_inputs(), ref, atol=1e-6 if solver in ("daqp", "qpoases") else 1e-3)


def test_shipped_linear_mpc_problem():
    p = load_problem(PROBLEMS / "lmpc_double_integrator.yaml")
    res = run_closed_loop(p)
    assert res.success
    assert np.abs(res.X[-1]).max() < 1e-6
    assert np.isclose(res.X[:, 1].min(), -0.6, atol=1e-6)  # the speed limit is reached and held
    assert np.isclose(res.U[0, 0], -0.5)
    assert np.all(np.abs(res.U) <= 0.5 + 1e-9) and np.all(np.abs(res.X[:, 1]) <= 0.6 + 1e-9)


def test_discrete_lqr_gain_equals_python_control():
    K, _, _ = control.dlqr(A, B, Q, R)
    c = build_controller(problem_from_text(linear_spec(f"  type: lqr\n  Q: {matrix_text(Q)}\n  R: {matrix_text(R)}")))
    np.testing.assert_allclose(c.K, K, rtol=1e-8, atol=1e-10)


def cartpole_linearization(M=1.0, m=0.2, l=0.5, g=9.81):
    """The cart-pole of problems/lqr_cartpole.yaml linearized by hand at the upright equilibrium."""
    Ac = np.array([[0, 0, 1, 0], [0, 0, 0, 1], [0, m * g / M, 0, 0], [0, (M + m) * g / (l * M), 0, 0]])
    Bc = np.array([[0], [0], [1 / M], [1 / (l * M)]])
    return Ac, Bc


def test_lqr_on_the_linearized_cartpole_equals_python_control():
    Ac, Bc = cartpole_linearization()
    Qc, Rc = np.diag([10.0, 10.0, 1.0, 1.0]), np.array([[0.1]])
    p = load_problem(PROBLEMS / "lqr_cartpole.yaml")
    sysd = control.c2d(control.ss(Ac, Bc, np.eye(4), 0), 0.02, method="zoh")
    Kd, _, _ = control.dlqr(sysd.A, sysd.B, Qc, Rc)
    np.testing.assert_allclose(build_controller(p).K, Kd, rtol=1e-8)
    p = load_problem(PROBLEMS / "lqr_cartpole.yaml", ["controller.riccati=continuous"])
    Kc, _, _ = control.lqr(Ac, Bc, Qc, Rc)
    np.testing.assert_allclose(build_controller(p).K, Kc, rtol=1e-8)


def test_lqr_balances_the_nonlinear_cartpole():
    res = run_closed_loop(load_problem(PROBLEMS / "lqr_cartpole.yaml"))
    assert res.success
    np.testing.assert_allclose(res.X[-1], [0, np.pi, 0, 0], atol=1e-3)


def test_finite_horizon_lqr_equals_the_exact_open_loop_solution():
    """Applying K_0..K_5 in a closed loop reproduces the optimal input sequence of the 6-step LQ problem from
    x0 (the principle of optimality), solved exactly as a least-squares problem by scipy (helpers.bvls_reference
    with infinite bounds): hilo's closed loop against an independent solution."""
    P = np.diag([5.0, 4.0, 3.0])
    text = linear_spec(f"  type: lqr\n  Q: {matrix_text(Q)}\n  R: {matrix_text(R)}\n  horizon: 6\n  P: {matrix_text(P)}")
    text = text.replace("controller:", "simulation: {steps: 6}\ncontroller:")
    p = problem_from_text(text.replace("  inputs:", "  x0: {x1: 1, x2: -2, x3: 0.5}\n  inputs:"))
    res = run_closed_loop(p)
    ref = bvls_reference(A, B, Q, R, P, np.array([1.0, -2.0, 0.5]), 6, np.full(2, -np.inf), np.full(2, np.inf))
    assert res.success and res.steps == 6
    np.testing.assert_allclose(res.U, ref, atol=1e-9)


def fopdt(kp, ki, aw="clamping", steps=300, umax=1.5):
    return load_problem(PROBLEMS / "pid_fopdt.yaml", [f"controller.kp={kp}", f"controller.ki={ki}",
                                                       f"controller.anti_windup={aw}", f"simulation.steps={steps}",
                                                       f"model.inputs.u.max={umax}"])


def test_p_control_of_fopdt_has_the_analytic_offset():
    res = run_closed_loop(fopdt(0.8, 0.0))
    gain, kp, r = 2.0, 0.8, 1.0
    assert res.X[-1, 0] == pytest.approx(gain * kp * r / (1 + gain * kp), abs=1e-6)  # e = r / (1 + K kp)


def test_pi_control_of_fopdt_has_no_offset_and_anti_windup_helps():
    res = run_closed_loop(fopdt(0.8, 0.5))
    assert res.success
    assert res.X[-1, 0] == pytest.approx(1.0, abs=1e-6)
    assert np.all(res.U[:, 0] <= 1.5 + 1e-12) and np.all(res.U[:, 0] >= 0)
    assert res.U[0, 0] == pytest.approx(0.8)  # kp * e with e = 1, before any integral
    tight = {aw: run_closed_loop(fopdt(3.0, 3.0, aw, umax=0.6)) for aw in ("none", "clamping", "back_calculation")}
    overshoot = {aw: r.X[:, 0].max() - 1.0 for aw, r in tight.items()}
    assert overshoot["clamping"] < overshoot["none"] and overshoot["back_calculation"] < overshoot["none"]
    for r in tight.values():
        assert r.X[-1, 0] == pytest.approx(1.0, abs=1e-4)


def test_soft_constraint_solves_what_is_infeasible_when_hard():
    hard = run_closed_loop(load_problem(PROBLEMS / "soft_constraint_double_integrator.yaml",
                                        ["controller.constraints=['vel >= -0.3']"]))
    assert hard.status == "solver_failure"
    soft = run_closed_loop(load_problem(PROBLEMS / "soft_constraint_double_integrator.yaml"))
    assert soft.success
    slack = soft.extra["max_slack"]
    assert slack[0] == pytest.approx(0.25, abs=1e-6)  # -0.6 + 0.5*0.1 = -0.55 is the best next speed
    assert np.all(soft.X[7:, 1] >= -0.3 - 1e-6) and slack[6:].max() < 1e-8
    assert np.abs(soft.X[-1]).max() < 5e-3


def test_soft_constraint_slack_is_zero_when_the_hard_problem_is_feasible():
    over = ["model.x0={pos: 2, vel: 0}", "simulation.steps=30"]
    soft = run_closed_loop(load_problem(PROBLEMS / "soft_constraint_double_integrator.yaml", over))
    hard = run_closed_loop(load_problem(PROBLEMS / "soft_constraint_double_integrator.yaml",
                                        over + ["controller.constraints=['vel >= -0.3']"]))
    assert soft.success and hard.success
    assert soft.extra["max_slack"].max() < 1e-8
    assert np.isclose(hard.X[:, 1].min(), -0.3, atol=1e-6)  # the constraint is active
    np.testing.assert_allclose(soft.U, hard.U, atol=1e-6)


def test_trajectory_tracking_follows_the_ellipse():
    res = run_closed_loop(load_problem(PROBLEMS / "bike_trajectory.yaml"))
    assert res.success
    err = np.hypot(res.X[:, 0] - (30 - 14 * np.cos(res.t)), res.X[:, 1] - (30 - 16 * np.sin(res.t)))
    assert err.max() < 5e-3


def test_reference_table_gives_the_same_loop_as_the_expression(tmp_path):
    t = np.linspace(0, 10, 2001)
    np.savetxt(tmp_path / "ellipse.csv", np.column_stack([t, 30 - 14 * np.cos(t), 30 - 16 * np.sin(t)]),
               delimiter=",", header="time,px,py", comments="")
    text = (PROBLEMS / "bike_trajectory.yaml").read_text().replace("steps: 126", "steps: 30")
    tab = text.replace('ref: ["30 - 14*cos(t)", "30 - 16*sin(t)"]',
                       'ref: [{table: ellipse.csv, column: px}, {table: ellipse.csv, column: py}]')
    assert tab.count("ellipse.csv") == 4
    a = run_closed_loop(problem_from_text(text))
    b = run_closed_loop(problem_from_text(tab, base_dir=tmp_path))
    np.testing.assert_allclose(a.X, b.X, atol=2e-3)  # linear interpolation on a 5 ms grid
    np.testing.assert_allclose(b.refs["ref_px"], 30 - 14 * np.cos(b.t[:-1]), atol=1e-4)


def path_error(res, theta):
    return np.hypot(res.X[:-1, 0] - (30 - 14 * np.cos(theta)), res.X[:-1, 1] - (30 - 16 * np.sin(theta)))


def test_path_following_completes_the_lap():
    res = run_closed_loop(load_problem(PROBLEMS / "bike_path_following.yaml"))
    assert res.success
    theta = res.extra["theta"]
    assert np.all(np.diff(theta) >= 0.1 * 0.05 - 1e-9)  # the path speed stays above speed_min
    assert theta[-1] >= 2 * np.pi  # the end of the path (one lap) is reached
    assert path_error(res, theta).max() < 0.2  # the car stays within 0.2 m of its point on the path
    assert np.median(res.extra["theta_speed"][20:]) == pytest.approx(1.0, abs=0.05)  # near speed_ref
    np.testing.assert_allclose(res.refs["ref_px"], 30 - 14 * np.cos(theta), atol=1e-12)


def test_path_end_holds_the_last_point():
    res = run_closed_loop(load_problem(PROBLEMS / "bike_path_following.yaml",
                                       ["controller.path.end=6.283185307179586", "simulation.steps=200"]))
    assert res.success
    theta = res.extra["theta"]
    end = np.argmax(theta >= 2 * np.pi)
    assert end > 0
    th = np.minimum(theta, 2 * np.pi)
    assert path_error(res, th)[:end].max() < 0.2
    assert np.hypot(res.X[-1, 0] - 16, res.X[-1, 1] - 30) < 1e-2  # the car stops at the path's end point
    # the recorded references are what the controller tracked: held at the end point past the end
    np.testing.assert_allclose(res.refs["ref_px"], 30 - 14 * np.cos(th), atol=1e-12)
    np.testing.assert_allclose(res.refs["ref_py"][end:], 30.0, atol=1e-9)


def test_minimum_time_problem_finds_the_analytic_optimum():
    res = run_closed_loop(load_problem(PROBLEMS / "min_time_double_integrator.yaml"))
    assert res.success
    # bang-bang: T = 2 sqrt(d / a) = 4 s; elapsed time plus predicted remaining time stays there
    np.testing.assert_allclose(res.t[:-1] + res.extra["horizon_time"], 4.0, atol=1e-5)
    assert res.U[0, 0] == pytest.approx(-0.5, abs=1e-6)
    assert np.all(res.dt >= 1e-4 - 1e-12) and np.all(res.dt <= 1.0 + 1e-12)


def test_control_horizon_holds_the_input():
    from hilo_cli.control.nmpc import NMPC

    p = load_problem(PROBLEMS / "double_integrator_discrete.yaml", ["controller.control_horizon=3"])
    mpc = NMPC(p.model, p.objective, p.spec.controller)
    mpc.solve(np.array([2.0, 0.0]))
    u = mpc.predicted_inputs()[:, 0]
    assert len(u) == 30 and np.all(u[2:] == u[2]) and not np.isclose(u[0], u[2])


def test_time_variant_model_under_nmpc():
    """dx/dt = -x + u + sin(t): holding x at 0 takes u = -sin(t), which the controller finds."""
    text = """hilo: 1
name: tv
model:
  dt: 0.1
  states: {x: {}}
  inputs: {u: {}}
  equations: 'dx/dt = -x + u + sin(t)'
controller:
  type: nmpc
  horizon: 10
  stage_cost: [{var: x, weight: 100}, {var: u, weight: 1.0e-6}]
  terminal_cost: [{var: x, weight: 100}]
simulation: {steps: 60}
"""
    res = run_closed_loop(problem_from_text(text))
    assert res.success and np.abs(res.X[:, 0]).max() < 1e-3
    # u is held over each interval, so it equals minus the interval's mean of sin(t)
    t = res.t[:-1]
    mean_sin = (np.cos(t) - np.cos(t + 0.1)) / 0.1
    np.testing.assert_allclose(res.U[10:, 0], -mean_sin[10:], atol=2e-3)


@pytest.mark.parametrize("solver", ["ipopt", "fatrop", "sqpmethod"])
def test_every_solver_finds_the_exact_bike_closed_loop(solver):
    over = ["simulation.steps=50", "model.discretization.method=rk4", f"controller.solver.name={solver}"]
    res = run_closed_loop(load_problem(PROBLEMS / "bike_setpoint.yaml", over))
    assert res.success
    # a = 1 until v = 2 at step 40, then 0 (interior-point solvers stop ~1e-5 short at the degenerate switch)
    np.testing.assert_allclose(res.X[:, 2], np.minimum(0.05 * np.arange(51), 2.0), atol=5e-5)
    np.testing.assert_allclose(res.X[:, 1], 0.0, atol=1e-9)


def test_compiled_step_gives_the_same_loop(tmp_path, monkeypatch):
    monkeypatch.setenv("HILO_CACHE_DIR", str(tmp_path))
    over = ["simulation.steps=50", "model.discretization.method=rk4", "controller.solver.name=sqpmethod"]
    ref = run_closed_loop(load_problem(PROBLEMS / "bike_setpoint.yaml", over))
    comp = run_closed_loop(load_problem(PROBLEMS / "bike_setpoint.yaml", over + ["controller.solver.compile=true"]))
    assert comp.success
    np.testing.assert_allclose(comp.X, ref.X, atol=1e-8)
    assert len(list(tmp_path.glob("lib/*/hilo_step.so"))) == 1  # cached for the next run


def test_real_time_iteration_tracks_the_converged_loop():
    over = ["simulation.steps=60", "model.discretization.method=rk4", "controller.solver.name=sqpmethod",
            "controller.solver.real_time_iteration=true"]
    res = run_closed_loop(load_problem(PROBLEMS / "bike_setpoint.yaml", over))
    # one QP a sample at most: none once the shifted start (its x_N simulated) already meets the KKT conditions,
    # at the steady speed (from step 23)
    its = [i.iterations for i in res.infos]
    assert res.success and set(its) <= {0, 1} and its[:20] == [1] * 20
    np.testing.assert_allclose(res.X[:, 2], np.minimum(0.05 * np.arange(61), 2.0), atol=1e-6)


@pytest.mark.parametrize("solver", ["ipopt", "sqpmethod"])
def test_single_shooting_gives_the_multiple_shooting_loop(solver):
    for spec, over in (("bike_setpoint.yaml", ["simulation.steps=50", "model.discretization.method=rk4"]),
                       ("lmpc_double_integrator.yaml", None), ("bike_path_following.yaml",
                                                               ["simulation.steps=40", "model.discretization.method=rk4"])):
        if over is None:  # state bounds (|vel| <= 0.6) become constraints under single shooting
            text = (PROBLEMS / spec).read_text()
            text = text.replace("  type: lmpc\n  horizon: 30\n  Q: [1, 0.1]\n  R: 0.01\n  P: dare\n  solver: {name: daqp}",
                                "  type: nmpc\n  horizon: 30\n  stage_cost: [{vars: [pos, vel], weight: [1, 0.1]}, "
                                "{var: u, weight: 0.01}]")
            text = text.replace("steps: 120", "steps: 60").replace("  x0: {pos: 2, vel: 0}",
                                                                   "  x0: {pos: 2, vel: 0}\n  discretization: {method: rk4}")
            multi = problem_from_text(text + "\n")
            single = problem_from_text(text.replace("  type: nmpc", "  type: nmpc\n  transcription: single_shooting"))
        else:
            multi = load_problem(PROBLEMS / spec, over + [f"controller.solver.name={solver}"])
            single = load_problem(PROBLEMS / spec, over + [f"controller.solver.name={solver}",
                                                          "controller.transcription=single_shooting"])
        a, b = run_closed_loop(multi), run_closed_loop(single)
        assert a.success and b.success, spec
        np.testing.assert_allclose(b.X, a.X, atol=1e-5, err_msg=spec)
        if spec.startswith("lmpc"):
            assert b.X[:, 1].min() >= -0.6 - 1e-7 and np.isclose(b.X[:, 1].min(), -0.6, atol=1e-6)


def test_single_shooting_refuses_collocation_and_daes():
    from hilo_cli.errors import SpecError

    with pytest.raises(SpecError, match="explicit discretization"):
        load_problem(PROBLEMS / "bike_setpoint.yaml", ["controller.transcription=single_shooting"])
    with pytest.raises(SpecError, match="without algebraic variables"):
        load_problem(PROBLEMS / "tank_dae.yaml", ["controller.transcription=single_shooting",
                                                  "model.discretization.method=rk4"])
