"""Training of a feed-forward network with PyTorch, in float64 and deterministically: the seed fixes the
initial weights, the validation split (learning/data.py) and the order of the batches, and torch runs with
its deterministic algorithms on one thread, so the same seed gives bit-equal weights on one machine.

torch is imported here only, and this module only by the training step: a spec whose networks are trained
already (artefacts) runs without importing torch."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from hilo_cli.learning.ann import Network

DEFAULT_LR = {"adam": 1e-2, "adamw": 1e-2, "sgd": 5e-2, "lbfgs": 1.0}


@dataclass
class History:
    """Losses per epoch (on the scaled outputs), the epoch whose weights were kept, and the time taken."""

    train: list[float] = field(default_factory=list)
    validation: list[float] = field(default_factory=list)
    best_epoch: int = 0
    seconds: float = 0.0
    stopped_early: bool = False
    best_score: float = float("inf")  # the kept epoch's validation loss (training loss without validation)
    restart: int = 0  # which start was kept: 0 the first (seed), r the one from seed + r
    scores: list[float] = field(default_factory=list)  # best_score of every start


def scalers(A: np.ndarray, kind: str) -> tuple[np.ndarray, np.ndarray]:
    """(shift, scale) per column: standard (mean, std), minmax (to [-1, 1]) or none; a constant column keeps
    scale 1."""
    if kind == "none":
        return np.zeros(A.shape[1]), np.ones(A.shape[1])
    if kind == "standard":
        shift, scale = A.mean(axis=0), A.std(axis=0)
    else:
        lo, hi = A.min(axis=0), A.max(axis=0)
        shift, scale = (hi + lo) / 2, (hi - lo) / 2
    return shift, np.where(scale > 1e-12 * np.maximum(1.0, np.abs(shift)), scale, 1.0)


def _build(cfg, n_in: int, n_out: int, activations: list[str]):
    import torch
    from torch import nn

    acts = {"relu": nn.ReLU, "tanh": nn.Tanh, "sigmoid": nn.Sigmoid, "softplus": nn.Softplus, "silu": nn.SiLU,
            "gelu": lambda: nn.GELU(approximate="none"), "leaky_relu": lambda: nn.LeakyReLU(0.01),
            "linear": nn.Identity}
    sizes = [n_in, *cfg.layers, n_out]
    layers: list = []
    linears = []
    for k in range(len(sizes) - 1):
        lin = nn.Linear(sizes[k], sizes[k + 1], dtype=torch.float64)
        linears.append(lin)
        layers.append(lin)
        if k < len(activations):
            layers.append(acts[activations[k]]())
    for k, lin in enumerate(linears):
        _init(lin, cfg.init, activations[k] if k < len(activations) else "linear")
    return nn.Sequential(*layers), linears


def _init(lin, how: str, act: str) -> None:
    from torch import nn

    if how == "default":
        return
    gain_name = {"relu": "relu", "leaky_relu": "leaky_relu", "tanh": "tanh", "sigmoid": "sigmoid"}.get(act, "linear")
    gain = nn.init.calculate_gain(gain_name, 0.01) if gain_name == "leaky_relu" else nn.init.calculate_gain(gain_name)
    if how == "xavier_uniform":
        nn.init.xavier_uniform_(lin.weight, gain=gain)
    elif how == "xavier_normal":
        nn.init.xavier_normal_(lin.weight, gain=gain)
    elif how == "orthogonal":
        nn.init.orthogonal_(lin.weight, gain=gain)
    else:
        kaiming = nn.init.kaiming_uniform_ if how == "kaiming_uniform" else nn.init.kaiming_normal_
        kaiming(lin.weight, a=0.01 if act == "leaky_relu" else 0.0,
                nonlinearity="leaky_relu" if act in ("relu", "leaky_relu") else "linear")
    nn.init.zeros_(lin.bias)


def _optimizer(cfg, params):
    import torch

    lr = cfg.lr if cfg.lr is not None else DEFAULT_LR[cfg.optimizer]
    if cfg.optimizer == "adam":
        return torch.optim.Adam(params, lr=lr, weight_decay=cfg.weight_decay)
    if cfg.optimizer == "adamw":
        return torch.optim.AdamW(params, lr=lr, weight_decay=cfg.weight_decay)
    if cfg.optimizer == "sgd":
        return torch.optim.SGD(params, lr=lr, momentum=0.9, weight_decay=cfg.weight_decay)
    return torch.optim.LBFGS(params, lr=lr, max_iter=20, line_search_fn="strong_wolfe")


def train_network(cfg, X: np.ndarray, Y: np.ndarray, Xv: np.ndarray | None = None, Yv: np.ndarray | None = None,
                  on_epoch: Callable[[int, float, float | None], None] | None = None) -> tuple[Network, History]:
    """The network of ``cfg`` (a spec's ann section) trained on (X, Y), validated on (Xv, Yv) if given; the
    weights kept are those of the epoch with the lowest validation loss (training loss without validation).
    With ``cfg.restarts`` = k the training runs k more times, from seeds seed + 1, ..., seed + k (other initial
    weights and batch orders), and the start with the lowest such loss is kept; ``on_epoch`` counts the epochs
    of all starts in sequence."""
    import torch

    threads, deterministic = torch.get_num_threads(), torch.are_deterministic_algorithms_enabled()
    torch.set_num_threads(1)
    torch.use_deterministic_algorithms(True)
    start = time.perf_counter()
    try:
        kept, scores = None, []
        for r in range(1 + cfg.restarts):
            report = (lambda e, tr, va, shift=r * cfg.epochs: on_epoch(shift + e, tr, va)) if on_epoch else None
            net, hist = _train(cfg, X, Y, Xv, Yv, report, cfg.seed + r)
            hist.restart = r
            scores.append(hist.best_score)
            if kept is None or (np.isfinite(hist.best_score) and not hist.best_score >= kept[1].best_score):
                kept = (net, hist)
        kept[1].scores, kept[1].seconds = scores, time.perf_counter() - start
        return kept
    finally:
        torch.set_num_threads(threads)
        torch.use_deterministic_algorithms(deterministic)


def _train(cfg, X, Y, Xv, Yv, on_epoch, seed: int):  # long: one training loop, read best in one place
    import torch

    start = time.perf_counter()
    acts = cfg.activation if isinstance(cfg.activation, list) else [cfg.activation] * len(cfg.layers)
    xs, xc = scalers(X, cfg.scaling)
    ys, yc = scalers(Y, cfg.scaling)
    torch.manual_seed(seed)
    net, linears = _build(cfg, X.shape[1], Y.shape[1], acts)
    gen = torch.Generator().manual_seed(seed)
    tx = torch.from_numpy((X - xs) / xc)
    ty = torch.from_numpy((Y - ys) / yc)
    vx = torch.from_numpy((Xv - xs) / xc) if Xv is not None and len(Xv) else None
    vy = torch.from_numpy((Yv - ys) / yc) if vx is not None else None
    loss_fn = {"mse": torch.nn.MSELoss(), "mae": torch.nn.L1Loss(), "huber": torch.nn.HuberLoss(delta=1.0)}[cfg.loss]
    opt = _optimizer(cfg, net.parameters())
    n = len(tx)
    batch = n if cfg.batch_size is None or cfg.optimizer == "lbfgs" else min(cfg.batch_size, n)
    hist = History()
    best, best_state, since = np.inf, None, 0
    for epoch in range(cfg.epochs):
        net.train()
        order = torch.randperm(n, generator=gen) if batch < n else torch.arange(n)
        for lo in range(0, n, batch):
            idx = order[lo:lo + batch]
            bx, by = tx[idx], ty[idx]

            def closure():
                opt.zero_grad()
                loss = loss_fn(net(bx), by)
                loss.backward()
                return loss

            opt.step(closure)
        net.eval()
        with torch.no_grad():
            train_loss = float(loss_fn(net(tx), ty))
            val_loss = float(loss_fn(net(vx), vy)) if vx is not None else None
        hist.train.append(train_loss)
        if val_loss is not None:
            hist.validation.append(val_loss)
        score = val_loss if val_loss is not None else train_loss
        if score < best:
            best, since, hist.best_epoch = score, 0, epoch
            best_state = [(lin.weight.detach().numpy().copy(), lin.bias.detach().numpy().copy()) for lin in linears]
        else:
            since += 1
        if on_epoch is not None:
            on_epoch(epoch, train_loss, val_loss)
        if not np.isfinite(train_loss):
            break
        if cfg.patience is not None and since >= cfg.patience:
            hist.stopped_early = True
            break
    hist.seconds, hist.best_score = time.perf_counter() - start, best
    if best_state is None:  # the loss was never finite
        best_state = [(lin.weight.detach().numpy().copy(), lin.bias.detach().numpy().copy()) for lin in linears]
    return Network([w for w, _ in best_state], [b for _, b in best_state], acts, xs, xc, ys, yc), hist
