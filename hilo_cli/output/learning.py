"""Writers of the learned components: learning/<name>/ in a results folder holds weights.npz and card.json
(the artefact that a later run reuses), data.csv (generated training data), loss.png (a network's losses
per epoch) and parity.png (predicted against true outputs on the validation data, or the training data
where none was held out)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hilo_cli.learning import artefacts


def _csv(columns: dict[str, np.ndarray]) -> str:
    names = list(columns)
    rows = np.column_stack([columns[n] for n in names])
    return ",".join(names) + "\n" + "\n".join(",".join(repr(float(v)) for v in r) for r in rows) + "\n"


def _loss_plot(card: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    losses = card.get("losses", {})
    for key, style in (("train", "-"), ("validation", "--")):
        if losses.get(key):
            ax.semilogy(np.arange(1, len(losses[key]) + 1), losses[key], style, label=key)
    ax.axvline(card.get("best_epoch", 0) + 1, color="0.6", lw=0.8, label="weights kept")
    ax.set_xlabel("epoch")
    ax.set_ylabel(f"{card['settings'].get('loss', 'mse')} (scaled outputs)")
    ax.set_title(f"{card['component']}: training")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _parity_plot(name: str, outputs: list[str], true: np.ndarray, pred: np.ndarray, on: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(outputs)
    fig, axes = plt.subplots(1, n, figsize=(3.6 * n, 3.4), squeeze=False)
    for i, ax in enumerate(axes[0]):
        lo, hi = float(min(true[:, i].min(), pred[:, i].min())), float(max(true[:, i].max(), pred[:, i].max()))
        ax.plot([lo, hi], [lo, hi], color="0.6", lw=0.8)
        ax.plot(true[:, i], pred[:, i], ".", ms=3)
        ax.set_xlabel(f"{outputs[i]} (data)".replace("$", r"\$"))
        ax.set_ylabel("predicted")
    fig.suptitle(f"{name}: {on} data".replace("$", r"\$"))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_learning(folder: Path, problem, trained: dict, plots: bool = True) -> dict:
    """Writes learning/<name>/ for every trained component into the results folder ``folder``; returns the
    summary.json entries. A plot that fails is reported, never costs the artefacts."""
    out = {}
    for name, t in trained.items():
        d = folder / "learning" / name
        artefacts.write(d, t.arrays, t.card)
        if t.generated is not None:
            (d / "data.csv").write_text(_csv(t.generated), encoding="utf-8")
        entry = {"type": t.kind, "reused": t.reused, "trained_because": None if t.reused else t.why,
                 **{k: t.card.get(k) for k in ("rmse", "rmse_on", "seconds", "epochs_run", "best_epoch",
                                               "stopped_early", "fingerprint") if k in t.card}}
        if plots:
            try:
                if t.kind == "ann":
                    _loss_plot(t.card, d / "loss.png")
                if t.parity is not None:
                    _parity_plot(name, list(problem.spec.learned[name].outputs), *t.parity, t.card.get("rmse_on", ""),
                                 d / "parity.png")
            except Exception as e:  # noqa: BLE001 - a figure never costs the artefacts
                entry["plot_error"] = f"{type(e).__name__}: {str(e)[:200]}"
        out[name] = entry
    return out
