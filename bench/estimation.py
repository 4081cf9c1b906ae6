"""Estimation side by side: the time of one estimator step of hilo against HILO-MPC and filterpy on the same
problems and the same measurements, in one run on one machine.

    bench/.venv/bin/pip install -e . -r bench/requirements.txt
    bench/.venv/bin/python bench/estimation.py [--only ekf,ukf,pf,mhe] [--quick] [--out bench/results/estimation.txt]

The figure is the wall time of one estimator step, measured around the call(s) that take a measurement to an
estimate, Python included: hilo's est.update(y, u, t), reading est.x and est.P, est.predict(u, t) (the
estimator built from the spec: load_problem + build_estimator, no CLI); filterpy's update() and predict()
(numpy fx, hx and Jacobians written here, as a filterpy user writes them); HILO-MPC's est.estimate(y=, u=)
(its own predict, then update) and reading the estimate and P from its solution; for MHE HILO-MPC's
add_measurements(y) then estimate(). Median and max over all steps of 5 repeats (each a fresh estimator:
its setup is its own column; the repeats go round the tools of a section). This 2-core machine runs other
work at the same time: the medians are robust to that, the maxima are not (they include garbage collection
and any preemption).

The truth is hilo's plant (CVODES, tolerances 1e-10) from the spec's x0; the measurements are drawn once
(numpy default_rng(the spec's seed), the spec's standard deviation) and every tool gets the same sequence.
1. CSTR (Schaffner-Zeitz, HILO-MPC's estimator example), problems/cstr_ekf.yaml and cstr_ukf.yaml: dt 0.1,
   u = -0.002, truth from (0.5, 0), guess (0, 0), P0 diag(0.25, 0.25), Q diag(1e-6, 1e-7), R 1e-4, y = x2
   with noise std 0.01, 200 steps; the UKF's points alpha 1, beta 0, kappa 1. hilo and filterpy run hilo's
   loop order (update with y_k, then predict; estimates of x_0 .. x_199), HILO-MPC its estimate() order
   (predict, then update with y_k+1; estimates of x_1 .. x_200), and a hilo row runs that order too: the
   one HILO-MPC's EKF is compared with. filterpy 2: ExtendedKalmanFilter (predict_x an RK4 step, F the exact
   Jacobian of the RK4 step by the chain rule through its stages) and UnscentedKalmanFilter with
   MerweScaledSigmaPoints, fx one RK4 step of 0.1 of the ODE in numpy (the spec's discretization). HILO-MPC:
   its library model cstr_schaffner_and_zeitz as in its examples (continuous: CVODES steps the state, its
   EKF integrates the covariance's Riccati ODE, so its Q is a rate: given Q/dt; its UKF adds Q per step), and
   the same model discretized by its own Model.discretize('rk4') (its EKF is then the discrete one).
2. PF on the CSTR, problems/cstr_pf.yaml: guess (0.4, 0.1), P0 0.005, Q diag(1e-4, 1e-7), 50 particles
   and 1,000, systematic resampling below half the particles' effective size, hilo's loop order. A numpy
   particle filter ("filterpy-style": filterpy has none; numpy RK4 over all particles at once), once with
   filterpy's monte_carlo.systematic_resample and once with hilo's draws (the same seeded generator and
   resampling rule: it must equal hilo's to rounding). HILO-MPC's PF with its example's settings (prior
   editing, K 0.02, multinomial resampling every step; CVODES), 50 particles, numpy's seed = the repeat.
3. MHE, problems/mhe_reaction.yaml (Rawlings and Mayne's A <-> B + C, 2B <-> C, pressure measured,
   noise-free plant, 120 steps of 0.25, horizon 20, concentrations >= 0, guess (1, 0, 4), arrival fixed);
   hilo with each of its solvers (gauss_newton, the default; ipopt; sqpmethod); HILO-MPC's MHE with its
   example's settings (quad arrival cost 1/0.5^2 at the guess, measurement weight 1/0.25^2, state-noise
   weights 1/0.001^2, x_lb 0, horizon 20, print_level 0: Radau collocation of degree 3, IPOPT). HILO-MPC
   returns nothing until it holds 20 measurements, then after y_k the one-step-ahead estimate of x_k+1; hilo
   is scored on the same quantity (est.x after predict; its window grows from the first measurement).

Accuracy: "end err" is the largest error over the states at the last step; "settled" the first step from
which on that error stays below the threshold given in the section's heading; "vs hilo" the largest
difference over all steps and states between the tool's estimate and the hilo row it is compared with, at
the same time index (the check that they solve the same problem: at rounding level where the
discretization and the algorithm are the same). ratio: the tool's median / that hilo row's median.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import io
import statistics
import sys
import time
import warnings
from contextlib import redirect_stdout
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
PROBLEMS = ROOT / "problems"
GOALS = {"ekf": 0.03, "ukf": 0.05, "pf": 1.0, "mhe": 1.0}  # ms, hilo's median (PF: 1,000 particles)


# ---------------------------------------------------------------------------------------------------------------
# data: the truth and the measurements, once per problem


@dataclass
class Data:
    X: np.ndarray  # truth at t_0 .. t_K (K + 1 x nx)
    Y: np.ndarray  # measurements at t_0 .. t_K (K + 1 x ny)
    U: np.ndarray  # input held over [t_k, t_k+1] (K x nu)
    dt: float
    prm: dict  # the model's parameter values by name
    noise: float | None  # the measurements' noise std


def covariance(raw, n: int) -> np.ndarray:
    """A spec's P0, Q or R: a number (times I), a diagonal or a matrix."""
    a = np.asarray(raw, dtype=float)
    return np.eye(n) * a if a.ndim == 0 else np.diag(a) if a.ndim == 1 else a


def plant_data(path: Path, steps: int) -> Data:
    from hilo_cli.loop.problem import load_problem
    from hilo_cli.model.plant import Plant

    p = load_problem(path)
    m, sim = p.model, p.spec.simulation
    plant = Plant(m, sim.integrator, p_values=p.plant_p)
    u = np.array([float(sim.inputs[n]) for n in m.inputs]) if m.nu else np.zeros(0)
    x, X, Y = m.x0.copy(), [], []
    for k in range(steps + 1):
        X.append(x)
        Y.append(plant.output(x, u, k * m.dt))
        x = plant.step(x, u, k * m.dt)
    X, Y = np.array(X), np.array(Y)
    std = None
    if sim.noise is not None and sim.noise.measurement:
        rng = np.random.default_rng(sim.noise.seed)
        stds = np.array([sim.noise.measurement.get(n, 0.0) for n in m.outputs])
        Y = Y + stds * rng.standard_normal(Y.shape)
        std = float(stds.max())
    return Data(X, Y, np.tile(u, (steps, 1)), m.dt, dict(zip(m.parameters, m.p_values)), std)


# ---------------------------------------------------------------------------------------------------------------
# the CSTR in numpy, as a filterpy user writes it


class CstrNumpy:
    def __init__(self, prm: dict, dt: float):
        self.a1, self.a2, self.b1, self.b2 = prm["a1"], prm["a2"], prm["b1"], prm["b2"]
        self.g, self.E, self.dt = prm["g"], prm["E"], dt

    def ode(self, x, u):
        r = np.exp(-self.E / (1 + x[1])) * (1 - x[0])
        return np.array([-self.a1 * x[0] + self.b1 * r, -self.a2 * x[1] + self.b2 * r + self.g * u])

    def jac(self, x):
        e = np.exp(-self.E / (1 + x[1]))
        de = e * self.E / (1 + x[1]) ** 2
        return np.array([[-self.a1 - self.b1 * e, self.b1 * (1 - x[0]) * de],
                         [-self.b2 * e, -self.a2 + self.b2 * (1 - x[0]) * de]])

    def rk4(self, x, u, dt=None):
        h = self.dt if dt is None else dt
        k1 = self.ode(x, u)
        k2 = self.ode(x + h / 2 * k1, u)
        k3 = self.ode(x + h / 2 * k2, u)
        k4 = self.ode(x + h * k3, u)
        return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    def rk4_jac(self, x, u):
        """d rk4(x, u) / dx, through the stages."""
        h, eye = self.dt, np.eye(2)
        k1 = self.ode(x, u)
        x2 = x + h / 2 * k1
        k2 = self.ode(x2, u)
        x3 = x + h / 2 * k2
        k3 = self.ode(x3, u)
        x4 = x + h * k3
        d1 = self.jac(x)
        d2 = self.jac(x2) @ (eye + h / 2 * d1)
        d3 = self.jac(x3) @ (eye + h / 2 * d2)
        d4 = self.jac(x4) @ (eye + h * d3)
        return eye + h / 6 * (d1 + 2 * d2 + 2 * d3 + d4)

    def rk4_many(self, X, u):
        """rk4 of each row of X (n x 2), vectorized."""
        def ode(Z):
            r = np.exp(-self.E / (1 + Z[:, 1])) * (1 - Z[:, 0])
            return np.column_stack([-self.a1 * Z[:, 0] + self.b1 * r, -self.a2 * Z[:, 1] + self.b2 * r + self.g * u])
        h = self.dt
        k1 = ode(X)
        k2 = ode(X + h / 2 * k1)
        k3 = ode(X + h / 2 * k2)
        k4 = ode(X + h * k3)
        return X + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


# ---------------------------------------------------------------------------------------------------------------
# the tools. make(r) (r: the repeat) returns an object whose step(y, u, t0, t1) does one estimator step and
# returns the estimate; `first` says whether a step starts with the update (it then gets y_k, k = 0..K-1) or
# with the prediction (it gets y_k+1), `lead` which state the estimate is of (x_k+lead).


def hilo_estimator(path: Path, overrides=()):
    from hilo_cli.loop.estimators import build_estimator
    from hilo_cli.loop.problem import load_problem

    return build_estimator(load_problem(path, list(overrides)))


class HiloFilter:
    """update with y_k at t_k, read x and P, predict to t_k+1 (hilo's loop); or, with first 'predict', HILO-MPC's
    order: predict over [t_k, t_k+1], then update with y_k+1."""

    def __init__(self, path, overrides=(), first: str = "update"):
        self.est = hilo_estimator(path, overrides)
        self.first, self.lead = first, (0 if first == "update" else 1)

    def step(self, y, u, t0, t1):
        e = self.est
        if self.first == "update":
            e.update(y, u, t0)
            x, P = e.x, e.P
            e.predict(u, t0)
            return x, P
        e.predict(u, t0)
        e.update(y, u, t1)
        return e.x, e.P


class HiloMhe:
    """update with y_k at t_k, then predict to t_k+1: x is then the estimate of x_k+1, as HILO-MPC's."""

    first, lead = "update", 1

    def __init__(self, path, overrides=()):
        self.est = hilo_estimator(path, overrides)
        self.filtered: list[np.ndarray] = []

    def step(self, y, u, t0, t1):
        e = self.est
        e.update(y, u, t0)
        xf = e.x
        e.predict(u, t0)
        self.filtered.append(xf)
        return e.x, e.P


class FilterpyEkf:
    first, lead = "update", 0

    def __init__(self, cstr: CstrNumpy, x0, P0, Q, R):
        from filterpy.kalman import ExtendedKalmanFilter

        class CstrEKF(ExtendedKalmanFilter):
            def predict_x(self, u=0):
                self.x = cstr.rk4(self.x, u)

        self.cstr = cstr
        self.f = f = CstrEKF(dim_x=2, dim_z=1)
        f.x, f.P, f.Q, f.R = x0.copy(), P0.copy(), Q.copy(), R.copy()
        self.H = np.array([[0.0, 1.0]])

    def HJ(self, x):
        return self.H

    @staticmethod
    def hx(x):
        return x[1:2]

    def step(self, y, u, t0, t1):
        f = self.f
        f.update(y, self.HJ, self.hx)
        x, P = f.x, f.P
        f.F = self.cstr.rk4_jac(f.x, u[0])
        f.predict(u=u[0])
        return x, P


class FilterpyUkf:
    first, lead = "update", 0

    def __init__(self, cstr: CstrNumpy, x0, P0, Q, R, alpha, beta, kappa):
        from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

        def fx(x, dt, u=0.0):
            return cstr.rk4(x, u, dt)

        def hx(x):
            return x[1:2]

        points = MerweScaledSigmaPoints(2, alpha=alpha, beta=beta, kappa=kappa)
        self.f = f = UnscentedKalmanFilter(dim_x=2, dim_z=1, dt=cstr.dt, hx=hx, fx=fx, points=points)
        f.x, f.P, f.Q, f.R = x0.copy(), P0.copy(), Q.copy(), R.copy()
        f.sigmas_f = points.sigma_points(x0, P0)  # filterpy draws them at its first predict: here it updates first

    def step(self, y, u, t0, t1):
        f = self.f
        f.update(y)
        x, P = f.x, f.P
        f.predict(u=u[0])
        return x, P


class NumpyPf:
    """SIR written in numpy as hilo's ParticleFilter does it, step for step: weights from the Gaussian
    likelihood in logarithms, particles the model blew up (non-finite) dead and parked at the others' mean, the
    weighted mean and covariance before resampling, systematic resampling when the effective sample size falls
    below n/2, then the RK4 step of every particle at once plus noise drawn from Q. resampler 'filterpy':
    filterpy.monte_carlo.systematic_resample (numpy's global generator); 'hilo': the same generator and rule as
    hilo's, so every draw is hilo's."""

    first, lead = "update", 0

    def __init__(self, cstr: CstrNumpy, x0, P0, Q, R, n: int, seed: int, resampler: str):
        from filterpy.monte_carlo import systematic_resample

        self.cstr, self.n, self.Q, self.R_inv = cstr, n, Q, np.linalg.inv(R)
        self.rng = np.random.default_rng(seed)
        np.random.seed(seed)
        self.X = self.rng.multivariate_normal(x0, P0, size=n)
        self.w = np.full(n, 1.0 / n)
        self.resampler = resampler
        self._systematic_resample = systematic_resample

    def _resample(self):
        if self.resampler == "filterpy":
            return self._systematic_resample(self.w)
        cdf = np.cumsum(self.w)
        cdf[-1] = 1.0
        pos = (self.rng.random() + np.arange(self.n)) / self.n
        return np.searchsorted(cdf, pos, side="right").clip(0, self.n - 1)

    def step(self, y, u, t0, t1):
        X = self.X
        r = y - X[:, 1:2]
        with np.errstate(all="ignore"):
            logw = np.log(self.w) - 0.5 * np.einsum("ij,jk,ik->i", r, self.R_inv, r)
        alive = np.isfinite(logw) & np.all(np.isfinite(X), axis=1)
        w = np.zeros(self.n)
        w[alive] = np.exp(logw[alive] - logw[alive].max())
        w /= w.sum()
        if not alive.all():
            X = np.where(alive[:, None], X, w[alive] @ X[alive])
        x = w @ X
        d = X - x
        P = (d.T * w) @ d
        self.w = w
        if 1.0 / np.sum(w ** 2) < 0.5 * self.n:
            X = X[self._resample()]
            self.w = np.full(self.n, 1.0 / self.n)
        with np.errstate(all="ignore"):
            self.X = self.cstr.rk4_many(X, u[0]) + self.rng.multivariate_normal(np.zeros(2), self.Q, size=self.n)
        return x, P


def hilo_mpc_cstr(disc: str | None, prm: dict, dt: float):
    from hilo_mpc.library import cstr_schaffner_and_zeitz

    model = cstr_schaffner_and_zeitz()
    if disc:
        model = model.discretize(disc)
    model.setup(dt=dt)
    const = {"a_1": prm["a1"], "a_2": prm["a2"], "b_1": prm["b1"], "b_2": prm["b2"], "g": prm["g"], "E": prm["E"]}
    return model, const


class HiloMpcKf:
    first, lead = "predict", 1  # estimate(y=y_k+1, u=u_k) predicts, then updates

    def __init__(self, kind: str, disc: str | None, data: Data, x0, P0, Q, R, alpha=None, beta=None, kappa=None):
        from hilo_mpc import EKF, UKF

        model, const = hilo_mpc_cstr(disc, data.prm, data.dt)
        est = EKF(model) if kind == "ekf" else UKF(model, alpha=alpha, beta=beta, kappa=kappa)
        est.setup()
        est.R = float(R[0, 0])
        # the continuous EKF integrates Pdot = F P + P F' + Q: Q is a rate there
        est.Q = list(np.diag(Q) / (data.dt if kind == "ekf" and not disc else 1.0))
        est.set_initial_guess(list(x0), P0=list(np.diag(P0)))
        est.set_initial_parameter_values(const)
        self.est = est

    def step(self, y, u, t0, t1):
        self.est.estimate(y=float(y[0]), u=float(u[0]))
        sol = self.est.solution
        return np.asarray(sol.get_by_id("x:f")).ravel(), np.asarray(sol.get_by_id("P:f")).reshape(2, 2)


class HiloMpcPf:
    first, lead = "predict", 1

    def __init__(self, data: Data, x0, P0, Q, R, n: int, seed: int):
        from hilo_mpc import PF

        model, const = hilo_mpc_cstr(None, data.prm, data.dt)
        np.random.seed(seed)  # its draws come from numpy's global generator
        pf = PF(model, prior_editing=True, K=0.02)
        pf.setup(n_samples=n)
        pf.Q, pf.R = list(np.diag(Q)), float(R[0, 0])
        pf.set_initial_guess(list(x0), P0=list(np.diag(P0)))
        pf.set_initial_parameter_values(const)
        self.pf = pf

    def step(self, y, u, t0, t1):
        self.pf.estimate(y=float(y[0]), u=float(u[0]))
        sol = self.pf.solution
        return np.asarray(sol.get_by_id("x:f")).ravel(), np.asarray(sol.get_by_id("P:f")).reshape(2, 2)


class HiloMpcMhe:
    """HILO-MPC's example mhe_chem_react.py, on the spec's parameters, guess and weights."""

    first, lead = "update", 1  # add_measurements(y_k), estimate() -> x_k+1

    def __init__(self, prm: dict, dt: float, guess, horizon: int):
        from hilo_mpc import MHE, Model

        model = Model(plot_backend=None)
        x = model.set_dynamical_states(["Ca", "Cb", "Cc"])
        model.set_measurements(["P"])
        ca_, cb, cc = x[0], x[1], x[2]
        k1, km1, k2, km2, RT = prm["k1"], prm["km1"], prm["k2"], prm["km2"], prm["RT"]
        model.set_measurement_equations(RT * (ca_ + cb + cc))
        r1, r2 = k1 * ca_ - km1 * cb * cc, k2 * cb ** 2 - km2 * cc
        model.set_dynamical_equations([-r1, r1 - 2 * r2, r1 + r2])
        model.setup(dt=dt)
        mhe = MHE(model)
        mhe.quad_arrival_cost.add_states(weights=[1 / 0.5 ** 2] * 3, guess=list(guess))
        mhe.quad_stage_cost.add_measurements(weights=[1 / 0.25 ** 2])
        mhe.quad_stage_cost.add_state_noise(weights=[1 / 0.001 ** 2] * 3)
        mhe.set_box_constraints(x_lb=[0, 0, 0])
        mhe.horizon = horizon
        with redirect_stdout(io.StringIO()):
            mhe.setup(options={"print_level": 0})
        self.mhe = mhe

    def step(self, y, u, t0, t1):
        self.mhe.add_measurements(y_meas=list(y))
        x, _ = self.mhe.estimate()
        return (None if x is None else np.asarray(x).ravel()), None


# ---------------------------------------------------------------------------------------------------------------
# running and scoring


@dataclass
class Row:
    name: str
    make: object  # make(repeat) -> tool
    ref: str | None = None  # the hilo row it is compared with (None: itself a reference)
    result: dict = field(default_factory=dict)


def run_once(make, data: Data, r: int) -> dict:
    """One repeat: a fresh tool (its setup timed), then every step timed; a failing step ends the repeat."""
    K, dt = len(data.U), data.dt
    t0 = time.perf_counter()
    tool = make(r)
    setup = time.perf_counter() - t0
    times, est, fail = [], {}, None
    off = 0 if tool.first == "update" else 1
    for k in range(K):
        y, u = data.Y[k + off], data.U[k]
        t = time.perf_counter()
        try:
            x, _P = tool.step(y, u, k * dt, (k + 1) * dt)
        except Exception as e:  # a tool's failure is a result
            fail = (k + tool.lead, str(e).strip().splitlines()[0][:90] if str(e).strip() else type(e).__name__)
            break
        times.append(time.perf_counter() - t)
        if x is not None:
            est[k + tool.lead] = np.array(x, dtype=float).ravel()
    return {"setup": setup, "times": times, "est": est, "fail": fail, "filtered": getattr(tool, "filtered", None)}


def summary(runs: list[dict]) -> dict:
    """Times over every repeat's steps; the first repeat that ran through is scored (else the first)."""
    times = [t for x in runs for t in x["times"]]
    scored = next((x for x in runs if x["fail"] is None), runs[0])
    out = {"setup": statistics.median(x["setup"] for x in runs),
           "median": statistics.median(times) if times else float("nan"),
           "max": max(times) if times else float("nan"), "n": len(times), "repeats": len(runs),
           "failures": [x["fail"] for x in runs if x["fail"] is not None]}
    out.update({k: scored[k] for k in ("est", "fail", "filtered")})
    return out


def score(res: dict, truth: np.ndarray, thr: float) -> None:
    """truth[i]: the state x_i."""
    idx = sorted(res["est"])
    err = np.array([np.max(np.abs(res["est"][i] - truth[i])) for i in idx])
    res["end"] = float(err[-1]) if len(err) else float("nan")
    if res["fail"] is not None:
        res["settled"] = f"fail@{res['fail'][0]}"
        return
    bad = np.where(~(err < thr))[0]
    if len(bad) == 0:
        res["settled"] = str(idx[0]) if idx else "never"
    else:
        res["settled"] = str(idx[bad[-1] + 1]) if bad[-1] + 1 < len(idx) else "never"


def agreement(a: dict, b: dict) -> float:
    d = [np.max(np.abs(x - b["est"][i])) for i, x in a["est"].items() if i in b["est"]]
    return float(np.max(d)) if d else float("nan")  # np.max: a NaN anywhere shows


def table(title: str, rows: list[Row], note_thr: str) -> list[str]:
    by = {r.name: r for r in rows}
    out = [f"\n== {title} ==", f"   settled: the first step from which on the error stays below {note_thr}",
           (f"{'tool':62s} {'setup s':>7s} {'med ms':>8s} {'max ms':>8s} {'ratio':>7s} {'end err':>9s} "
           f"{'settled':>8s} {'vs hilo':>9s}")]
    notes = []
    for r in rows:
        res = r.result
        if "median" not in res:
            out.append(f"{r.name:62s} failed: {res['error']}")
            continue
        ref = by.get(r.ref) if r.ref else None
        ok_ref = ref is not None and "median" in ref.result
        ratio = f"{res['median'] / ref.result['median']:6.1f}x" if ok_ref else "      -"
        vs = f"{agreement(res, ref.result):9.1e}" if ok_ref else "        -"
        out.append(f"{r.name:62s} {res['setup']:7.2f} {res['median'] * 1e3:8.4f} {res['max'] * 1e3:8.3f} "
                   f"{ratio:>7s} {res['end']:9.2e} {res['settled']:>8s} {vs}")
        if res["failures"]:
            steps = ", ".join(str(f[0]) for f in res["failures"])
            notes.append(f"   {r.name}: failed in {len(res['failures'])} of {res['repeats']} repeats (at steps "
                         f"{steps}; times: the {res['n']} steps before): {res['failures'][0][1]}")
    return out + notes


def evaluate(rows: list[Row], data: Data, repeats: int, thr: float) -> None:
    """The repeats go round the tools (repeat 1 of each, then repeat 2, ...), so that a burst of the machine's
    other work falls on all of them alike."""
    runs: dict[str, list] = {r.name: [] for r in rows}
    errors: dict[str, str] = {}
    for rep in range(repeats):
        for r in rows:
            if r.name in errors:
                continue
            try:
                runs[r.name].append(run_once(r.make, data, rep))
            except Exception as e:  # a peer that cannot set the problem up is reported, not fatal
                errors[r.name] = str(e).strip().splitlines()[0][:100] if str(e).strip() else type(e).__name__
    for r in rows:
        if r.name in errors:
            r.result = {"error": errors[r.name]}
        else:
            r.result = summary(runs[r.name])
            score(r.result, data.X, thr)
        print(f"  {r.name}: " + (f"{r.result['median'] * 1e3:.4f} ms" if "median" in r.result
                                  else r.result["error"]), file=sys.stderr, flush=True)


# ---------------------------------------------------------------------------------------------------------------
# the problems


def kalman_section(kind: str, data: Data, repeats: int) -> tuple[list[str], dict]:
    from hilo_cli.loop.problem import load_problem

    path = PROBLEMS / f"cstr_{kind}.yaml"
    same_plant(path, data)
    e = hilo_estimator(path)
    x0, P0, Q, R = e.x.copy(), e.P.copy(), e.Q.copy(), e.R.copy()
    cstr = CstrNumpy(data.prm, data.dt)
    ab = {}
    if kind == "ukf":
        s = load_problem(path).spec.estimator
        ab = {"alpha": s.alpha, "beta": s.beta, "kappa": s.kappa}
    H, HP, K = "hilo", "hilo, HILO-MPC's order (predict, then update)", kind.upper()
    # HILO-MPC's EKF against hilo's in its order (the same filter); its UKF is another algorithm (below), and
    # hilo's UKF in that order does not survive the first prediction: against hilo's own
    ref = HP if kind == "ekf" else H
    if kind == "ekf":
        fp = Row("filterpy 2 ExtendedKalmanFilter (numpy RK4 and its Jacobian)",
                 lambda r: FilterpyEkf(cstr, x0, P0, Q, R), H)
    else:
        fp = Row("filterpy 2 UnscentedKalmanFilter (Merwe points, numpy RK4)",
                 lambda r: FilterpyUkf(cstr, x0, P0, Q, R, **ab), H)
    rows = [Row(H, lambda r: HiloFilter(path)), fp,
            Row(HP, lambda r: HiloFilter(path, first="predict"), H),
            Row(f"HILO-MPC {K} (its example: continuous, CVODES)",
                lambda r: HiloMpcKf(kind, None, data, x0, P0, Q, R, **ab), ref),
            Row(f"HILO-MPC {K}, its Model.discretize('rk4')",
                lambda r: HiloMpcKf(kind, "rk4", data, x0, P0, Q, R, **ab), ref)]
    evaluate(rows, data, repeats, 0.02)
    notes = []
    if kind == "ukf":
        notes = [("   In HILO-MPC's order the first prediction starts from P0 = 0.25 I: a sigma point lies at "
                 "x2 = 0.87, where one RK4 step of 0.1 overflows (1e42): NaN from then on for hilo and HILO-MPC's "
                 "RK4 model alike; "
                 "CVODES steps through it. HILO-MPC's UKF also spreads its points along the columns of the upper "
                 "Cholesky factor (not its rows: U U' is not P once P has correlations) and updates with the "
                 "propagated points (hilo and filterpy 2 draw them again from the predicted mean and covariance).")]
    else:
        notes = [("   HILO-MPC's continuous EKF integrates the covariance's Riccati ODE with Q/dt as its rate and the "
                 "state with CVODES: another filter, whence 'vs hilo'; discretized by its own RK4 it is hilo's.")]
    title = (f"CSTR {K}, problems/cstr_{kind}.yaml: {len(data.U)} steps of {data.dt}, y = x2 + N(0, "
             f"{data.noise}^2), guess (0, 0); step = update + predict")
    return table(title, rows, "0.02") + notes, {r.name: r.result for r in rows}


def same_plant(path: Path, data: Data) -> None:
    """The CSTR specs share one plant, noise and input: one data set serves them all."""
    from hilo_cli.loop.problem import load_problem

    p = load_problem(path)
    sim = p.spec.simulation
    assert np.allclose(p.model.x0, data.X[0]) and p.model.dt == data.dt and sim.noise.seed == 0, path
    assert dict(zip(p.model.parameters, p.model.p_values)) == data.prm and sim.steps >= len(data.U), path
    assert float(sim.inputs["u"]) == data.U[0, 0] and max(sim.noise.measurement.values()) == data.noise, path


def pf_section(data: Data, repeats: int, particles: list[int]) -> tuple[list[str], dict]:
    from hilo_cli.loop.problem import load_problem

    path = PROBLEMS / "cstr_pf.yaml"
    same_plant(path, data)
    cstr = CstrNumpy(data.prm, data.dt)
    rows = []
    for n in particles:
        ov = [f"estimator.particles={n}"]
        e = hilo_estimator(path, ov)
        spec = load_problem(path, ov).spec.estimator
        x0 = np.array([spec.x0[k] for k in e.sys.names])  # the guess (e.x is the particles' mean)
        P0, Q, R, seed = covariance(spec.P0, 2), e.Q.copy(), e.R.copy(), spec.seed
        H = f"hilo, {n} particles"
        rows += [Row(H, lambda r, ov=ov: HiloFilter(path, ov)),
                 Row(f"numpy SIR, {n} particles, filterpy's systematic_resample",
                     lambda r, n=n, x0=x0, P0=P0, Q=Q, R=R, s=seed: NumpyPf(cstr, x0, P0, Q, R, n, s, "filterpy"), H),
                 Row(f"numpy SIR, {n} particles, hilo's draws",
                     lambda r, n=n, x0=x0, P0=P0, Q=Q, R=R, s=seed: NumpyPf(cstr, x0, P0, Q, R, n, s, "hilo"), H)]
        if n == 50:
            rows.append(Row(f"HILO-MPC PF, {n} particles (its example; seed = repeat)",
                            lambda r, n=n, x0=x0, P0=P0, Q=Q, R=R: HiloMpcPf(data, x0, P0, Q, R, n, r), H))
    evaluate(rows, data, repeats, 0.02)
    notes = [("   HILO-MPC's PF: prior editing (K 0.02) jitters particles whose predicted output is more than 6 sigma "
             "off, until none is; multinomial resampling every step; CVODES steps the particles. Where a jittered "
             "particle has x2 < -1 the ODE's exp(-E/(1 + x2)) overflows, CVODES fails and estimate() raises "
             "(seen in a run of it: a particle at (-0.37, -1.49)).")]
    title = (f"CSTR PF, problems/cstr_pf.yaml: {len(data.U)} steps of {data.dt}, guess (0.4, 0.1), the same "
             f"measurements; step = update + predict")
    return table(title, rows, "0.02") + notes, {r.name: r.result for r in rows}


def mhe_section(data: Data, repeats: int) -> tuple[list[str], dict]:
    from hilo_cli.loop.problem import load_problem

    path = PROBLEMS / "mhe_reaction.yaml"
    spec = load_problem(path).spec.estimator
    guess = [spec.x0[k] for k in ("cA", "cB", "cC")]
    H = "hilo, gauss_newton (default)"
    HN = f"hilo, gauss_newton, arrival none, horizon {spec.horizon - 2} (HILO-MPC's)"
    rows = [Row(H, lambda r: HiloMhe(path)),
            Row("hilo, ipopt", lambda r: HiloMhe(path, ["estimator.solver.name=ipopt"]), H),
            Row("hilo, sqpmethod", lambda r: HiloMhe(path, ["estimator.solver.name=sqpmethod"]), H),
            Row(HN, lambda r: HiloMhe(path, ["estimator.arrival=none", f"estimator.horizon={spec.horizon - 2}"]), H),
            Row("HILO-MPC MHE (its example: Radau collocation 3, IPOPT)",
                lambda r: HiloMpcMhe(data.prm, data.dt, guess, spec.horizon), HN)]
    evaluate(rows, data, repeats, 1e-3)
    title = (f"MHE, problems/mhe_reaction.yaml: {len(data.U)} steps of {data.dt}, horizon {spec.horizon}, "
             "noise-free; step = y_k in, the estimate of x_k+1 out")
    out = table(title, rows, "1e-3 (a step is the index of the state estimated, 1 .. K)")
    hg, by = rows[0].result, {r.name: r.result for r in rows}
    later = [int(r.result["settled"]) for r in rows if str(r.result.get("settled", "")).isdigit()]
    if later:
        k0 = max(later)
        for r in rows[1:]:
            a, b = r.result, by[r.ref]
            if "est" in a and "est" in b:
                d = [np.max(np.abs(x - b["est"][i])) for i, x in a["est"].items() if i >= k0 and i in b["est"]]
                out.append(f"   vs hilo from step {k0} on (all settled): {max(d):.1e}  {r.name}")
    out.append("   HILO-MPC's window (horizon 20: nodes x_k-19 .. x_k+1, measurements y_k-19 .. y_k) puts only the "
               "arrival cost on its first node, not that node's measurement nor a weight on the noise w out of it: "
               "the first node is free of the rest, its arrival cost has no effect and y_k-19 none. It solves "
               "hilo's window without arrival cost over y_k-18 .. y_k (horizon 18) and predicts: the row it is "
               "compared with (from its first estimate on the two differ by the discretization alone). Its first "
               f"estimate is of x_{spec.horizon} (it waits for {spec.horizon} measurements), hilo's of x_1.")
    if hg.get("filtered"):
        fe = [np.max(np.abs(x - data.X[k])) for k, x in enumerate(hg["filtered"])]
        out.append(f"   hilo's filtered estimate x_k|k (est.x after update), gauss_newton: end err {fe[-1]:.2e}")
    return out, {r.name: r.result for r in rows}


def goals(results: dict) -> list[str]:
    out = ["\n== goals (hilo's median per step) =="]
    picks = [("ekf", "hilo", "EKF"), ("ukf", "hilo", "UKF"), ("pf", "hilo, 1000 particles", "PF 1,000 particles"),
             ("mhe", "hilo, gauss_newton (default)", "MHE")]
    for key, name, label in picks:
        r = results.get(key, {}).get(name)
        if not r or "median" not in r:
            continue
        ms = r["median"] * 1e3
        met = "met" if ms <= GOALS[key] else "NOT met"
        out.append(f"   {label:22s} {ms:8.4f} ms  goal <= {GOALS[key]:g} ms: {met}")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", help="comma-separated: ekf, ukf, pf, mhe")
    ap.add_argument("--quick", action="store_true", help="One repeat, fewer steps (a smoke run, not the figures).")
    ap.add_argument("--repeats", type=int, help="Runs of each tool (default 5; --quick 1).")
    ap.add_argument("--out", type=Path, help="Also write the table to this file.")
    args = ap.parse_args()
    warnings.filterwarnings("ignore")
    only = set(args.only.split(",")) if args.only else {"ekf", "ukf", "pf", "mhe"}
    repeats = args.repeats or (1 if args.quick else 5)
    import casadi
    import filterpy
    import hilo_mpc

    lines = [(f"# bench/estimation.py{' --quick' if args.quick else ''}: {time.strftime('%Y-%m-%d')}, "
             f"{os.cpu_count()} cores (shared with other work), python {sys.version.split()[0]}, casadi "
             f"{casadi.__version__}, HILO-MPC {hilo_mpc.__version__}, filterpy {filterpy.__version__}; "
             f"{repeats} repeat(s) of every run, median and max over all their steps (the max is not robust "
             "to the other work)")]
    results: dict = {}
    cstr = plant_data(PROBLEMS / "cstr_ekf.yaml", 60 if args.quick else 200)
    for kind in ("ekf", "ukf"):
        if kind in only:
            out, results[kind] = kalman_section(kind, cstr, repeats)
            lines += out
    if "pf" in only:
        out, results["pf"] = pf_section(cstr, repeats, [50, 1000])
        lines += out
    if "mhe" in only:
        mdata = plant_data(PROBLEMS / "mhe_reaction.yaml", 40 if args.quick else 120)
        out, results["mhe"] = mhe_section(mdata, repeats)
        lines += out
    lines += goals(results)
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        args.out.write_text(text)


if __name__ == "__main__":
    main()
