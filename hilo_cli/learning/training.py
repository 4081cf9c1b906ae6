"""Training one component from its data: the network (learning/train_ann.py, torch) or the GPs
(learning/gp.py, scikit-learn), its card, and the predictions for the parity plot."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from hilo_cli.learning import artefacts
from hilo_cli.learning.components import Trained, TrainingError, ann_functions, gp_functions, settings


@dataclass
class ComponentData:
    """Inputs and outputs to train on and to validate on (Xv may have no rows), where they came from, and
    the generated columns when the data was simulated (written to data.csv)."""

    X: np.ndarray
    Y: np.ndarray
    Xv: np.ndarray
    Yv: np.ndarray
    origin: str
    generated: dict[str, np.ndarray] | None = None

    def fingerprint(self, comp) -> str:
        return artefacts.fingerprint(comp.type, settings(comp), self.X, self.Y, self.Xv, self.Yv)


def split(X: np.ndarray, Y: np.ndarray, fraction: float, seed: int):
    """A seeded random split: (X, Y, Xv, Yv) with round(fraction * rows) rows held out for validation, and at
    least one row left to train on."""
    n_val = min(int(round(fraction * len(X))), len(X) - 1)
    if n_val == 0:
        return X, Y, X[:0], Y[:0]
    order = np.random.default_rng(seed).permutation(len(X))
    val, train = np.sort(order[:n_val]), np.sort(order[n_val:])
    return X[train], Y[train], X[val], Y[val]


def _rmse(Y: np.ndarray, P: np.ndarray, names: list[str]) -> dict[str, float]:
    return {n: float(np.sqrt(np.mean((Y[:, i] - P[:, i]) ** 2))) for i, n in enumerate(names)}


def train(name: str, comp, data: ComponentData, why: str,
          on_epoch: Callable[[int, float, float | None], None] | None = None) -> Trained:
    """The component trained on ``data``; TrainingError when the result is unusable."""
    card = {"component": name, "type": comp.type, "settings": settings(comp), "fingerprint": data.fingerprint(comp),
            "data": {"origin": data.origin, "rows": len(data.X), "validation_rows": len(data.Xv)}}
    check_X, check_Y = (data.Xv, data.Yv) if len(data.Xv) else (data.X, data.Y)
    if comp.type == "ann":
        from hilo_cli.learning.train_ann import train_network

        net, hist = train_network(comp, data.X, data.Y, data.Xv if len(data.Xv) else None,
                                  data.Yv if len(data.Xv) else None, on_epoch)
        if not hist.train or not np.isfinite(min(hist.train)):
            raise TrainingError(f"training '{name}' gave a loss that is not finite: lower lr, or scale the data")
        arrays, functions, pred = net.to_arrays(), ann_functions(name, net), net.numpy(check_X)
        card.update(losses={"train": hist.train, "validation": hist.validation}, best_epoch=hist.best_epoch,
                    epochs_run=len(hist.train), stopped_early=hist.stopped_early, seconds=hist.seconds,
                    restart_kept=hist.restart, restart_scores=hist.scores)
    else:
        from hilo_cli.learning.gp import fit_gp, predict_numpy, to_arrays

        start = time.perf_counter()
        kernels = [comp.kernel if isinstance(comp.kernel, str) else comp.kernel[o] for o in comp.outputs]
        try:
            outputs = fit_gp(data.X, data.Y, kernels, mean=comp.mean, noise=comp.noise, normalize=comp.normalize,
                             restarts=comp.restarts, seed=comp.seed)
        except (ValueError, np.linalg.LinAlgError) as e:  # a kernel matrix that is not positive definite
            why = str(e).splitlines()[0].split(" ((")[0][:200]
            raise TrainingError(f"fitting '{name}' failed: {why} (repeated or very close inputs need noise: raise "
                                "noise or add a white kernel term)") from None
        arrays, functions = to_arrays(outputs), gp_functions(name, outputs)
        pred = predict_numpy(outputs, check_X)[0]
        card.update(seconds=time.perf_counter() - start,
                    hyperparameters={o: out.values.tolist() for o, out in zip(comp.outputs, outputs)},
                    log_marginal_likelihood={o: out.log_marginal_likelihood for o, out in zip(comp.outputs, outputs)})
    card.update(rmse=_rmse(check_Y, pred, comp.outputs), rmse_on="validation" if len(data.Xv) else "training",
                versions=artefacts.versions())
    bad = [k for k, a in arrays.items() if a.dtype.kind == "f" and not np.all(np.isfinite(a))]
    if bad or not all(np.isfinite(v) for v in card["rmse"].values()):
        what = f"'{bad[0]}' holds values that are not finite" if bad else "its error is not finite"
        raise TrainingError(f"training '{name}' gave a component that cannot be used: {what} (data of magnitude "
                            f"{np.nanmax(np.abs(data.Y)) if data.Y.size else 0:.3g}; scale the data or change "
                            "the settings)")
    return Trained(name, comp.type, functions, arrays, card, reused=False, why=why, parity=(check_Y, pred),
                   generated=data.generated)
