"""A CasADi function called through its buffer interface, for the estimators' per-sample calls."""

from __future__ import annotations

import casadi as ca
import numpy as np


class Buffered:
    """A CasADi function called through its buffer interface: arguments and results live in numpy arrays set
    once, so a call costs microseconds, not the tens of a call with conversions."""

    def __init__(self, fn: ca.Function):
        self.args = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        self.res = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
        self._shapes = [fn.size_out(i) for i in range(fn.n_out())]
        self._fn = fn
        self._buf, self._trigger = fn.buffer()
        for i, a in enumerate(self.args):
            self._buf.set_arg(i, memoryview(a))
        for i, r in enumerate(self.res):
            self._buf.set_res(i, memoryview(r))

    def __call__(self, *args) -> list[np.ndarray]:
        """Writes the arguments given (None keeps the one set before), calls, and returns copies of the results
        in their shapes (column vectors flattened: a 1 x 1 matrix too, which the caller reshapes)."""
        for a, v in zip(self.args, args):
            if v is not None:
                a[:] = np.ravel(v, order="F")
        self._trigger()
        return [r.copy() if shape[1] == 1 else r.reshape(shape, order="F").copy()
                for r, shape in zip(self.res, self._shapes)]
