"""The spec's estimator, built from the `estimator:` section against the controller's model: what every type
shares (measurements, the estimated parameters, the guess, P0, Q, R, each checked at its place in the spec),
then the type's own builder from the registry BUILDERS (one entry per estimator type)."""

from __future__ import annotations

from typing import Callable

import numpy as np

from hilo_cli.errors import SpecError, dotted, suggest
from hilo_cli.model.matrices import weight_matrix

BUILDERS: dict[str, Callable] = {}


def builds(kind: str):
    def register(fn):
        BUILDERS[kind] = fn
        return fn
    return register


def check_names(given, known: list[str], what: str, smap, path: tuple) -> None:
    for name in given:
        if name not in known:
            where = path + (name,)
            raise SpecError(f"'{name}' is not {what}", smap.locate(where, key=True), dotted(where),
                            hint=suggest(name, known) or f"expected one of: {', '.join(known) or 'none'}")


def _once(names: list[str], smap, path: tuple) -> None:
    for i, name in enumerate(names):
        if name in names[:i]:
            raise SpecError(f"'{name}' is listed twice", smap.locate(path + (i,)), dotted(path + (i,)))


MAX_VARIANCE = 1e100  # beyond it a filter's arithmetic (Cholesky factors, inverses) overflows


def _covariance(raw, n: int, name: str, problem, definite: bool) -> np.ndarray:
    path = ("estimator", name)
    M = weight_matrix(raw, n, problem.smap, path, problem.files, what="covariance")
    if np.abs(M).max() > MAX_VARIANCE:
        raise SpecError(f"{name} has an entry of {np.abs(M).max():.3g}; covariances here are at most "
                        f"{MAX_VARIANCE:.0e}", problem.smap.locate(path), dotted(path),
                        hint="a vague guess needs a large variance, not an astronomical one")
    if definite and np.min(np.linalg.eigvalsh(M)) <= 0:
        raise SpecError(f"{name} must be positive definite (its smallest eigenvalue is "
                        f"{np.min(np.linalg.eigvalsh(M)):.3g})", problem.smap.locate(path), dotted(path),
                        hint="give every variance a positive value")
    return M


def build_estimator(problem):
    """The problem's estimator, or None without an estimator section."""
    est = problem.spec.estimator
    if est is None:
        return None
    from hilo_cli.estimation.system import EstimationSystem

    m, smap = problem.model, problem.smap
    if est.measurements is not None:
        where = ("estimator", "measurements")
        if not est.measurements:
            raise SpecError("no measurements: an estimator needs at least one", smap.locate(where), dotted(where),
                            hint=f"outputs: {', '.join(m.outputs) or 'none'}")
        check_names(est.measurements, list(m.outputs), "an output of the model", smap, where)
        _once(est.measurements, smap, where)
    elif not m.outputs:
        raise SpecError("the model has no outputs to measure", smap.locate(("estimator",)), "estimator",
                        hint="declare model.outputs (what the sensors give)")
    check_names(est.parameters, list(m.parameters), "a parameter of the model", smap, ("estimator", "parameters"))
    _once(est.parameters, smap, ("estimator", "parameters"))
    system = EstimationSystem(m, est.measurements, parameters=est.parameters)
    check_names(est.x0, system.names, "a state or estimated parameter", smap, ("estimator", "x0"))
    x0 = system.initial(m.x0)
    for name, v in est.x0.items():
        x0[system.names.index(name)] = v
    P0 = _covariance(est.P0, system.nx, "P0", problem, True)
    # the particles draw their noise from Q; the moving horizon estimate weighs its process noise by Q^-1
    Q = _covariance(est.Q, system.nx, "Q", problem, est.type in ("pf", "mhe"))
    R = _covariance(est.R, system.ny, "R", problem, True)
    return BUILDERS[est.type](problem, est, system, x0, P0, Q, R)


@builds("kf")
def _kf(problem, est, system, x0, P0, Q, R):
    from hilo_cli.estimation.kalman import KalmanFilter

    return KalmanFilter(system, x0, P0, Q, R, linearize_at=(x0, problem.model.u_rest))


@builds("ekf")
def _ekf(problem, est, system, x0, P0, Q, R):
    from hilo_cli.estimation.kalman import KalmanFilter

    return KalmanFilter(system, x0, P0, Q, R)


@builds("ukf")
def _ukf(problem, est, system, x0, P0, Q, R):
    from hilo_cli.estimation.ukf import UnscentedKalmanFilter

    try:
        return UnscentedKalmanFilter(system, x0, P0, Q, R, alpha=est.alpha, beta=est.beta, kappa=est.kappa)
    except ValueError as e:
        raise SpecError(str(e), problem.smap.locate(("estimator", "kappa")), "estimator.kappa") from None


@builds("pf")
def _pf(problem, est, system, x0, P0, Q, R):
    from hilo_cli.estimation.particle import ParticleFilter

    return ParticleFilter(system, x0, P0, Q, R, particles=est.particles, resampling=est.resampling,
                          threshold=est.threshold, roughening=est.roughening, seed=est.seed)


@builds("mhe")
def _mhe(problem, est, system, x0, P0, Q, R):
    from hilo_cli.estimation.mhe import MovingHorizonEstimator

    smap, path = problem.smap, ("estimator", "bounds")
    check_names(est.bounds, system.names, "a state or estimated parameter", smap, path)
    lb, ub = np.full(system.nx, -np.inf), np.full(system.nx, np.inf)
    for name, b in est.bounds.items():
        i = system.names.index(name)
        lb[i] = -np.inf if b.min is None else b.min
        ub[i] = np.inf if b.max is None else b.max
        if lb[i] > ub[i]:
            raise SpecError(f"the bounds of '{name}' are empty (min {lb[i]:g} > max {ub[i]:g})",
                            smap.locate(path + (name,)), dotted(path + (name,)))
        if not lb[i] <= x0[i] <= ub[i]:
            given = name in est.x0
            where = ("estimator", "x0", name) if given else path + (name,)
            raise SpecError(f"the guess of '{name}' ({x0[i]:g}{'' if given else ', from model.x0'}) lies outside "
                            f"its bounds [{lb[i]:g}, {ub[i]:g}]", smap.locate(where), dotted(where),
                            hint="start the estimate inside the bounds")
    if est.solver.name == "fatrop":
        where = ("estimator", "solver", "name")
        raise SpecError("moving horizon estimation solves with ipopt or sqpmethod (fatrop needs dynamics as "
                        "constraints; the window penalizes them)", smap.locate(where), dotted(where))
    return MovingHorizonEstimator(system, x0, P0, Q, R, horizon=est.horizon, arrival=est.arrival, lb=lb, ub=ub,
                                  solver=est.solver)
