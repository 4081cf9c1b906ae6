"""Spec models of the `estimator:` section (Kalman filters that give the controller an estimate of the state
from noisy measurements) and of the simulated plant's noise (`simulation.noise:`)."""

from __future__ import annotations

from typing import Annotated, Literal, Union

from pydantic import Field

from hilo_cli.spec.base import Matrix, Name, Strict

ESTIMATOR_TYPES = ("kf", "ekf", "ukf", "pf")
MAX_PARTICLES = 1_000_000


class Noise(Strict):
    """Seeded Gaussian noise of the simulated plant: on its state after each step (process) and on what the
    sensors read (measurement), as standard deviations by name."""

    process: dict[Name, float] = Field(default_factory=dict, description="Standard deviation of the noise added "
                                       "to each named state after every step. Default: none.")
    measurement: dict[Name, float] = Field(default_factory=dict, description="Standard deviation of the noise "
                                           "added to each named output when it is measured. Default: none.")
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


Estimator = Annotated[Union[Kf, Ekf, Ukf, Pf], Field(discriminator="type")]
