"""The extension points: the table of callable names in equations and the registry of controller kinds."""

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
