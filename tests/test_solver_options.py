"""Solver options come from an allow-list per solver: each listed option is one the solver really takes (set up
and solved with it here, through hilo's own routing), every option that names a file, loads a library or
compiles code is refused by name for every solver, and anything else unknown is refused at its key."""

import math

import numpy as np
import pytest

from hilo_cli.errors import SpecError
from hilo_cli.loop.problem import check_problem, load_problem
from hilo_cli.spec.solver_options import NLP_SOLVERS, QP_SOLVERS, REFUSED

from helpers import PROBLEMS

NLP_SPEC = PROBLEMS / "double_integrator_discrete.yaml"
QP_SPEC = PROBLEMS / "lmpc_double_integrator.yaml"


def sample(kind):
    if kind[0] == "float":
        return 0.1 if kind[2] == math.inf else (kind[1] + kind[2]) / 2
    if kind[0] == "int":
        return min(max(kind[1], 1), kind[2])
    if kind[0] == "bool":
        return False  # (True prints, for the print switches)
    return kind[1][0]


def allowed(table, solver):
    plain, prefixed = table[solver]
    out = [(k, v) for k, v in plain.items()]
    prefix = solver + "." if table is QP_SOLVERS or solver != "sqpmethod" else ""
    return out + [(prefix + k, v) for k, v in prefixed.items()]


def options_text(key, value):
    return f"{{{key}: {str(value).lower() if isinstance(value, bool) else value}}}"


@pytest.mark.parametrize("solver", ["ipopt", "sqpmethod", "fatrop"])
def test_every_allowed_nlp_option_is_taken_by_the_solver(solver):
    from hilo_cli.control.nmpc import NMPC

    extra = ["model.discretization.method=rk4"] if solver != "ipopt" else []
    for key, kind in allowed(NLP_SOLVERS, solver):
        p = load_problem(NLP_SPEC, [f"controller.solver.name={solver}", "simulation.steps=1", *extra,
                                    f"controller.solver.options={options_text(key, sample(kind))}"])
        mpc = NMPC.from_problem(p)  # raises a SpecError for an option CasADi or the solver refuses
        u, info = mpc.solve(p.model.x0)
        assert np.all(np.isfinite(u)), (key, info.status)


@pytest.mark.parametrize("solver", ["qpoases", "qrqp", "osqp", "daqp", "hpipm"])
def test_every_allowed_qp_option_is_taken_by_the_solver(solver):
    from hilo_cli.control.lmpc import LinearMPC

    for key, kind in allowed(QP_SOLVERS, solver):
        p = load_problem(QP_SPEC, [f"controller.solver.name={solver}",
                                   f"controller.solver.options={options_text(key, sample(kind))}"])
        u, _ = LinearMPC.from_problem(p).solve(p.model.x0)
        assert np.all(np.isfinite(u)), key


@pytest.mark.parametrize("solver", ["ipopt", "sqpmethod", "fatrop", "qpoases", "qrqp", "osqp", "daqp", "hpipm"])
def test_options_naming_files_libraries_or_compilers_are_refused_by_name(solver):
    spec = QP_SPEC if solver in QP_SOLVERS else NLP_SPEC
    for name in REFUSED:
        for key in (name, f"{solver}.{name}"):
            with pytest.raises(SpecError) as e:
                load_problem(spec, [f"controller.solver.name={solver}", f"controller.solver.options={{{key}: x}}"])
            text = e.value.format()
            assert "may not do" in text and f"controller.solver.options.{key}" in text, text


def test_an_unknown_option_is_refused_at_its_key(tmp_path):
    spec = tmp_path / "s.yaml"
    spec.write_text(NLP_SPEC.read_text().replace("controller:\n", "controller:\n  solver:\n    name: ipopt\n"
                                                                  "    options: {max_itr: 20}\n", 1))
    with pytest.raises(SpecError) as e:
        load_problem(spec)
    line = next(i for i, t in enumerate(spec.read_text().splitlines(), 1) if "max_itr" in t)
    assert e.value.format().startswith(f"{spec}:{line}:")
    assert "'max_itr' is not an option hilo lets a spec set for ipopt: did you mean 'max_iter'?" in e.value.format()
    with pytest.raises(SpecError, match="expects one of 'mumps', got 'ma57'"):
        load_problem(NLP_SPEC, ["controller.solver.name=ipopt", "controller.solver.options={linear_solver: ma57}"])
    with pytest.raises(SpecError, match="expects a number > 0, got -1"):
        check_problem(load_problem(NLP_SPEC, ["controller.solver.name=ipopt", "controller.solver.options={tol: -1}"]))
