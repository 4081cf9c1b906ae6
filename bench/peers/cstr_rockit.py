"""do-mpc's CSTR example, nominal (bench/peers/cstr_dompc.py has the facts), written in rockit and solved by
FATROP or IPOPT: a peer of problems/cstr_nominal.yaml that exploits the stage structure.

rockit's direct collocation takes no discrete-time states, and the rate term (u_k - u_{k-1}) couples two
stages, which FATROP cannot take; so u_{k-1} is a discrete state here (up_{k+1} = u_k, up_0 the input applied
last) and the states are discretized by multiple shooting with rockit's RK4 (M = 1) instead of do-mpc's Radau
collocation of degree 2. hilo's loop with rk4 costs 5.7e-6 (relative) from do-mpc's, its collocation loop 3.6e-6:
the same closed loop by the benchmark's 1e-3. The soft row T_R - eps_k <= 140 holds at k = 0..N-1 with one slack
per stage and the penalty 100 eps_k, as do-mpc's; the scales are do-mpc's (T_R, T_K, F 100; Q_dot 2000).
Warm start: the previous solution shifted by one interval (the last kept), as the cart-pole's rockit peer.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
from cstr_dompc import DT, RTERM, SCALE, X0, N, cstr_rhs


class RockitCstr:
    def __init__(self, solver: str):
        from rockit import MultipleShooting, Ocp
        from tools import rockit_solver

        ocp = Ocp(T=N * DT)
        # the decision variables are value / scale (rockit's own scale= makes its samples expressions, which
        # to_function cannot take as inputs)
        sc = np.array([1.0, 1.0, SCALE["T_R"], SCALE["T_K"], SCALE["F"], SCALE["Q_dot"]])
        v = [ocp.state() for _ in range(4)]
        C_a, C_b, T_R, T_K = (s * k for s, k in zip(v, sc[:4]))
        w = [ocp.control() for _ in range(2)]
        F, Q = w[0] * sc[4], w[1] * sc[5]
        eps = ocp.control()  # the soft row's slack at this stage
        vp = [ocp.state() for _ in range(2)]  # the inputs one stage before, scaled
        Fp, Qp = vp[0] * sc[4], vp[1] * sc[5]
        x = ca.vertcat(C_a, C_b, T_R, T_K)
        for s, k, rhs in zip(v, sc[:4], cstr_rhs([C_a, C_b, T_R, T_K], [F, Q], 1.0, 1.0, ca.exp)):
            ocp.set_der(s, rhs / k)
        ocp.set_next(vp[0], w[0])
        ocp.set_next(vp[1], w[1])
        rate = RTERM["F"] * ((F - Fp) / SCALE["F"]) ** 2 + RTERM["Q_dot"] * ((Q - Qp) / SCALE["Q_dot"]) ** 2
        ocp.add_objective(ocp.sum((C_b - 0.6) ** 2 + rate + 1e2 * eps) + ocp.at_tf((C_b - 0.6) ** 2))
        X0p, Up = ocp.parameter(4), ocp.parameter(2)
        ocp.set_value(X0p, X0)
        ocp.set_value(Up, np.zeros(2))
        ocp.subject_to(ocp.at_t0(x) == X0p)
        ocp.subject_to(ocp.at_t0(ca.vertcat(*vp)) == Up / sc[4:])
        # rows with a control hold at k = 0..N-1 (at N rockit would take u_{N-1}: a row across two stages)
        ocp.subject_to(5.0 <= (F <= 100.0), include_last=False)
        ocp.subject_to(-8500.0 <= (Q <= 0.0), include_last=False)
        ocp.subject_to(eps >= 0, include_last=False)
        ocp.subject_to(T_R - eps <= 140.0, include_last=False)
        for s, lo, hi in ((C_a, 0.1, 2.0), (C_b, 0.1, 2.0), (T_K, 50.0, 140.0)):
            ocp.subject_to(lo <= (s <= hi), include_first=False)
        ocp.subject_to(T_R >= 50.0, include_first=False)
        rockit_solver(ocp, solver)
        ocp.method(MultipleShooting(N=N, M=1, intg="rk"))
        xs = ocp.sample(ca.vertcat(*v, *vp), grid="control")[1]
        us = ocp.sample(ca.vertcat(*w, eps), grid="control-")[1]
        self.fn = ocp.to_function("mpc", [X0p, Up, xs, us], [us, xs])
        self.sc = sc
        self.xs = np.tile(np.append(X0 / sc[:4], np.zeros(2)), (N + 1, 1)).T
        self.us = np.zeros((3, N))
        self.u_prev = np.zeros(2)  # do-mpc's mpc.u0, never set in its example
        self.ok = True  # a rockit to_function hides its solver's status

    def step(self, x):
        us, xs = self.fn(np.asarray(x, dtype=float), self.u_prev, self.xs, self.us)
        us, xs = np.array(us), np.array(xs)
        self.xs = np.hstack([xs[:, 1:], xs[:, -1:]])
        self.us = np.hstack([us[:, 1:], us[:, -1:]])
        self.u_prev = us[:2, 0] * self.sc[4:]
        return self.u_prev.copy()
