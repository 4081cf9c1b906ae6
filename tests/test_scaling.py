"""Variable scaling: a badly scaled problem (a concentration of 1e-10, a heat input of 1e5) that the SQP
method cannot solve in physical units, solved with `scale:` as accurately as the same problem written by hand
in well-scaled units (the reference: a change of variables)."""

import numpy as np
import pytest

from hilo_cli.control.nmpc import NMPC
from tests.helpers import problem_from_text

MODEL = """hilo: 1
name: scaled
model:
  dt: 0.1
  states: {{c: {{min: 0{sc}}}, T: {{{sT}}}}}
  inputs: {{q: {{min: {qmin}, max: {qmax}{sq}}}}}
  equations: |
    dc/dt = -1.0e-3*c*exp(T/100) + {source}
    dT/dt = -0.5*(T - 300) + {gain}*q
  x0: {{c: {c0}, T: 300}}
controller:
  type: nmpc
  horizon: 20
  stage_cost:
    - {{var: c, ref: {cref}, weight: {wc}}}
    - {{var: q, weight: {wq}}}
  solver: {{name: {solver}}}
"""
PHYSICAL = dict(source="1.0e-10", gain="1.0e-4", c0="2.0e-10", cref="5.0e-11", wc="1.0e+24", wq="1.0e-6",
                qmin="-5.0e+5", qmax="5.0e+5")
# the same problem in c/1e-10 and q/1e5: the weights and coefficients carry the factors
BY_HAND = dict(source="1.0", gain="10.0", c0="2.0", cref="0.5", wc="1.0e+4", wq="1.0e+4", qmin="-5.0", qmax="5.0",
               sc="", sT="", sq="")
SCALES = dict(sc=", scale: 1.0e-10", sT="scale: 100", sq=", scale: 1.0e+5")


def first_solution(values: dict, solver: str):
    p = problem_from_text(MODEL.format(solver=solver, **values))
    mpc = NMPC(p.controller_model, p.objective, p.spec.controller)
    _, info = mpc.solve(p.model.x0)
    return info, mpc.predicted_inputs()[:, 0], mpc.predicted_states()[:, 0]


def test_the_reference_is_well_posed():
    info_ip, u_ip, _ = first_solution(BY_HAND, "ipopt")
    info_sqp, u_sqp, _ = first_solution(BY_HAND, "sqpmethod")
    assert info_ip.success and info_sqp.success
    np.testing.assert_allclose(u_sqp, u_ip, rtol=1e-7, atol=1e-9)


@pytest.mark.parametrize("solver", ["ipopt", "sqpmethod"])
def test_scaled_problem_equals_the_hand_scaled_one(solver):
    _, u_ref, c_ref = first_solution(BY_HAND, "ipopt")
    info, u, c = first_solution({**PHYSICAL, **SCALES}, solver)
    assert info.success
    np.testing.assert_allclose(u / 1e5, u_ref, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(c / 1e-10, c_ref, rtol=1e-7, atol=1e-9)


def test_unscaled_the_sqp_method_fails():
    info, _, _ = first_solution({**PHYSICAL, "sc": "", "sT": "", "sq": ""}, "sqpmethod")
    assert not info.success  # its first step is lost in the 1e34 spread of the problem's numbers


def test_closed_loop_in_physical_units_equals_the_hand_scaled_loop():
    from hilo_cli.loop.closed_loop import run_closed_loop

    loops = [run_closed_loop(problem_from_text(MODEL.format(solver="ipopt", **v) + "simulation: {steps: 10}\n"))
             for v in ({**PHYSICAL, **SCALES}, BY_HAND)]
    scaled, ref = loops
    np.testing.assert_allclose(scaled.X[:, 0] / 1e-10, ref.X[:, 0], rtol=1e-6)
    np.testing.assert_allclose(scaled.X[:, 1], ref.X[:, 1], rtol=1e-7)
    np.testing.assert_allclose(scaled.U[:, 0] / 1e5, ref.U[:, 0], rtol=1e-6, atol=1e-9)
    assert np.max(np.abs(scaled.U)) > 1e3  # inputs in watts, not in units of the scale
