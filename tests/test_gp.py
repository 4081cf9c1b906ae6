"""Gaussian-process components held against scikit-learn itself: the kernel language's matrices against the
scikit-learn kernels it builds, the CasADi rebuild of a fitted GP against GaussianProcessRegressor.predict, fit_gp
against a GaussianProcessRegressor built by hand, the saved arrays through a real .npz file, and the kernel
parse errors at their offsets."""

import subprocess
import sys
import warnings

import casadi as ca
import numpy as np
import pytest

from hilo_cli.errors import ParseError
from hilo_cli.learning.gp import casadi_gp, fit_gp, from_arrays, from_sklearn, predict_numpy, to_arrays
from hilo_cli.learning.kernels import (
    Combine,
    Leaf,
    casadi_kernel,
    casadi_kernel_diag,
    fitted_values,
    kernel_names,
    numpy_kernel,
    numpy_kernel_diag,
    parse_kernel,
    to_sklearn,
)

sklearn_gp = pytest.importorskip("sklearn.gaussian_process")

RNG = np.random.default_rng(7)
X2 = RNG.uniform(0.0, 5.0, (40, 2))  # two inputs
Y2 = np.sin(X2[:, 0]) + 0.5 * np.cos(1.3 * X2[:, 1]) + 0.05 * RNG.standard_normal(40)
Q2 = RNG.uniform(-0.5, 5.5, (200, 2))
S2 = np.sin(X2[:, 0]) + 0.5 * np.cos(1.3 * X2[:, 1])  # noise-free: long length scales, an ill-conditioned K
T1 = np.sort(RNG.uniform(0.0, 15.0, 40))[:, None]  # one input: the periodic kernel is for a 1-d input
Y1 = np.sin(T1[:, 0]) + 0.1 * T1[:, 0] + 0.05 * RNG.standard_normal(40)
Q1 = np.linspace(-1.0, 16.0, 200)[:, None]

MEAN_TOL, STD_TOL = 1e-10, 1e-8

# (kernel, noise alpha, data: 1 (one input), 2 (two inputs), "smooth" (two inputs, noise-free targets))
CASES = [
    ("rbf", 1e-3, 2), ("rbf(ard=true)", 1e-3, 2), ("se(length_scale=2)", 1e-3, 2),
    ("matern(nu=0.5)", 1e-3, 2), ("matern(nu=1.5)", 1e-3, 2), ("matern(nu=2.5, ard=true)", 1e-3, 2),
    ("rational_quadratic(alpha=0.5)", 1e-3, 2), ("periodic(period=6)", 1e-3, 1), ("linear", 1e-2, 2),
    ("constant", 1e-2, 2), ("white", 1e-10, 2),
    ("rbf + linear", 1e-3, 2), ("matern(nu=1.5) * periodic(period=6)", 1e-3, 1),
    ("constant * rbf(ard=true) + white", 1e-10, 2), ("(periodic(period=6) + linear) * constant", 1e-3, 1),
    ("2 * matern(nu=0.5) * rbf + 0.5 * linear + white(noise=0.1)", 1e-10, 2),
    ("rbf(ard=true)", 1e-10, "smooth"), ("matern(nu=2.5)", 1e-10, "smooth"),
]


def data(which):
    return {1: (T1, Y1, Q1), 2: (X2, Y2, Q2), "smooth": (X2, S2, Q2)}[which]


def sklearn_fit(text, X, y, alpha, normalize, restarts=0, seed=0):
    gpr = sklearn_gp.GaussianProcessRegressor(to_sklearn(parse_kernel(text), X.shape[1]), alpha=alpha,
                                              normalize_y=normalize, n_restarts_optimizer=restarts, random_state=seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return gpr.fit(X, y)


def sklearn_predict(gpr, Xq):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "predicted variances smaller than 0"
        return gpr.predict(Xq, return_std=True)


def evaluate(outputs, Xq):
    """casadi_gp through a casadi.Function at every row of Xq: (mean, std, latent_std), each (m x outputs)."""
    x = ca.SX.sym("x", Xq.shape[1])
    f = ca.Function("gp", [x], list(casadi_gp(outputs, x))).map(len(Xq))
    return tuple(np.array(v).T for v in f(Xq.T))


@pytest.mark.parametrize("normalize", [True, False], ids=["normalize", "raw"])
@pytest.mark.parametrize("text,alpha,which", CASES, ids=[f"{c[0]}@{c[1]:g}@{c[2]}" for c in CASES])
def test_the_casadi_rebuild_is_sklearns_prediction(text, alpha, which, normalize):
    X, y, Xq = data(which)
    gpr = sklearn_fit(text, X, y, alpha, normalize)
    mean_ref, std_ref = sklearn_predict(gpr, Xq)
    out = from_sklearn(text, gpr)
    mean, std, latent = evaluate([out], Xq)
    assert np.max(np.abs(mean[:, 0] - mean_ref)) < MEAN_TOL
    assert np.max(np.abs(std[:, 0] - std_ref)) < STD_TOL
    assert np.all(latent <= std + 1e-12)
    mean_np, std_np = predict_numpy([out], Xq)
    assert np.max(np.abs(mean_np[:, 0] - mean_ref)) < MEAN_TOL
    assert np.max(np.abs(std_np[:, 0] - std_ref)) < STD_TOL


@pytest.mark.parametrize("text", ["rbf + white(noise=0.3)", "constant * rbf(ard=true) + white"])
def test_the_latent_std_leaves_out_the_white_noise(text):
    gpr = sklearn_fit(text, X2, Y2, 1e-10, True)
    _, std_ref = sklearn_predict(gpr, Q2)
    noise = gpr.kernel_.k2.noise_level * gpr._y_train_std ** 2  # the white term is added at the top of the sum
    _, _, latent = evaluate([from_sklearn(text, gpr)], Q2)
    assert np.max(np.abs(latent[:, 0] ** 2 - np.maximum(std_ref ** 2 - noise, 0.0))) < 1e-10


KERNEL_TEXTS = [c[0] for c in CASES] + ["rational_quadratic(length_scale=0.3, alpha=4)", "linear(sigma0=0.2) * 3",
                                        "periodic(period=2, length_scale=0.5) + constant(value=0.1)"]


@pytest.mark.parametrize("text", KERNEL_TEXTS)
def test_kernel_matrices_are_sklearns(text):
    node = parse_kernel(text)
    kernel = to_sklearn(node, 2)
    values = fitted_values(node, kernel, 2)  # the initial values, unfitted
    A, B = RNG.uniform(0, 3, (9, 2)), RNG.uniform(0, 3, (6, 2))
    np.testing.assert_allclose(numpy_kernel(node, values, A, B, 2), kernel(A, B), rtol=1e-13, atol=1e-14)
    np.testing.assert_allclose(numpy_kernel(node, values, A, None, 2), kernel(A), rtol=1e-13, atol=1e-14)
    np.testing.assert_allclose(numpy_kernel_diag(node, values, A, 2), kernel.diag(A), rtol=1e-13, atol=1e-14)
    x = ca.SX.sym("x", 2)
    f = ca.Function("k", [x], [casadi_kernel(node, values, x, B, 2), casadi_kernel_diag(node, values, x, 2)])
    for a in A[:3]:
        k, kxx = f(a)
        np.testing.assert_allclose(np.array(k).ravel(), kernel(a[None, :], B).ravel(), rtol=1e-13, atol=1e-14)
        assert abs(float(kxx) - kernel.diag(a[None, :])[0]) < 1e-13


def test_fit_gp_is_a_directly_built_sklearn_regressor():
    Y = np.column_stack([Y2, np.cos(X2[:, 0] * X2[:, 1] / 4)])
    kernels = ["constant * rbf(ard=true) + white", "matern(nu=2.5)"]
    outputs = fit_gp(X2, Y, kernels, noise=1e-8, normalize=True, restarts=2, seed=3)
    mean, std, _ = evaluate(outputs, Q2)
    for i, (text, out) in enumerate(zip(kernels, outputs)):
        gpr = sklearn_fit(text, X2, Y[:, i], 1e-8, True, restarts=2, seed=3)
        assert out.log_marginal_likelihood == pytest.approx(gpr.log_marginal_likelihood_value_, rel=1e-12)
        mean_ref, std_ref = sklearn_predict(gpr, Q2)
        assert np.max(np.abs(mean[:, i] - mean_ref)) < MEAN_TOL
        assert np.max(np.abs(std[:, i] - std_ref)) < STD_TOL


@pytest.mark.parametrize("mean_fn", ["constant", "linear"])
def test_mean_functions_are_least_squares_then_a_gp_on_the_residual(mean_fn):
    y = Y2 + 2.0 * X2[:, 0] - 0.7 * X2[:, 1] + 3.0
    outputs = fit_gp(X2, y, ["rbf(ard=true) + white"], mean=mean_fn, noise=1e-10, restarts=1, seed=1)
    Phi = np.ones((len(X2), 1)) if mean_fn == "constant" else np.column_stack([np.ones(len(X2)), X2])
    coef = np.linalg.lstsq(Phi, y, rcond=None)[0]
    np.testing.assert_allclose(outputs[0].mean_coef, coef, rtol=1e-12, atol=1e-12)
    gpr = sklearn_fit("rbf(ard=true) + white", X2, y - Phi @ coef, 1e-10, True, restarts=1, seed=1)
    gp_mean, std_ref = sklearn_predict(gpr, Q2)
    Phi_q = np.ones((len(Q2), 1)) if mean_fn == "constant" else np.column_stack([np.ones(len(Q2)), Q2])
    mean, std, _ = evaluate(outputs, Q2)
    assert np.max(np.abs(mean[:, 0] - (Phi_q @ coef + gp_mean))) < MEAN_TOL
    assert np.max(np.abs(std[:, 0] - std_ref)) < STD_TOL


def test_a_periodic_kernel_finds_the_period_of_a_sine():
    """Two periods of sin(t) from an initial period of 6. (The likelihood is sharply multimodal in the period: over
    many periods, or without the white term, the optimizer from one start can end at 4*pi or at a huge period.)"""
    t = np.linspace(0.0, 2 * 2 * np.pi, 24)[:, None]
    out, = fit_gp(t, np.sin(t[:, 0]), ["periodic(period=6) + white"], restarts=0)
    period = out.values[0]
    assert abs(period - 2 * np.pi) < 0.05 * 2 * np.pi, period


@pytest.fixture
def saved(tmp_path):
    Y = np.column_stack([Y2, Y2 ** 2])
    outputs = fit_gp(X2, Y, ["constant * rbf(ard=true) + white", "matern(nu=1.5) + linear"], mean="linear",
                     restarts=0)
    path = tmp_path / "gp.npz"
    np.savez(path, **to_arrays(outputs))
    return outputs, path


def test_the_arrays_round_trip_through_an_npz_file(saved):
    outputs, path = saved
    with np.load(path, allow_pickle=False) as arrays:
        assert all(arrays[k].dtype != object for k in arrays.files)
        loaded = from_arrays(arrays)
    assert [o.kernel for o in loaded] == [o.kernel for o in outputs]
    for before, after in zip(evaluate(outputs, Q2), evaluate(loaded, Q2)):
        assert np.array_equal(before, after)


def corrupt(path, tmp_path, change):
    with np.load(path, allow_pickle=False) as arrays:
        arrays = dict(arrays)
    change(arrays)
    bad = tmp_path / "bad.npz"
    np.savez(bad, **arrays)
    return np.load(bad, allow_pickle=False)


@pytest.mark.parametrize("change,message", [
    (lambda a: a.pop("o1.L"), "no 'o1.L'"),
    (lambda a: a.pop("n_outputs"), "no 'n_outputs'"),
    (lambda a: a.update({"o0.alpha": a["o0.alpha"][:-1]}), "'o0.alpha' has shape"),
    (lambda a: a.update({"o0.L": a["o0.L"][:, :-1]}), "'o0.L' has shape"),
    (lambda a: a.update({"o1.values": a["o1.values"][1:]}), "'o1.values' has shape"),
    (lambda a: a.update({"o0.X": a["o0.X"][:, :1]}), "shape"),
    (lambda a: a.update({"o0.L": a["o0.L"].T}), "lower triangular"),
    (lambda a: a.update({"o0.kernel": np.array("rbf +")}), "not a kernel expression"),
    (lambda a: a.update({"o0.kernel": np.array(3.0)}), "'o0.kernel'"),
    (lambda a: a.update({"o1.alpha": np.full_like(a["o1.alpha"], np.nan)}), "not finite"),
    (lambda a: a.update({"n_outputs": np.array(3)}), "no 'o2.kernel'"),
])
def test_a_corrupted_file_is_refused(saved, tmp_path, change, message):
    _, path = saved
    with corrupt(path, tmp_path, change) as arrays, pytest.raises(ValueError, match=message):
        from_arrays(arrays)


def test_the_rebuild_needs_no_sklearn(saved):
    _, path = saved
    code = ("import sys, numpy as np, casadi as ca\n"
            "from hilo_cli.learning.gp import casadi_gp, from_arrays\n"
            "out = from_arrays(np.load(sys.argv[1], allow_pickle=False))\n"
            "x = ca.SX.sym('x', 2)\n"
            "print(ca.Function('f', [x], list(casadi_gp(out, x)))([1.0, 2.0])[0])\n"
            "assert not [m for m in sys.modules if m.startswith('sklearn')]\n")
    run = subprocess.run([sys.executable, "-c", code, str(path)], check=False, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr


@pytest.mark.parametrize("text", ["matern(nu=0.5)", "matern(nu=1.5)", "periodic(period=3)", "rbf"])
def test_derivatives_are_finite_at_a_training_point(text):
    out, = fit_gp(T1, Y1, [text], noise=1e-6, restarts=0)
    x = ca.SX.sym("x", 1)
    mean, std, latent = casadi_gp([out], x)
    jac = ca.Function("j", [x], [ca.jacobian(ca.vertcat(mean, std, latent), x)])
    assert np.all(np.isfinite(np.array(jac(T1[3]))))


@pytest.mark.parametrize("text,offset,message,hint", [
    ("rbf + matern(nu=2)", 16, "nu must be 0.5, 1.5 or 2.5", None),
    ("rbff", 0, "unknown kernel 'rbff'", "did you mean 'rbf'?"),
    ("rbf(", 4, "expected an option name", None),
    ("rbf * * white", 6, "expected a kernel, found '*'", None),
    ("periodic(period=-1)", 16, "'period' must be positive", None),
    ("", 0, "empty", "rbf"),
    ("rbf)", 3, "unbalanced ')'", None),
    ("(rbf + white", 12, "expected ')'", None),
    ("rbf white", 4, "expected '+' or '*'", None),
    ("rbf(ard=1)", 8, "takes true or false", None),
    ("rbf(length_scale=true)", 17, "takes a positive number", None),
    ("rbf(lenght_scale=2)", 4, "unknown option 'lenght_scale'", "did you mean 'length_scale'?"),
    ("matern(ard=true, ard=false)", 17, "given twice", None),
    ("rational_quadratic(ard=true)", 19, "unknown option 'ard'", "length_scale, alpha"),
    ("0 * rbf", 0, "'value' must be positive", None),
    ("white(noise=1e-20)", 12, "between", None),
    ("rbf & white", 4, "unexpected character '&'", None),
    ("-rbf", 0, "expected a kernel", "no subtraction"),
    ("(" * 21 + "rbf" + ")" * 21, 20, "nest more than 20", None),
    ("+".join(["rbf"] * 51), 200, "more than 50", None),
    ("rbf" * 700, 0, "at most 2000", None),
])
def test_kernel_parse_errors_point_at_the_problem(text, offset, message, hint):
    with pytest.raises(ParseError) as e:
        parse_kernel(text)
    assert e.value.offset == offset and message in e.value.message
    assert hint is None or hint in (e.value.hint or "")


def test_the_expression_tree():
    node = parse_kernel(" 2*se(ard = true, length_scale=0.5) + (white + linear) * matern ")
    assert isinstance(node, Combine) and node.op == "+"
    big = {"length_scale_min": 1e-5, "length_scale_max": 1e5}
    assert node.left == Combine("*", Leaf("constant", {"value": 2.0, "value_min": 1e-5, "value_max": 1e5}, 1),
                                Leaf("rbf", {"length_scale": 0.5, "ard": True} | big, 3), 2)
    assert node.right.op == "*" and node.right.right == Leaf("matern", {"length_scale": 1.0, "nu": 1.5, "ard": False}
                                                             | big, 57)
    assert {"rbf", "se", "matern", "rational_quadratic", "periodic", "linear", "constant", "white"} == set(kernel_names())


def test_fit_gp_refuses_bad_arguments():
    with pytest.raises(ValueError, match="2 outputs but 1 kernels"):
        fit_gp(X2, np.column_stack([Y2, Y2]), ["rbf"])
    with pytest.raises(ValueError, match="unknown mean function"):
        fit_gp(X2, Y2, ["rbf"], mean="quadratic")
    with pytest.raises(ParseError):
        fit_gp(X2, Y2, ["rbf +"])
    with pytest.raises(ValueError, match="same n"):
        fit_gp(X2, Y2[:-1], ["rbf"])


def test_a_hyperparameter_range_is_where_scikit_learn_fits_it():
    """period_min/period_max become ExpSineSquared's periodicity_bounds; the fit stays inside them even where the
    likelihood's best point lies outside (an alias of the period at the sampling interval)."""
    k = to_sklearn(parse_kernel("periodic(period=10, period_min=5, period_max=20) * constant(value_max=100)"), 1)
    assert k.k1.periodicity_bounds == (5.0, 20.0) and k.k2.constant_value_bounds == (1e-5, 100.0)
    t = np.arange(0, 30, 0.5)[:, None]
    y = np.sin(2 * np.pi * t[:, 0] / 8.0)[:, None]
    for lo, hi in [(5, 12), (9, 20)]:
        gp = fit_gp(t, y, [f"periodic(period=10, period_min={lo}, period_max={hi})"], restarts=3)[0]
        assert lo <= gp.values[0] <= hi
    fitted = fit_gp(t, y, ["constant * periodic(period=10, period_min=5, period_max=12) + white"], restarts=3)[0].values
    fitted = fitted[1:]
    assert abs(fitted[0] - 8.0) < 0.01 * 8.0
    for text, message in [("periodic(period_min=5, period_max=2)", "period_min \\(5\\) must be below"),
                          ("periodic(period=1, period_min=5)", "initial period \\(1\\) lies outside"),
                          ("rbf(length_scale_max=1e9)", "must lie between")]:
        with pytest.raises(ParseError, match=message):
            parse_kernel(text)
