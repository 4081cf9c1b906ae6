"""Spec models of the `estimator:` section (Kalman filters that give the controller an estimate of the state
from noisy measurements) and of the simulated plant's noise (`simulation.noise:`)."""

from __future__ import annotations

from typing import Annotated, Literal, Union

from pydantic import Field, ValidationInfo, field_validator
from pydantic_core import PydanticCustomError

from hilo_cli.spec.base import Matrix, Name, Strict
from hilo_cli.spec.control import _allowed_options
from hilo_cli.spec.solver_options import NLP_SOLVERS

ESTIMATOR_TYPES = ("kf", "ekf", "ukf", "pf", "mhe")
MAX_HORIZON = 1000
MAX_PARTICLES = 1_000_000


class Noise(Strict):
    """Seeded Gaussian noise of the simulated plant: on its state after each step (process) and on what the
    sensors read (measurement), as standard deviations by name."""

    process: dict[Name, float] = Field(default_factory=dict, description="Standard deviation of the noise added "
                                       "to each named state after every step. Default: none.")
    measurement: dict[Name, float] = Field(default_factory=dict, description="Standard deviation of the noise "
                                           "added to each named output when it is measured. Default: none.")
    process_covariance: Matrix | None = Field(None, description="Instead of process: the full covariance of the "
                                              "process noise over the states (a number, a diagonal or a matrix). "
                                              "Default: none.")
    measurement_covariance: Matrix | None = Field(None, description="Instead of measurement: the full covariance "
                                                  "of the measurement noise over the measured outputs, in their "
                                                  "order. Default: none.")
    seed: int = Field(0, ge=0, description="Seed of both: the same seed gives the same run. Default: 0.")


class _Estimator(Strict):  # what every estimator takes
    measurements: list[Name] | None = Field(None, description="The outputs the sensors give, by name. Default: "
                                            "every output of the model.")
    x0: dict[Name, float] = Field(default_factory=dict, description="The initial guess of the state, where it "
                                  "differs from model.x0. Default: model.x0.")
    P0: Matrix = Field(1.0, description="Covariance of the initial guess: a number (times the identity), a list "
                                        "(diagonal) or a matrix. Default: 1.")
    Q: Matrix = Field(1e-6, description="Covariance of the process noise over one step, as the filter assumes it. "
                                        "Default: 1e-6.")
    R: Matrix = Field(1e-4, description="Covariance of the measurement noise, as the filter assumes it. Default: "
                                        "1e-4.")
    parameters: list[Name] = Field(default_factory=list, description="Model parameters estimated with the state: "
                                   "they join it after the states (x0 may give their guess, P0 and Q are then "
                                   "sized states + parameters; a parameter's Q is the variance of its random walk "
                                   "per step). Default: none.")


class Kf(_Estimator):
    """The linear Kalman filter: the model linearized once about x0 and the inputs at rest (exact for a
    linear model)."""

    type: Literal["kf"] = Field(description="kf: the linear Kalman filter.")


class Ekf(_Estimator):
    """The extended Kalman filter: the model linearized about each estimate (Jacobians from CasADi)."""

    type: Literal["ekf"] = Field(description="ekf: the extended Kalman filter.")


class Ukf(_Estimator):
    """The unscented Kalman filter with van der Merwe's scaled sigma points."""

    type: Literal["ukf"] = Field(description="ukf: the unscented Kalman filter.")
    alpha: float = Field(1.0, gt=0, le=10, description="Spread of the sigma points. Default: 1.")
    beta: float = Field(0.0, ge=0, le=10, description="Prior knowledge of the distribution (2 is optimal for a "
                                                      "Gaussian). Default: 0.")
    kappa: float = Field(0.0, ge=-100, le=100, description="Secondary scaling. Default: 0.")


class Pf(_Estimator):
    """The particle filter (sequential importance resampling): particles through the model's step with process
    noise drawn from Q, weighted by the measurement's likelihood under R, resampled when the effective sample
    size falls below threshold * particles."""

    type: Literal["pf"] = Field(description="pf: the particle filter.")
    particles: int = Field(1000, ge=2, le=MAX_PARTICLES, description="Number of particles. Default: 1000.")
    resampling: Literal["systematic", "stratified", "multinomial"] = Field("systematic", description="How "
                                                                          "particles are drawn again. Default: "
                                                                          "systematic.")
    threshold: float = Field(0.5, ge=0, le=1, description="Resample when the effective sample size is below "
                                                          "this share of the particles (1: every step). Default: "
                                                          "0.5.")
    roughening: float = Field(0.0, ge=0, le=10, description="Jitter after resampling, in units of each state's "
                                                            "spread times particles^(-1/n). Default: 0 (none).")
    seed: int = Field(0, ge=0, le=2 ** 32 - 1, description="Seed of the particles' draws. Default: 0.")


class Bound(Strict):
    """Bounds on one estimated state or parameter."""

    min: float | None = Field(None, description="Lower bound. Default: none.")
    max: float | None = Field(None, description="Upper bound. Default: none.")


class MheSolver(Strict):
    """The solver of the moving horizon window and its options."""

    name: Literal["gauss_newton", "ipopt", "sqpmethod"] = Field(
        "gauss_newton", description="gauss_newton (hilo's bounded Gauss-Newton: the window is a least-squares "
                                    "problem; the fastest), ipopt (interior point) or sqpmethod (CasADi's SQP "
                                    "with qrqp). Default: gauss_newton.")
    options: dict[str, float | int | str | bool] = Field(
        default_factory=dict, description="Options of ipopt or sqpmethod, from the allow-lists of docs/security.md "
                                          "(none for gauss_newton). Default: none.")
    tol: float | None = Field(None, gt=0, description="Convergence tolerance (gauss_newton: of the step, relative "
                                                      "to the variables). Default: 1e-10 for gauss_newton, 1e-8 "
                                                      "for the others.")
    max_iter: int = Field(50, ge=1, le=100_000, description="Iteration limit per window. Default: 50.")

    @field_validator("options")
    @classmethod
    def _allowed(cls, v, info: ValidationInfo):
        name = info.data.get("name")
        if name == "gauss_newton" and v:
            raise PydanticCustomError("solver_option", "{message}", {
                "message": "gauss_newton takes no options (only tol and max_iter)", "option": next(iter(v))})
        return v if name == "gauss_newton" else _allowed_options(v, name, NLP_SOLVERS)


class Mhe(_Estimator):
    """Moving horizon estimation: the states over the last `horizon` intervals that best explain the window's
    measurements (weighted least squares: the measurements by R^-1, the process noise by Q^-1, the arrival
    cost on the window's first state), within bounds, solved at every sample."""

    type: Literal["mhe"] = Field(description="mhe: moving horizon estimation.")
    horizon: int = Field(ge=1, le=MAX_HORIZON, description="Number of sampling intervals in the window (it holds "
                                                           "horizon + 1 measurements, the newest included).")
    arrival: Literal["smoothed", "ekf", "fixed", "none"] = Field(
        "smoothed", description="The arrival cost: smoothed (the previous window's estimate of the new first "
                                "state, weighted by the inverse of a covariance that the EKF's recursion carries "
                                "along the estimates; robust on nonlinear models), ekf (the mean and covariance of "
                                "an extended Kalman filter run on the measurements that leave the window: the "
                                "Kalman filter exactly on a linear model), fixed (weight P0^-1 on the previous "
                                "estimate of the window's first state) or none. Default: smoothed.")
    bounds: dict[Name, Bound] = Field(default_factory=dict, description="Bounds on states and estimated "
                                      "parameters by name, e.g. {cA: {min: 0}}. Default: none.")
    solver: MheSolver = Field(default_factory=MheSolver, description="The solver of the "
                           "window. Default: gauss_newton.")


Estimator = Annotated[Union[Kf, Ekf, Ukf, Pf, Mhe], Field(discriminator="type")]
