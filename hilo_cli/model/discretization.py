"""Discretization of continuous models: explicit Runge-Kutta by Butcher tableau and orthogonal collocation.

Every step function has the signature F(x, z_guess, u, p, t0, dt) -> (x_next, z_next) over one sampling
interval of length dt (split into ``substeps``); inputs are held constant over the interval. For DAEs, explicit
Runge-Kutta solves the algebraic equations at every stage with a Newton rootfinder; collocation treats the
algebraic variables at the collocation points as unknowns of its equations.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from hilo_cli.model.dynamic_model import DynamicModel

# (A, b, c) of each explicit method
BUTCHER: dict[str, tuple] = {
    "euler": ([[0.0]], [1.0], [0.0]),
    "midpoint": ([[0.0, 0.0], [0.5, 0.0]], [0.0, 1.0], [0.0, 0.5]),
    "heun": ([[0.0, 0.0], [1.0, 0.0]], [0.5, 0.5], [0.0, 1.0]),
    "rk3": ([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0], [-1.0, 2.0, 0.0]], [1 / 6, 2 / 3, 1 / 6], [0.0, 0.5, 1.0]),
    "rk4": ([[0.0, 0.0, 0.0, 0.0], [0.5, 0.0, 0.0, 0.0], [0.0, 0.5, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]],
            [1 / 6, 1 / 3, 1 / 3, 1 / 6], [0.0, 0.5, 0.5, 1.0]),
}


def collocation_coefficients(degree: int, scheme: str):
    """Points tau_0 = 0, tau_1..tau_d in (0, 1]; C[j, r] = dL_j/dtau at tau_r; D[j] = L_j(1)."""
    tau = np.array([0.0] + ca.collocation_points(degree, scheme))
    n = degree + 1
    C = np.zeros((n, n))
    D = np.zeros(n)
    for j in range(n):
        others = np.delete(tau, j)
        poly = np.poly1d(others, r=True) / np.prod(tau[j] - others)
        D[j] = poly(1.0)
        dpoly = np.polyder(poly)
        for r in range(n):
            C[j, r] = dpoly(tau[r])
    return tau, C, D


def _z_solver(model: DynamicModel) -> ca.Function:
    """zs(z_guess, [t; x; u; p]) -> z with g(t, x, z, u, p) = 0, by Newton's method."""
    args = ca.vertcat(model.t, model.x, model.u, model.p)
    g = ca.Function("g", [model.z, args], [model.g])
    return ca.rootfinder("zsolve", "newton", g, {"abstol": 1e-12, "max_iter": 50, "error_on_fail": False})


def _symbols(model: DynamicModel, nz: int | None = None):
    return tuple(ca.SX.sym(n, s) for n, s in (("x", model.nx), ("zg", model.nz if nz is None else nz),
                                               ("u", model.nu), ("p", model.np_), ("t0", 1), ("dt", 1)))


SIGNATURE = (["x", "z", "u", "p", "t0", "dt"], ["xf", "zf"])


def rk_step(model: DynamicModel, method: str, substeps: int) -> ca.Function:
    A, b, c = (np.array(v) for v in BUTCHER[method])
    fm = model.function()
    x, zg, u, p, t0, dt = _symbols(model)
    zs = _z_solver(model) if model.nz else None
    h = dt / substeps
    xk, zk, tk = x, zg, t0
    for _ in range(substeps):
        ks = []
        for i in range(len(b)):
            xi = xk + h * sum((A[i, j] * ks[j] for j in range(i) if A[i, j] != 0), ca.SX.zeros(model.nx))
            ti = tk + c[i] * h
            zi = zs(zk, ca.vertcat(ti, xi, u, p)) if zs is not None else ca.SX(0, 1)
            ks.append(fm(ti, xi, zi, u, p)[0])
        xk = xk + h * sum((b[i] * ks[i] for i in range(len(b)) if b[i] != 0), ca.SX.zeros(model.nx))
        tk = tk + h
        zk = zs(zk, ca.vertcat(tk, xk, u, p)) if zs is not None else ca.SX(0, 1)
    return ca.Function("F", [x, zg, u, p, t0, dt], [xk, zk], *SIGNATURE)


class Collocation:
    """Collocation equations over one sampling interval with ``substeps`` sub-intervals.

    ``equations`` is G(x0, V, u, p, t0, dt) -> (residual, x_end, z_end); V holds, per sub-interval, the states
    and algebraic variables at the d collocation points. ``guess(x0, z)`` fills V with constants.
    """

    def __init__(self, model: DynamicModel, degree: int, scheme: str, substeps: int):
        self.degree, self.scheme, self.substeps = degree, scheme, substeps
        self.model = model
        tau, C, D = collocation_coefficients(degree, scheme)
        nx, nz, d = model.nx, model.nz, degree
        self.nv = substeps * d * (nx + nz)
        fm = model.function()
        x0, _, u, p, t0, dt = _symbols(model)
        V = ca.SX.sym("V", self.nv)
        h = dt / substeps
        res = []
        xs, pos, z_end = x0, 0, ca.SX(0, 1)
        for s in range(substeps):
            Xc = [xs]
            Zc = []
            for _ in range(d):
                Xc.append(V[pos:pos + nx])
                pos += nx
                Zc.append(V[pos:pos + nz])
                pos += nz
            ts = t0 + s * h
            for r in range(1, d + 1):
                xp = sum((C[j, r] * Xc[j] for j in range(d + 1)), ca.SX.zeros(nx))
                fr, gr, _ = fm(ts + tau[r] * h, Xc[r], Zc[r - 1], u, p)
                res.append(h * fr - xp)
                if nz:
                    res.append(gr)
            xs = sum((D[j] * Xc[j] for j in range(d + 1)), ca.SX.zeros(nx))
            if nz:
                z_end = Zc[-1] if scheme == "radau" else self._extrapolate(tau, Zc)
        self.equations = ca.Function("G", [x0, V, u, p, t0, dt], [ca.vertcat(*res), xs, z_end],
                                     ["x0", "V", "u", "p", "t0", "dt"], ["res", "xf", "zf"])
        xg, zg = ca.SX.sym("xg", nx), ca.SX.sym("zg", nz)
        self.guess = ca.Function("guess", [xg, zg], [ca.repmat(ca.vertcat(xg, zg), substeps * d, 1)])

    @staticmethod
    def _extrapolate(tau, Zc):
        """Lagrange extrapolation of z from the interior points to tau = 1 (Gauss-Legendre)."""
        pts = tau[1:]
        out = 0
        for j, zj in enumerate(Zc):
            others = np.delete(pts, j)
            out = out + float(np.prod((1.0 - others) / (pts[j] - others))) * zj
        return out

    def step(self) -> ca.Function:
        """The step function F(x, z_guess, u, p, t0, dt) -> (x_next, z_next), solving G = 0 by Newton."""
        G = self.equations
        x, zg, u, p, t0, dt = _symbols(self.model)
        V = ca.SX.sym("V", self.nv)
        args = ca.vertcat(x, u, p, t0, dt)
        rf = ca.rootfinder("collocation", "newton", ca.Function("r", [V, args], [G(x, V, u, p, t0, dt)[0]]),
                           {"abstol": 1e-12, "max_iter": 50, "error_on_fail": False})
        Vs = rf(self.guess(x, zg), args)
        _, xf, zf = G(x, Vs, u, p, t0, dt)
        if self.scheme == "legendre" and self.model.nz:
            # the end point is no collocation point: make z consistent with x there
            zf = _z_solver(self.model)(zf, ca.vertcat(t0 + dt, xf, u, p))
        return ca.Function("F", [x, zg, u, p, t0, dt], [xf, zf], *SIGNATURE)


def discrete_step(model: DynamicModel) -> ca.Function:
    """The update of a discrete-time model in the common signature (t0 = k*dt; dt is the model's own)."""
    fm = model.function()
    x, zg, u, p, t0, dt = _symbols(model, nz=0)
    xn = fm(t0, x, ca.SX(0, 1), u, p)[0]
    return ca.Function("F", [x, zg, u, p, t0, dt], [xn, ca.SX(0, 1)], *SIGNATURE)


def step_function(model: DynamicModel, disc=None) -> ca.Function:
    """The model's step by its discretization (a discrete model's own update)."""
    if model.time == "discrete":
        return discrete_step(model)
    disc = disc or model.discretization
    if disc.method == "collocation":
        return Collocation(model, disc.degree, disc.scheme, disc.substeps).step()
    return rk_step(model, disc.method, disc.substeps)
