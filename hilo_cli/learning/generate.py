"""Training data made by simulation: a model driven by a seeded excitation (random steps, PRBS, a chirp or
uniform noise within each input's range), sampled at its dt, with optional measurement noise.

Columns: t, the states x_k, the inputs u_k applied from t_k, <state>_next (x_{k+1}), d<state>_dt (the
right-hand side f(t_k, x_k, u_k) of a continuous model: what an accelerometer-like sensor would read), and
the model's outputs, followed by the derived columns of the spec."""

from __future__ import annotations

import numpy as np

from hilo_cli.errors import HiloError, SpecError, dotted, suggest
from hilo_cli.learning.data import Dataset, derive
from hilo_cli.load.source_map import SourceMap
from hilo_cli.model.dynamic_model import DynamicModel
from hilo_cli.model.plant import Plant


class GenerationError(HiloError):
    """The simulation that generates training data failed (exit 1: a run failure, not a spec error)."""


def input_ranges(exc, model: DynamicModel, smap: SourceMap, path: tuple) -> np.ndarray:
    """(nu x 2) [low, high] of each input: the excitation's own, else the model's bounds."""
    for name, rng in exc.inputs.items():
        where = path + ("inputs", name)
        if name not in model.inputs:
            raise SpecError(f"'{name}' is not an input of the model", smap.locate(where, key=True), dotted(where),
                            hint=suggest(name, model.inputs) or f"inputs: {', '.join(model.inputs)}")
        if len(rng) != 2 or not all(np.isfinite(rng)) or rng[0] > rng[1]:
            raise SpecError(f"the range of '{name}' is [low, high] with low <= high, got {rng}", smap.locate(where),
                            dotted(where))
    lb, ub = model.bounds["u"]
    out = np.zeros((model.nu, 2))
    for i, name in enumerate(model.inputs):
        lo, hi = exc.inputs.get(name, (lb[i], ub[i]))
        if not (np.isfinite(lo) and np.isfinite(hi)):
            raise SpecError(f"the input '{name}' has no finite min and max to excite it within",
                            smap.locate(path), dotted(path), hint=f"give its range: inputs: {{{name}: [low, high]}}")
        out[i] = lo, hi
    return out


def excitation(exc, ranges: np.ndarray, steps: int, dt: float, rng: np.random.Generator) -> np.ndarray:
    """The (steps x nu) inputs of the excitation."""
    nu = len(ranges)
    lo, hi = ranges[:, 0], ranges[:, 1]
    hold = max(1, int(round(exc.hold / dt)))
    segments = -(-steps // hold)
    if exc.signal == "steps":
        levels = lo + (hi - lo) * rng.random((segments, nu))
        return np.repeat(levels, hold, axis=0)[:steps]
    if exc.signal == "prbs":
        bits = rng.integers(0, 2, size=(segments, nu))
        return np.repeat(np.where(bits == 1, hi, lo), hold, axis=0)[:steps]
    if exc.signal == "uniform":
        return lo + (hi - lo) * rng.random((steps, nu))
    t = np.arange(steps) * dt
    span = max(t[-1], dt)
    phase = 2 * np.pi * (exc.f0 * t + (exc.f1 - exc.f0) * t ** 2 / (2 * span))
    offsets = rng.uniform(0, 2 * np.pi, size=nu)
    return (lo + hi) / 2 + (hi - lo) / 2 * np.sin(phase[:, None] + offsets[None, :])


def _simulate(model: DynamicModel, x0: np.ndarray, U: np.ndarray, name: str,
              p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    plant = Plant(model, p_values=p)
    X, x = [x0], x0
    if model.nz:
        plant.consistent_z(x, U[0], 0.0)
    Z = [plant.z.copy()]
    for k, u in enumerate(U):
        try:
            x = plant.step(x, u, k * model.dt)
        except RuntimeError as e:
            raise GenerationError(f"the simulation that generates the data of '{name}' failed in step {k}: "
                                  f"{str(e).strip().splitlines()[-1][:200]}") from None
        if not np.all(np.isfinite(x)):
            raise GenerationError(f"the simulation that generates the data of '{name}' is not finite after step "
                                  f"{k}: make the excitation gentler or the run shorter")
        X.append(x)
        Z.append(plant.z.copy())
    return np.array(X), np.array(Z).reshape(len(Z), model.nz)


def generate(gen, model: DynamicModel, name: str, smap: SourceMap, path: tuple,
             p_values: np.ndarray | None = None) -> Dataset:
    """The dataset of a `generate:` section (at ``path``) simulated with ``model`` (and its parameters
    ``p_values``: the plant's, where simulation.parameters changes them)."""
    p = model.p_values if p_values is None else np.asarray(p_values, dtype=float)
    x0 = model.x0.copy()
    for s, v in gen.x0.items():
        if s not in model.states:
            where = path + ("x0", s)
            raise SpecError(f"'{s}' is not a state of the model", smap.locate(where, key=True), dotted(where),
                            hint=suggest(s, model.states))
        x0[model.states.index(s)] = v
    rng = np.random.default_rng(gen.seed)
    U = excitation(gen.excitation, input_ranges(gen.excitation, model, smap, path + ("excitation",)), gen.steps,
                   model.dt, rng)
    X, Z = _simulate(model, x0, U, name, p)
    t = np.arange(gen.steps) * model.dt
    fn = model.function()
    cols: dict[str, np.ndarray] = {"t": t}
    cols.update({s: X[:-1, i] for i, s in enumerate(model.states)})
    cols.update({u: U[:, i] for i, u in enumerate(model.inputs)})
    cols.update({a: Z[:-1, i] for i, a in enumerate(model.algebraic)})
    cols.update({f"{s}_next": X[1:, i] for i, s in enumerate(model.states)})
    F = fn.map(gen.steps)(t, X[:-1].T, Z[:-1].T, U.T, np.tile(p, (gen.steps, 1)).T)
    f = np.array(F[0]).reshape(model.nx, gen.steps)
    h = np.array(F[2]).reshape(len(model.outputs), gen.steps)
    if model.time == "continuous":
        cols.update({f"d{s}_dt": f[i] for i, s in enumerate(model.states)})
    cols.update({o: h[i] for i, o in enumerate(model.outputs) if o not in cols})
    for col, std in gen.noise.items():
        where = path + ("noise", col)
        if col not in cols:
            raise SpecError(f"no column '{col}' in the generated data (it has {', '.join(cols)})",
                            smap.locate(where, key=True), dotted(where), hint=suggest(col, list(cols)))
        if std < 0:
            raise SpecError(f"a noise standard deviation is >= 0, got {std}", smap.locate(where), dotted(where))
        cols[col] = cols[col] + std * rng.standard_normal(gen.steps)
    cols = {k: v[::gen.every] for k, v in cols.items()}
    return derive(Dataset(cols, f"the data generated for '{name}'"), gen.columns, smap, path + ("columns",))
