"""A teacher's samples: the training data of a learned controller's law. The teacher (a controller of the
spec's model, or of another spec file) is asked at the states of the samples plan: along its own closed loops
on the simulated plant from initial states (listed, random in a box or a grid over it), or once at each state
of a box (random or grid). A solve that fails is dropped and counted (a closed loop stops there: its next
states would follow an input the teacher did not give)."""

from __future__ import annotations

import csv
import hashlib
import itertools
import json
import os
import time

import numpy as np

from hilo_cli.control.base import kind_of
from hilo_cli.errors import SpecError, dotted, rebase
from hilo_cli.learning.data import Dataset
from hilo_cli.model.plant import Plant


def teacher_columns(model) -> list[str]:
    return ["t", *model.states, *model.inputs]


def sample_states(samples, model, smap, where: tuple) -> np.ndarray:
    """The plan's states (initial states of closed loops, or the states to solve at), one per row."""
    for name in list(samples.box) + [n for x in samples.x0 or [] for n in x]:
        if name not in model.states:
            raise SpecError(f"'{name}' is not a state of the model", smap.locate(where), dotted(where),
                            hint=f"states: {', '.join(model.states)}")
    if samples.x0 is not None:
        rows = [model.x0.copy() for _ in samples.x0]
        for row, given in zip(rows, samples.x0):
            for name, v in given.items():
                row[model.states.index(name)] = v
        return np.array(rows)
    boxed = [model.states.index(n) for n in samples.box]
    lo, hi = np.array([samples.box[n][0] for n in samples.box]), np.array([samples.box[n][1] for n in samples.box])
    if samples.random is not None:
        values = lo + (hi - lo) * np.random.default_rng(samples.seed).random((samples.random, len(boxed)))
    else:
        axes = [np.linspace(a, b, samples.grid) for a, b in zip(lo, hi)]
        values = np.array(list(itertools.product(*axes)))
    rows = np.tile(model.x0, (len(values), 1))
    rows[:, boxed] = values
    return rows


def planned_samples(samples, n_states: int) -> int:
    return n_states * (samples.steps if samples.kind == "trajectories" else 1)


def _ask(problem, name: str, comp, starts: np.ndarray) -> tuple[list, int]:
    """The teacher asked at ``starts`` (loops from them, or single solves): the sample rows and the failed
    solves."""
    tp, s = problem.teachers[name], comp.teacher.samples
    kind, m, sim = kind_of(tp.spec.controller), tp.model, problem.spec.simulation
    truth = problem.plant_model if problem.plant_model is not None else problem.model
    plant = Plant(truth, sim.integrator, sim.abstol, sim.reltol, problem.plant_p)
    rows, dropped = [], 0
    try:
        ctrl = kind.from_problem(tp)
    except SpecError as e:
        raise rebase(e, "controller", f"learned.{name}.teacher.controller" if comp.teacher.controller else
                     "controller") from None
    for i, x0 in enumerate(starts):
        if i:  # each loop, each state, starts cold (no warm start, no integrator state), as a run would
            ctrl.reset() if hasattr(ctrl, "reset") else None
            ctrl = ctrl if hasattr(ctrl, "reset") else kind.from_problem(tp)
        if s.kind == "states":
            u, info = ctrl.solve(x0, 0.0)
            ok = info.success and np.all(np.isfinite(u))
            rows += [np.concatenate([[0.0], x0, u])] if ok else []
            dropped += 0 if ok else 1
            continue
        x, t = x0.copy(), 0.0
        for _ in range(s.steps):
            u, info = ctrl.solve(x, t)
            if not (info.success and np.all(np.isfinite(u))):
                dropped += 1
                break
            rows.append(np.concatenate([[t], x, u]))
            try:
                x = plant.step(x, u, t)
            except RuntimeError:
                break
            t += m.dt
            if not np.all(np.isfinite(x)):
                break
    return rows, dropped


def _ask_in_worker(spec, smap, path, sha256: str, name: str, starts: np.ndarray) -> tuple[list, int]:
    """_ask in another process: the problem built again there from its (picklable) spec."""
    from hilo_cli.loop.problem import build_problem

    problem = build_problem(spec, smap, path, sha256)
    return _ask(problem, name, problem.spec.learned[name], starts)


def _workers(problem, comp, n_starts: int) -> int:
    """Processes to ask the teacher in: the plan's workers, or (auto) the machine's cores when there are at least
    8 loops or 200 states; 1 when the teacher's problem needs trained components (they stay in this process) or
    this process may not have children."""
    s = comp.teacher.samples
    if s.workers is not None:
        wanted = s.workers
    else:
        enough = n_starts >= (8 if s.kind == "trajectories" else 200)
        wanted = (os.cpu_count() or 1) if enough else 1
    import multiprocessing

    if problem.trained or multiprocessing.current_process().daemon:  # a daemon (a suite's, a pool's) has no children
        return 1
    return max(1, min(wanted, n_starts))


def sample_teacher(problem, name: str, comp) -> tuple[Dataset, dict]:
    """The teacher's (t, state, input) samples, and what happened: samples, dropped, loops, seconds. Loops and
    states are shared out in order over worker processes; the samples do not depend on how many."""
    s, where = comp.teacher.samples, ("learned", name, "teacher", "samples")
    m = problem.teachers[name].model
    starts = sample_states(s, m, problem.smap, where)
    begun, workers = time.perf_counter(), _workers(problem, comp, len(starts))
    if workers == 1:
        rows, dropped = _ask(problem, name, comp, starts)
    else:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        chunks = np.array_split(starts, workers)
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            parts = list(pool.map(_ask_in_worker, *zip(*[(problem.spec, problem.smap, problem.path, problem.sha256,
                                                          name, c) for c in chunks])))
        rows, dropped = [r for part in parts for r in part[0]], sum(part[1] for part in parts)
    if len(rows) < 2:
        raise SpecError(f"the teacher gave {len(rows)} usable sample{'s' if len(rows) != 1 else ''} "
                        f"({dropped} solves failed); at least 2 are needed", problem.smap.locate(where),
                        dotted(where), hint="sample where the teacher's problem is feasible")
    table = np.array(rows)
    cols = {c: table[:, i] for i, c in enumerate(teacher_columns(m))}
    info = {"samples": len(rows), "dropped": dropped, "starts": len(starts), "kind": s.kind, "workers": workers,
            "seconds": time.perf_counter() - begun}
    origin = f"the teacher's {len(rows)} samples ({s.kind}, {len(starts)} start(s), {dropped} failed solves dropped)"
    return Dataset(cols, origin), info


def _with_trained(problem, trained: dict):
    """The problem rebuilt with the components trained so far: its plant and its teachers' models then call
    them, not their stand-ins."""
    from hilo_cli.loop.problem import build_problem

    if not trained:
        return problem
    return build_problem(problem.spec, problem.smap, problem.path, problem.sha256, trained=trained)


def taught_fingerprint(problem, name: str, comp, trained: dict) -> str:
    """What a teacher's samples follow from: the component's settings (teacher and plan among them), the
    model, the simulation (plant, integrator, parameters), a teacher file's bytes and the components trained
    before it."""
    from hilo_cli.learning import artefacts
    from hilo_cli.learning.components import settings

    spec = problem.spec
    context = {"model": json.loads(spec.model.model_dump_json()),
               "simulation": json.loads(spec.simulation.model_dump_json()),
               "trained": {n: t.card.get("fingerprint") for n, t in sorted(trained.items())}}
    if comp.teacher.file is not None:
        context["teacher_file"] = hashlib.sha256((problem.path.parent / comp.teacher.file).read_bytes()).hexdigest()
    component = settings(comp)
    component["teacher"]["samples"].pop("workers", None)  # how many processes ask does not change the samples
    return artefacts.fingerprint(comp.type, {"component": component, "teacher_context": context})


def _previous_data(folder) -> dict | None:
    try:
        with open(folder / "data.csv", newline="") as f:
            rows = list(csv.reader(f))
        return {c: np.array([float(r[i]) for r in rows[1:]]) for i, c in enumerate(rows[0])}
    except (OSError, ValueError, IndexError):
        return None


def reuse_taught(problem, name: str, comp, folder, trained: dict, retrain: bool):
    """(Trained or None, why, fingerprint) for a component trained on a teacher, without asking the teacher:
    its samples are read back from the artefact's data.csv (for the parity plot and to be written again)."""
    from hilo_cli.learning.components import reuse

    fp = taught_fingerprint(problem, name, comp, trained)
    got, why = (None, "--retrain") if retrain else reuse(name, comp, folder, fp)
    if got is not None:
        cols = _previous_data(folder)
        if cols is not None and all(c in cols for c in [*comp.inputs, *comp.outputs]):
            X = np.column_stack([cols[c] for c in comp.inputs])
            Y = np.column_stack([cols[c] for c in comp.outputs])
            got.parity = (Y, np.array(got.functions[name].map(len(X))(X.T)).T.reshape(Y.shape))
            got.generated = cols
    return got, why, fp


def taught_data(problem, name: str, comp, trained: dict):
    """The teacher asked now: the component's training data (split as its validation fraction says)."""
    from hilo_cli.learning.data import pick
    from hilo_cli.learning.training import ComponentData, split

    p = _with_trained(problem, trained)
    ds, _ = sample_teacher(p, name, comp)
    path = ("learned", name)
    X, Y = pick(ds, comp.inputs, p.smap, path + ("inputs",)), pick(ds, comp.outputs, p.smap, path + ("outputs",))
    if comp.type == "gp":
        return ComponentData(X, Y, X[:0], Y[:0], ds.origin, ds.columns)
    return ComponentData(*split(X, Y, comp.validation, comp.seed), ds.origin, ds.columns)
