"""Networks: the CasADi rebuild against torch's own forward pass and autograd, training determinism."""

import casadi as ca
import numpy as np
import pytest

torch = pytest.importorskip("torch")

from hilo_cli.learning.ann import ACTIVATIONS, Network  # noqa: E402
from hilo_cli.learning.train_ann import _build, train_network  # noqa: E402
from hilo_cli.spec.learning import Ann  # noqa: E402


def config(**kw):
    base = {"type": "ann", "inputs": ["a", "b", "c"], "outputs": ["y", "z"], "layers": [16, 12],
            "data": {"file": "d.csv"}, "epochs": 20, "seed": 3}
    return Ann.model_validate({**base, **kw})


def data(n=300, seed=0):
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(n, 3)) * [1.0, 3.0, 0.2] + [0.0, 5.0, -1.0]
    Y = np.column_stack([np.sin(X[:, 0]) * X[:, 1], X[:, 2] ** 2 + 0.1 * X[:, 0]])
    return X, Y


def torch_net(cfg, net: Network):
    """torch's module of the same architecture with the trained weights, the scalers applied around it."""
    module, linears = _build(cfg, net.n_inputs, net.n_outputs, net.activations)
    with torch.no_grad():
        for lin, W, b in zip(linears, net.weights, net.biases):
            lin.weight.copy_(torch.from_numpy(W))
            lin.bias.copy_(torch.from_numpy(b))
    xs, xc, ys, yc = (torch.from_numpy(a) for a in (net.x_shift, net.x_scale, net.y_shift, net.y_scale))
    return lambda x: module((x - xs) / xc) * yc + ys


@pytest.mark.parametrize("act", ACTIVATIONS)
def test_casadi_rebuild_equals_torch_forward_and_autograd(act):
    cfg = config(activation=act)
    X, Y = data()
    net, _ = train_network(cfg, X, Y)
    f = torch_net(cfg, net)
    rng = np.random.default_rng(1)
    Xq = rng.normal(size=(1000, 3)) * [2.0, 6.0, 1.0] + [0.0, 5.0, -1.0]
    ref = f(torch.from_numpy(Xq)).detach().numpy()
    x = ca.SX.sym("x", 3)
    F = ca.Function("f", [x], [net.casadi(x)])
    ours = np.array(F.map(len(Xq))(Xq.T)).T
    assert np.abs(ours - ref).max() <= 1e-12 * max(1.0, np.abs(ref).max())
    np.testing.assert_allclose(net.numpy(Xq), ref, rtol=0, atol=1e-12 * max(1.0, np.abs(ref).max()))
    J = ca.Function("J", [x], [ca.jacobian(net.casadi(x), x)])
    for xq in Xq[:50]:
        ref_j = torch.autograd.functional.jacobian(f, torch.from_numpy(xq)).numpy()
        assert np.abs(np.array(J(xq)) - ref_j).max() <= 1e-10 * max(1.0, np.abs(ref_j).max())


def test_same_seed_gives_bit_equal_weights_and_another_seed_does_not():
    X, Y = data()
    a, ha = train_network(config(), X, Y, X[:50], Y[:50])
    b, hb = train_network(config(), X, Y, X[:50], Y[:50])
    c, _ = train_network(config(seed=4), X, Y, X[:50], Y[:50])
    assert all(np.array_equal(u, v) for u, v in zip(a.weights + a.biases, b.weights + b.biases))
    assert ha.train == hb.train and ha.validation == hb.validation
    assert not np.array_equal(a.weights[0], c.weights[0])


@pytest.mark.parametrize("optimizer,loss", [("adam", "mse"), ("adamw", "huber"), ("sgd", "mae"), ("lbfgs", "mse")])
def test_every_optimizer_lowers_the_loss(optimizer, loss):
    X, Y = data()
    _, h = train_network(config(optimizer=optimizer, loss=loss, epochs=30, layers=[20]), X, Y)
    assert h.train[-1] < 0.5 * h.train[0]


def test_early_stopping_keeps_the_best_validation_epoch():
    X, Y = data(60)
    Xv, Yv = data(40, seed=9)
    net, h = train_network(config(epochs=2000, patience=20, layers=[64, 64], lr=0.05), X, Y, Xv, Yv)
    assert h.stopped_early and len(h.validation) == h.best_epoch + 21
    f = torch_net(config(layers=[64, 64]), net)
    ys = (Yv - net.y_shift) / net.y_scale
    kept = float(np.mean((((f(torch.from_numpy(Xv)).detach().numpy()) - net.y_shift) / net.y_scale - ys) ** 2))
    assert kept == pytest.approx(min(h.validation), rel=1e-9)


def test_arrays_round_trip_and_a_wrong_shape_is_refused():
    X, Y = data()
    net, _ = train_network(config(epochs=2), X, Y)
    back = Network.from_arrays(net.to_arrays(), 3, 2, [16, 12])
    np.testing.assert_array_equal(back.numpy(X), net.numpy(X))
    with pytest.raises(ValueError, match="shape"):
        Network.from_arrays(net.to_arrays(), 3, 2, [16, 13])
    bad = net.to_arrays()
    bad["W1"] = bad["W1"] * np.nan
    with pytest.raises(ValueError, match="finite"):
        Network.from_arrays(bad, 3, 2, [16, 12])


def test_restarts_keep_the_best_of_the_seeds_each_as_trained_alone():
    """restarts: 2 is three trainings from seeds 3, 4, 5; the kept network is bit-equal to the one trained
    alone from the seed with the lowest best validation loss, and the card's scores are theirs."""
    X, Y = data()
    Xv, Yv = data(80, seed=5)
    net, h = train_network(config(restarts=2, epochs=15), X, Y, Xv, Yv)
    alone = [train_network(config(seed=s, epochs=15), X, Y, Xv, Yv) for s in (3, 4, 5)]
    scores = [min(a[1].validation) for a in alone]
    assert h.scores == scores and h.restart == int(np.argmin(scores))
    best = alone[h.restart][0]
    assert all(np.array_equal(u, v) for u, v in zip(net.weights + net.biases, best.weights + best.biases))
    seen = []
    train_network(config(restarts=1, epochs=4), X, Y, Xv, Yv, lambda e, tr, va: seen.append(e))
    assert seen == list(range(8))  # the epochs of both starts, in sequence
