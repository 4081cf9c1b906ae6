"""Labels of the entries of a stacked vector (the NLP's variables or constraints): for slicing, bounds, and
the warm-start shift by one stage."""

from __future__ import annotations

import numpy as np


class Layout:
    """Labels of the entries of a stacked vector, for slicing and for the warm-start shift."""

    def __init__(self):
        self.labels: list[tuple] = []
        self.parts: list = []
        self.lb: list = []
        self.ub: list = []

    def add(self, expr, k: int, name: str, lb, ub) -> np.ndarray:
        start = len(self.labels)
        n = expr.shape[0]
        self.labels.extend((k, name, j) for j in range(n))
        self.parts.append(expr)
        self.lb.append(np.broadcast_to(np.asarray(lb, float), (n,)))
        self.ub.append(np.broadcast_to(np.asarray(ub, float), (n,)))
        return np.arange(start, start + n)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        if not self.lb:
            return np.zeros(0), np.zeros(0)
        return np.concatenate(self.lb), np.concatenate(self.ub)

    def shift_map(self) -> np.ndarray:
        """For each entry the index of the entry one stage later with the same name, else itself."""
        index = {lab: i for i, lab in enumerate(self.labels)}
        return np.array([index.get((k + 1, name, j), i) for i, (k, name, j) in enumerate(self.labels)], dtype=int)
