"""The extension points: the table of callable names in equations and the registry of controller kinds."""

from pathlib import Path
from types import SimpleNamespace

import casadi as ca
import numpy as np
import pytest

from hilo_cli.control import base
from hilo_cli.errors import ParseError
from hilo_cli.lang.functions import BUILTINS, Function
from hilo_cli.lang.parser import parse_expression
from hilo_cli.lang.translate import check_names, to_casadi


def test_a_problem_can_extend_the_callable_names_without_touching_the_builtins():
    table = BUILTINS.extended([Function("cube", 1, 1, lambda a: a ** 3), Function("avg", 1, None,
                                                                               lambda *a: sum(a) / len(a))])
    node = parse_expression("cube(x) + avg(x, 2, 3) + sin(0)")
    x = ca.SX.sym("x")
    check_names(node, {"x": x}, functions=table)
    f = ca.Function("f", [x], [to_casadi(node, {"x": x}, table)])
    assert float(f(2.0)) == pytest.approx(8 + 7 / 3)
    assert "cube" not in BUILTINS and "cube" in table.reserved()
    with pytest.raises(ParseError, match="unknown function 'cube'"):
        check_names(node, {"x": x})
    with pytest.raises(ParseError, match="'cube' takes 1 argument, got 2"):
        check_names(parse_expression("cube(x, x)"), {"x": x}, functions=table)
    with pytest.raises(ValueError, match="taken"):
        BUILTINS.extended([Function("sin", 1, 1, np.sin)])
    with pytest.raises(ValueError, match="taken"):
        BUILTINS.extended([Function("pi", 0, 0, lambda: 3.0)])


def test_controller_kinds_are_found_by_type_and_by_type_and_solver(monkeypatch):
    from hilo_cli.control.generated import GeneratedMPC
    from hilo_cli.control.lmpc import LinearMPC

    def spec(solver):
        return SimpleNamespace(type="lmpc", solver=SimpleNamespace(name=solver))

    assert base.kind_of(spec("daqp")) is LinearMPC and base.kind_of(spec("generated")) is GeneratedMPC
    monkeypatch.setattr(base, "_KINDS", dict(base._KINDS))

    class OSQPBackend(base.ControllerKind):
        pass

    base.register("lmpc.osqp", OSQPBackend)
    assert base.kind_of(spec("osqp")) is OSQPBackend and base.kind_of(spec("qpoases")) is LinearMPC
    base.register("pid_like", "hilo_cli.control.pid:PIDController")  # lazy: imported on first use
    from hilo_cli.control.pid import PIDController

    assert base.kind_of(SimpleNamespace(type="pid_like")) is PIDController
    with pytest.raises(ValueError, match="registered already"):
        base.register("nmpc", OSQPBackend)


def test_a_problem_built_with_more_callables_uses_them_everywhere():
    """Model equations, outputs, costs, constraints and PID set points all read the problem's table, and its
    names are reserved: what a learned component will need."""
    from hilo_cli.errors import SpecError
    from hilo_cli.load.yaml_reader import parse_text
    from hilo_cli.loop.closed_loop import run_closed_loop
    from hilo_cli.loop.problem import build_problem
    from hilo_cli.spec import parse_spec

    table = BUILTINS.extended([Function("drag", 1, 1, lambda v: 0.5 * v * ca.fabs(v))])
    text = """hilo: 1
name: learned_like
model:
  dt: 0.1
  states: {v: {}}
  inputs: {f: {min: -2, max: 2}}
  equations: 'dv/dt = f - drag(v)'
  outputs: {loss: {expr: 'drag(v)*v'}}
  x0: {v: 0}
controller:
  type: nmpc
  horizon: 10
  stage_cost: [{var: v, ref: 1, weight: 10}, {expr: '0.01*drag(f)^2'}]
  constraints: ['drag(v) <= 0.6']
  solver: {name: sqpmethod}
simulation: {steps: 30}
"""
    data, smap = parse_text(text, "t.yaml")
    p = build_problem(parse_spec(data, smap), smap, Path("t.yaml"), "0" * 64, table)
    res = run_closed_loop(p)
    assert res.success and abs(res.X[-1, 0] - 1.0) < 0.02
    assert np.allclose(res.Y[:, 0], 0.5 * res.X[:, 0] * np.abs(res.X[:, 0]) * res.X[:, 0])
    with pytest.raises(SpecError, match="unknown function 'drag'"):
        build_problem(parse_spec(data, smap), smap, Path("t.yaml"), "0" * 64)
    data, smap = parse_text(text.replace("states: {v: {}}", "states: {v: {}, drag: {}}"), "t.yaml")
    with pytest.raises(SpecError, match="'drag' is reserved"):
        build_problem(parse_spec(data, smap), smap, Path("t.yaml"), "0" * 64, table)
