"""Builder: where a warm-started NLP of ocp/transcription.py starts, from the previous sample's solution.

Each variable and multiplier takes the value of its namesake one stage later (``Layout.shift_map``); the last
stage keeps its own. Two refinements:

- The tail. With an explicit step (rk4, Euler, a discrete model) and multiple shooting, x_N is not kept but
  simulated from the shifted x_{N-1} and u_{N-1}, so that the start meets every gap but the first (the kept x_N
  leaves the last gap open by a whole interval). On the bike path following (N 20, rk4) the compiled SQP's
  iterations over the first 120 samples fell from 4.2 to 3.1 a step with it.
- The path variable (ocp/path_following.py). Once the previous plan reaches ``path.end``, the path variable's
  values are held where they were instead of shifted (``hold_path_variable``): near the end the NLP has two
  local minima, and the shifted start keeps the closed loop in the worse one (bike, N 20: 0.18 m from the
  path against 0.011 m). Before that the NLP has one minimum and both starts reach it (the same closed loop,
  states within 1e-7, on the bike for the first 124 samples), but the held start, one stage behind the shifted
  states, costs its SQP twice the iterations (6.3 against 3.1 a step). The tail still simulates all of x_N,
  the held path variable's last value too.

Collocation, single shooting, scenario trees, free sampling times and algebraic states keep the plain shift.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from hilo_cli.ocp.path_following import hold_path_variable
from hilo_cli.ocp.transcription import Transcription


class WarmStart:
    """The shift maps of a transcription's variables and constraints, and the tail.

    ``plant_nx``: the plant's states (those past it are the path variable); ``path_end``: the end of the path,
    or None; ``real_time``: a real-time iteration shifts everything (one QP a sample cannot afford the held
    start's extra iterations)."""

    def __init__(self, tr: Transcription, plant_nx: int, path_end: float | None, real_time: bool):
        labels = tr.w.labels
        self.shifted, self.g_shift = tr.w.shift_map(), tr.g.shift_map()
        self.held = None  # the map with the path variable held, used once the plan reaches path.end
        self._theta_end = None  # the index of the path variable at stage N
        if plant_nx < tr.model.nx and not real_time:
            self.held = hold_path_variable(labels, self.shifted, plant_nx)
            index = {lab: i for i, lab in enumerate(labels)}
            self._theta_end = index.get((tr.N, "x", plant_nx))
        self._end, self._scale = path_end, tr.w_scale
        self.tail = _tail(tr)
        if self.tail is not None:  # called through buffers: no conversion of its arguments
            self._w, self._p = np.zeros(len(labels)), np.zeros(tr.nlp["p"].shape[0])
            self._out = np.zeros(len(labels))
            self._buf, self._trigger = self.tail.buffer()
            for i, a in enumerate((self._w, self._p)):
                self._buf.set_arg(i, memoryview(a))
            self._buf.set_res(0, memoryview(self._out))

    def w_map(self, w_prev: np.ndarray) -> np.ndarray:
        """The map of the variables for a start from ``w_prev``."""
        if self.held is None or self._end is None or self._theta_end is None:
            return self.shifted
        near = w_prev[self._theta_end] * self._scale[self._theta_end] >= self._end
        return self.held if near else self.shifted

    def extend(self, w0: np.ndarray, p: np.ndarray) -> None:
        """Replace x_N in the shifted ``w0`` (in place) by the step from its x_{N-1} and u_{N-1} under ``p``."""
        if self.tail is None:
            return
        self._w[:] = w0
        self._p[:] = p
        self._trigger()
        w0[:] = self._out


def _tail(tr: Transcription) -> ca.Function | None:
    """(w, p) -> w with x_N simulated from x_{N-1}, u_{N-1} (clipped to x_N's bounds); None where the
    transcription has no explicit last interval to simulate."""
    m = tr.model
    if tr.colloc or tr.single or tr.tree is not None or tr.free_dt is not None or m.nz or tr.step_function is None:
        return None
    index = {lab: i for i, lab in enumerate(tr.w.labels)}
    N, nx = tr.N, m.nx
    last = [index.get((N, "x", j)) for j in range(nx)]
    before = [index.get((N - 1, "x", j)) for j in range(nx)]
    ku = min(N, tr.Nc) - 1
    inputs = [index.get((ku, "u", j)) for j in range(m.nu)]
    if None in last or None in inputs or (None in before and not (N == 1 and tr.fix_x0)):
        return None
    w, p = ca.MX.sym("w", len(tr.w.labels)), ca.MX.sym("p", tr.nlp["p"].shape[0])
    scale = ca.DM(tr.w_scale)
    x = p[:nx] if None in before else w[before] * scale[before]
    u = w[inputs] * scale[inputs]
    pp, t0 = p[nx:nx + m.np_], p[nx + m.np_]
    xf = tr.step_function(x, ca.DM.zeros(0), u, pp, t0 + (N - 1) * m.dt, m.dt)[0]
    lo, hi = (ca.DM(np.clip(b[last], -1e300, 1e300)) for b in (tr.lbw, tr.ubw))
    out = ca.MX(w)
    out[last] = ca.fmin(ca.fmax(xf / scale[last], lo), hi)
    return ca.Function("warm_tail", [w, p], [out], ["w", "p"], ["w0"])
