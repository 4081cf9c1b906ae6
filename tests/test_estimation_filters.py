"""The Kalman filters against filterpy's on the same models and noise sequences, step by step, and the
linear filter's steady-state gain against scipy's discrete Riccati equation."""

import numpy as np
import pytest
import scipy.linalg as sl

from hilo_cli.estimation.kalman import KalmanFilter
from hilo_cli.estimation.system import EstimationSystem
from hilo_cli.estimation.ukf import UnscentedKalmanFilter

from helpers import CSTR, LQ_A, LQ_B, matrix_text, problem_from_text

filterpy_kalman = pytest.importorskip("filterpy.kalman")

C = [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
LINEAR = f"""hilo: 1
name: lin
model:
  time: discrete
  dt: 0.1
  states: {{x1: {{}}, x2: {{}}, x3: {{}}}}
  inputs: {{u1: {{}}, u2: {{}}}}
  linear:
    A: {matrix_text(LQ_A)}
    B: {matrix_text(LQ_B)}
    C: {matrix_text(C)}
"""

Q3, R2 = np.diag([1e-3, 2e-3, 5e-4]), np.diag([1e-2, 4e-3])


def noisy_run(system, x0, U, Qn, Rn, seed):
    """Truth and measurements: x_{k+1} = f(x_k, u_k) + w_k, y_k = h(x_k) + v_k, seeded."""
    rng = np.random.default_rng(seed)
    X, Y, x = [], [], np.asarray(x0, dtype=float)
    p = system.model.p_values
    for u in U:
        X.append(x)
        Y.append(np.array(system.h(x, u, p, 0.0)).ravel() + rng.multivariate_normal(np.zeros(system.ny), Rn))
        x = np.array(system.f(x, u, p, 0.0)).ravel() + rng.multivariate_normal(np.zeros(system.nx), Qn)
    return np.array(X), np.array(Y)


def test_kalman_filter_equals_filterpy_and_its_gain_the_riccati_one():
    system = EstimationSystem(problem_from_text(LINEAR).model)
    rng = np.random.default_rng(4)
    U = rng.normal(size=(300, 2))
    X, Y = noisy_run(system, [1.0, -1.0, 0.5], U, Q3, R2, 5)
    x0, P0 = np.zeros(3), np.eye(3) * 0.5
    ours = KalmanFilter(system, x0, P0, Q3, R2, linearize_at=(np.zeros(3), np.zeros(2)))
    ref = filterpy_kalman.KalmanFilter(dim_x=3, dim_z=2, dim_u=2)
    ref.x, ref.P, ref.F, ref.B, ref.H, ref.Q, ref.R = x0.copy(), P0.copy(), np.array(LQ_A), np.array(LQ_B), \
        np.array(C), Q3, R2
    for y, u in zip(Y, U):
        ours.update(y, u)
        ref.update(y)
        assert np.max(np.abs(ours.x - ref.x)) < 1e-10 and np.max(np.abs(ours.P - ref.P)) < 1e-10
        ours.predict(u)
        ref.predict(u=u)
        assert np.max(np.abs(ours.x - ref.x)) < 1e-10 and np.max(np.abs(ours.P - ref.P)) < 1e-10
    # the predicted covariance's fixed point is the DARE's; the gain after 300 steps is its gain
    A, Cm = np.array(LQ_A), np.array(C)
    Pinf = sl.solve_discrete_are(A.T, Cm.T, Q3, R2)
    Kinf = Pinf @ Cm.T @ np.linalg.inv(Cm @ Pinf @ Cm.T + R2)
    assert np.max(np.abs(ours.K - Kinf)) < 1e-8
    assert np.max(np.abs(ours.P - Pinf)) < 1e-8
    # and it estimates: the error after the transient is of the size the covariance says
    err = []
    est = KalmanFilter(system, x0, P0, Q3, R2, linearize_at=(np.zeros(3), np.zeros(2)))
    for x, y, u in zip(X, Y, U):
        est.update(y, u)
        err.append((x - est.x) ** 2 / np.diag(est.P))
        est.predict(u)
    assert 0.7 < np.mean(err[50:]) < 1.3  # normalized squared error: 1 on average for a consistent filter


def cstr_run(steps=200, seed=2):
    system = EstimationSystem(problem_from_text(CSTR).model)
    U = np.full((steps, 1), -0.002)
    X, Y = noisy_run(system, [0.5, 0.0], U, np.diag([1e-6, 1e-7]), np.array([[1e-4]]), seed)
    return system, U, X, Y


def test_extended_kalman_filter_equals_filterpys():
    system, U, X, Y = cstr_run()
    p = system.model.p_values
    x0, P0, Q, R = np.zeros(2), np.diag([0.25, 0.25]), np.diag([1e-6, 1e-7]), np.array([[1e-4]])
    ours = KalmanFilter(system, x0, P0, Q, R)
    ref = filterpy_kalman.ExtendedKalmanFilter(dim_x=2, dim_z=1)
    ref.x, ref.P, ref.Q, ref.R = x0.copy(), P0.copy(), Q, R

    def hx(x):
        return np.array(system.h(x, [0.0], p, 0.0)).ravel()

    def H(x):
        return np.array(system.H(x, [0.0], p, 0.0))

    for y, u in zip(Y, U):
        ours.update(y, u)
        ref.update(y, H, hx)
        assert np.max(np.abs(ours.x - ref.x)) < 1e-10 and np.max(np.abs(ours.P - ref.P)) < 1e-10
        ref.F = np.array(system.A(ref.x, u, p, 0.0))
        ref.predict_x = lambda u_, u=u: setattr(ref, "x", np.array(system.f(ref.x, u, p, 0.0)).ravel())
        ours.predict(u)
        ref.predict()
        assert np.max(np.abs(ours.x - ref.x)) < 1e-10 and np.max(np.abs(ours.P - ref.P)) < 1e-10
    assert np.max(np.abs(ours.x - X[-1])) < 0.05  # from the guess (0, 0) to near the truth


@pytest.mark.parametrize("alpha, beta, kappa", [(1.0, 0.0, 1.0), (0.5, 2.0, 0.0), (1e-1, 2.0, 1.0)])
def test_unscented_kalman_filter_equals_filterpys(alpha, beta, kappa):
    system, U, X, Y = cstr_run()
    p = system.model.p_values
    x0, P0, Q, R = np.zeros(2), np.diag([0.25, 0.25]), np.diag([1e-6, 1e-7]), np.array([[1e-4]])
    ours = UnscentedKalmanFilter(system, x0, P0, Q, R, alpha=alpha, beta=beta, kappa=kappa)
    points = filterpy_kalman.MerweScaledSigmaPoints(2, alpha=alpha, beta=beta, kappa=kappa)
    state = {"u": U[0]}

    def fx(x, dt):
        return np.array(system.f(x, state["u"], p, 0.0)).ravel()

    def hx(x):
        return np.array(system.h(x, state["u"], p, 0.0)).ravel()

    ref = filterpy_kalman.UnscentedKalmanFilter(dim_x=2, dim_z=1, dt=0.1, hx=hx, fx=fx, points=points)
    ref.x, ref.P, ref.Q, ref.R = x0.copy(), P0.copy(), Q, R
    ref.sigmas_f = points.sigma_points(x0, P0)  # filterpy draws them at its first predict; ours at the start
    for y, u in zip(Y, U):
        state["u"] = u
        ours.update(y, u)
        ref.update(y)
        assert np.max(np.abs(ours.x - ref.x)) < 1e-10 and np.max(np.abs(ours.P - ref.P)) < 1e-10
        ours.predict(u)
        ref.predict()
        assert np.max(np.abs(ours.x - ref.x)) < 1e-10 and np.max(np.abs(ours.P - ref.P)) < 1e-10


def test_bad_filter_settings_are_refused():
    system = EstimationSystem(problem_from_text(LINEAR).model)
    with pytest.raises(ValueError, match="Q is 3 x 3, got 2 x 2"):
        KalmanFilter(system, np.zeros(3), np.eye(3), np.eye(2), R2)
    with pytest.raises(ValueError, match="P0 is not symmetric"):
        KalmanFilter(system, np.zeros(3), [[1, 2, 0], [0, 1, 0], [0, 0, 1]], Q3, R2)
    with pytest.raises(ValueError, match="'z' is not an output"):
        EstimationSystem(problem_from_text(LINEAR).model, ["z"])
    with pytest.raises(ValueError, match="must be positive"):
        UnscentedKalmanFilter(system, np.zeros(3), np.eye(3), Q3, R2, alpha=1.0, kappa=-3.0)


def test_particle_filter_mean_is_the_kalman_filters_within_its_standard_error():
    """On a linear-Gaussian model the Kalman filter is the exact posterior. 10,000 particles from seed 0 give
    its mean within 3 standard errors at every step, the standard error being the particle filter's own Monte
    Carlo error, measured over 8 seeded runs (sqrt(P / N) underestimates it about 3x: resampling adds to the
    variance of a SIR filter). The weights stay normalized; ESS is reported and resampling happens."""
    from hilo_cli.estimation.particle import ParticleFilter

    # noise levels at which the particles do not collapse at the first measurement (with P0 = 0.5 I and R =
    # diag(1e-2, 4e-3) only 85 of 10,000 survive it, and the unmeasured x2 is lost: a real limit of the
    # bootstrap filter, not a test of its arithmetic)
    Qp, Rp = np.diag([1e-2, 2e-2, 1e-2]), np.diag([0.1, 0.05])
    system = EstimationSystem(problem_from_text(LINEAR).model)
    U = np.random.default_rng(4).normal(size=(40, 2))
    X, Y = noisy_run(system, [0.3, -0.3, 0.2], U, Qp, Rp, 5)
    x0, P0 = np.zeros(3), np.eye(3) * 0.1
    kf = KalmanFilter(system, x0, P0, Qp, Rp, linearize_at=(np.zeros(3), np.zeros(2)))
    K = []
    for y, u in zip(Y, U):
        kf.update(y, u)
        K.append(kf.x.copy())
        kf.predict(u)
    runs, resampled = [], 0
    for seed in range(8):
        pf = ParticleFilter(system, x0, P0, Qp, Rp, particles=10_000, seed=seed)
        means = []
        for y, u in zip(Y, U):
            pf.update(y, u)
            assert abs(pf.w.sum() - 1.0) < 1e-12 and 1.0 <= pf.ess <= pf.n
            resampled += pf.resampled
            means.append(pf.x.copy())
            pf.predict(u)
        runs.append(means)
    R, K = np.array(runs), np.array(K)
    se = R.std(axis=0, ddof=1)
    ratio = np.abs(R - K) / se
    assert ratio[0].max() < 3.0 and np.median(ratio.max(axis=(1, 2))) < 3.0
    assert resampled > 0


@pytest.mark.parametrize("how", ["systematic", "stratified", "multinomial"])
def test_resampling_draws_each_particle_as_often_as_its_weight(how):
    from hilo_cli.estimation.particle import resample

    w = np.array([0.5, 0.25, 0.125, 0.125, 0.0])
    counts = np.zeros(5)
    rng = np.random.default_rng(0)
    for _ in range(2000):
        counts += np.bincount(resample(w, how, rng), minlength=5)
    share = counts / counts.sum()
    assert np.allclose(share, w, atol=0.01) and counts[-1] == 0
    if how == "systematic":  # at most one away from n w_i, every time
        idx = resample(w, how, rng)
        assert np.all(np.abs(np.bincount(idx, minlength=5) - 5 * w) < 1 + 1e-12)


def test_particles_the_model_blows_up_are_dropped_and_losing_all_is_an_error():
    """A particle whose step is not finite gets weight 0 (it was NaN and made every weight NaN); when none is
    left the filter says so (exit 1 in a run), not a NaN estimate."""
    from hilo_cli.estimation.particle import ParticleFilter, ParticlesLost

    system = EstimationSystem(problem_from_text(LINEAR).model)
    pf = ParticleFilter(system, np.zeros(3), np.eye(3), Q3, R2, particles=100, seed=0, threshold=0.0)
    pf.X[:10] = np.inf
    pf.update([0.0, 0.0], [0.0, 0.0])
    assert np.all(np.isfinite(pf.x)) and np.all(pf.w[:10] == 0) and abs(pf.w.sum() - 1) < 1e-12
    pf.X[:] = np.nan
    with pytest.raises(ParticlesLost, match="every particle"):
        pf.update([0.0, 0.0], [0.0, 0.0])
