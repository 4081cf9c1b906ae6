"""ocp/warm_start.py: the shifted start's tail against a Runge-Kutta step written here, the path variable held
only once the plan reaches the path's end, and what the start saves on the bike path following."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hilo_cli.control.base import build_controller
from hilo_cli.loop.closed_loop import run_closed_loop
from hilo_cli.loop.problem import load_problem
from hilo_cli.ocp.warm_start import WarmStart

from helpers import PROBLEMS

TIME_VARIANT = """\
hilo: 1
name: tv_tail
model:
  time: continuous
  dt: 0.1
  states:
    x: {scale: 10}
    y: {}
  inputs:
    u: {min: -2, max: 2, scale: 4}
  parameters: {a: 0.7}
  equations: |
    dx/dt = -a*x + u*cos(t)
    dy/dt = x - y*y
  x0: {x: 1.0, y: 0.5}
  discretization: {method: rk4}
controller:
  type: nmpc
  horizon: 8
  stage_cost:
    - {vars: [x, y], ref: [0.2, 0.1], weight: [1, 1]}
    - {var: u, weight: 0.1}
simulation:
  steps: 3
"""


def rk4(f, t, x, u, h):
    k1 = f(t, x, u)
    k2 = f(t + h / 2, x + h / 2 * k1, u)
    k3 = f(t + h / 2, x + h / 2 * k2, u)
    k4 = f(t + h, x + h * k3, u)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def test_the_tail_is_one_rk4_step_from_the_shifted_plan_at_its_time_in_physical_units(tmp_path: Path):
    spec = tmp_path / "tv.yaml"
    spec.write_text(TIME_VARIANT)
    c = build_controller(load_problem(spec))
    tr = c.tr
    c.solve(np.array([1.0, 0.5]), t=0.3)
    xc, t = np.array([0.93, 0.52]), 0.4
    p = tr.parameters(xc, c.model.p_values, t, c.u_prev)
    w0, _, _ = c._guess(xc, c.model.z0, p)
    X = (w0[tr.x_idx] * tr.w_scale[tr.x_idx])  # x_1..x_N (x_0 is the parameter)
    u = w0[tr.u_idx] * tr.w_scale[tr.u_idx]
    prev = c.prev[0][tr.x_idx] * tr.w_scale[tr.x_idx]
    np.testing.assert_allclose(X[:-1], prev[1:], rtol=0, atol=1e-15)  # the shift itself

    def f(tt, x, uu):
        return np.array([-0.7 * x[0] + uu[0] * np.cos(tt), x[0] - x[1] ** 2])

    N, dt = tr.N, 0.1
    expected = rk4(f, t + (N - 1) * dt, X[-2], u[-1], dt)  # from the shifted x_{N-1}, u_{N-1}
    np.testing.assert_allclose(X[-1], expected, rtol=1e-12, atol=1e-12)
    assert np.abs(X[-1] - prev[-1]).max() > 1e-3  # not the kept x_N


def test_collocation_and_single_shooting_keep_the_plain_shift():
    colloc = ["model.discretization.method=collocation"]
    single = ["controller.transcription=single_shooting", "model.discretization.method=rk4"]
    for overrides in (colloc, single):
        c = build_controller(load_problem(PROBLEMS / "bike_setpoint.yaml", ["simulation.steps=3", *overrides]))
        assert WarmStart(c.tr, c.plant_nx, None, False).tail is None


def test_the_path_variable_is_shifted_until_the_plan_reaches_the_end_then_held():
    c = build_controller(load_problem(PROBLEMS / "bike_path_following.yaml", ["controller.path.end=3.0"]))
    tr, labels = c.tr, c.tr.w.labels
    ws = WarmStart(tr, c.plant_nx, 3.0, False)
    theta = [i for i, (_, name, j) in enumerate(labels) if name == "x" and j == 4]
    last = theta[-1]
    w = np.zeros(len(labels))
    w[theta] = np.linspace(2.0, 2.99, len(theta))
    m = ws.w_map(w)
    assert m[theta[0]] == theta[1]  # shifted with the rest
    w[last] = 3.0
    m = ws.w_map(w)
    assert m[theta[0]] == theta[0] and m[theta[3]] == theta[3]  # held: its stage-k value stays at stage k
    px = [i for i, (_, name, j) in enumerate(labels) if name == "x" and j == 0]
    assert m[px[0]] == px[1]  # the plant's states are shifted still
    # without an end, and in a real-time iteration, it is always shifted
    assert np.array_equal(WarmStart(tr, c.plant_nx, None, False).w_map(w), tr.w.shift_map())
    assert np.array_equal(WarmStart(tr, c.plant_nx, 3.0, True).w_map(w), tr.w.shift_map())


def _path_loop(monkeypatch, held: bool, steps: int = 60):
    """The bike path following without an end (one minimum: any start reaches the same loop), uncompiled SQP;
    ``held``: the path variable held and x_N kept at every step (the start before 2026-12-22)."""
    with monkeypatch.context() as m:
        if held:
            m.setattr(WarmStart, "w_map", lambda self, w: self.held)
            m.setattr(WarmStart, "extend", lambda self, w0, p: None)
        return run_closed_loop(load_problem(PROBLEMS / "bike_path_following.yaml",
                                            ["controller.path.end=null", f"simulation.steps={steps}",
                                             "controller.solver.name=sqpmethod"]))


def test_the_shifted_start_reaches_the_held_starts_loop_in_far_fewer_iterations(monkeypatch):
    new, old = _path_loop(monkeypatch, False), _path_loop(monkeypatch, True)
    assert new.success and old.success
    np.testing.assert_allclose(new.X, old.X, rtol=0, atol=1e-6)
    np.testing.assert_allclose(new.U, old.U, rtol=0, atol=1e-5)
    it_new, it_old = (np.array([i.iterations for i in r.infos[1:]]) for r in (new, old))
    assert it_new.sum() <= 0.65 * it_old.sum()  # measured: 3.1 against 6.1 a step
