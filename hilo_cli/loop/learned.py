"""The learned components of a problem, assembled: the plant (simulation.plant, inline or another spec file),
each component's data (from its file at load; simulated with the plant when training), the checks that
`hilo validate` runs, and training or reuse (learning/). The problem is then rebuilt with the trained
components in place of their stand-ins (loop/problem.py)."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from hilo_cli.errors import SpecError, SpecErrors, dotted
from hilo_cli.lang.functions import BUILTINS
from hilo_cli.learning.components import Trained, check_kernels, reuse, trainable
from hilo_cli.learning.data import Dataset, derive, from_table, pick
from hilo_cli.learning.training import ComponentData, split, train
from hilo_cli.load.data_files import DataFiles, resolve
from hilo_cli.load.source_map import RebasedMap, SourceMap
from hilo_cli.model.build import build_model
from hilo_cli.model.dynamic_model import DynamicModel
from hilo_cli.spec.learning import MAX_GP_POINTS, MAX_SAMPLES


def spec_file_model(name: str, base_dir: Path, smap: SourceMap, where: tuple) -> DynamicModel:
    """The model section of another spec file in the same folder (errors located in that file)."""
    from hilo_cli.load.yaml_reader import load_bytes
    from hilo_cli.spec import parse_spec
    from hilo_cli.spec.files import data_refs

    full = resolve(name, base_dir, smap, where)
    data, smap2, _ = load_bytes(full)
    spec2 = parse_spec(data, smap2)
    files2 = DataFiles.read(data_refs(spec2.model, ("model",)), full.parent, smap2)
    return build_model(spec2.model, smap2, files2, BUILTINS)


def _rebase_errors(e: SpecError, prefix: str) -> SpecError:
    for err in (e.errors if isinstance(e, SpecErrors) else [e]):
        if err.path and (err.path == "model" or err.path.startswith("model.")):
            err.path = prefix + err.path[len("model"):]
    return e


def plant_model(spec, smap: SourceMap, base_dir: Path, files: DataFiles, model: DynamicModel) -> DynamicModel:
    """The simulated truth: simulation.plant when given (checked against the model), else the model."""
    plant = spec.simulation.plant
    if plant is None:
        return model
    where = ("simulation", "plant")
    if hasattr(plant, "file"):
        truth = spec_file_model(plant.file, base_dir, smap, where + ("file",))
    else:
        try:
            truth = build_model(plant, RebasedMap(smap, "model", where), files, BUILTINS)
        except SpecError as e:
            raise _rebase_errors(e, "simulation.plant") from None
    for what in ("states", "inputs", "algebraic"):
        if getattr(truth, what) != getattr(model, what):
            raise SpecError(f"the plant's {what} ({', '.join(getattr(truth, what)) or 'none'}) are not the model's "
                            f"({', '.join(getattr(model, what)) or 'none'}), by name and in order",
                            smap.locate(where), dotted(where), hint="the plant and the model share their variables")
    return truth


def generated_columns(model: DynamicModel) -> list[str]:
    cols = ["t", *model.states, *model.inputs, *model.algebraic, *(f"{s}_next" for s in model.states)]
    if model.time == "continuous":
        cols += [f"d{s}_dt" for s in model.states]
    return cols + list(model.outputs)


def source_model(problem, name: str, comp) -> DynamicModel:
    """The model that generates a component's data: the plant, or the model of another spec file."""
    where = ("learned", name, "generate", "model")
    if comp.generate.model != "plant":
        return spec_file_model(comp.generate.model, problem.path.parent, problem.smap, where)
    if problem.plant_model is problem.model and problem.model_uses_learned:
        used = ", ".join(sorted(problem.model_uses_learned))
        raise SpecError(f"the plant is the spec's model, which calls {used}: it cannot generate their data",
                        problem.smap.locate(where), dotted(where),
                        hint="give the truth as simulation.plant, or name a spec file here")
    return problem.plant_model


def check_learned(problem) -> dict[str, Dataset]:
    """What validate checks of the components: kernels, columns, sizes; the datasets read from files."""
    out = {}
    for name, comp in trainable(problem.spec.learned).items():  # a network from ONNX has no data
        path = ("learned", name)
        if comp.type == "gp":
            check_kernels(name, comp, problem.smap)
        if comp.data is not None:
            ds = from_table(problem.files.table(path + ("data",)), comp.data, problem.smap, path + ("data",))
            out[name] = ds
            rows = ds.rows
        elif comp.teacher is not None:
            from hilo_cli.loop.teacher import planned_samples, sample_states, teacher_columns

            tm = problem.teachers[name].model if name in problem.teachers else problem.model
            ds = Dataset({c: np.zeros(2) for c in teacher_columns(tm)}, f"the teacher's samples for '{name}'")
            where = path + ("teacher", "samples")
            rows = planned_samples(comp.teacher.samples, len(sample_states(comp.teacher.samples, tm, problem.smap,
                                                                             where)))
            if comp.type == "ann" and not isinstance(comp.validation, float):
                vpath = path + ("validation",)
                raise SpecError("a component trained on a teacher validates on a share of its samples, not a file",
                                problem.smap.locate(vpath), dotted(vpath), hint="give validation as a fraction")
            if rows > MAX_SAMPLES:
                raise SpecError(f"the samples plan asks the teacher {rows:,} times; at most {MAX_SAMPLES:,}",
                                problem.smap.locate(where), dotted(where), hint="fewer states or steps")
        else:
            model = source_model(problem, name, comp)
            cols = {c: np.zeros(2) for c in generated_columns(model)}
            ds = derive(Dataset(cols, f"the data generated for '{name}'"), comp.generate.columns, problem.smap,
                        path + ("generate", "columns"))
            rows = -(-comp.generate.steps // comp.generate.every)
            names = generated_columns(model)
            clash = sorted({c for c in names if names.count(c) > 1})
            if clash:
                where = path + ("generate",)
                raise SpecError(f"the generated data would have two columns '{clash[0]}' (a state, input or "
                                "output named like a generated column: <state>_next, d<state>_dt)",
                                problem.smap.locate(where), dotted(where), hint="rename that variable")
            if rows < 2:
                where = path + ("generate", "every")
                raise SpecError(f"{comp.generate.steps} steps, every {comp.generate.every}th kept, leave {rows} "
                                "row; at least 2 are needed", problem.smap.locate(where), dotted(where))
        pick(ds, comp.inputs, problem.smap, path + ("inputs",))
        pick(ds, comp.outputs, problem.smap, path + ("outputs",))
        if comp.type == "gp" and rows > MAX_GP_POINTS:
            where = path + ("data" if comp.data is not None else "generate",)
            raise SpecError(f"a GP is fitted on at most {MAX_GP_POINTS} points, this data has {rows}",
                            problem.smap.locate(where), dotted(where), hint="keep fewer rows with every: n")
    return out


def component_data(problem, name: str, comp) -> ComponentData:
    """The data to train on, simulated now when it is generated."""
    from hilo_cli.learning.generate import generate

    path = ("learned", name)
    if comp.data is not None:
        ds, generated = problem.datasets[name], None
    else:
        model = source_model(problem, name, comp)
        p = problem.plant_p if comp.generate.model == "plant" and problem.plant_p is not None else None
        ds = generate(comp.generate, model, name, problem.smap, path + ("generate",), p)
        generated = ds.columns
    X, Y = pick(ds, comp.inputs, problem.smap, path + ("inputs",)), pick(ds, comp.outputs, problem.smap,
                                                                        path + ("outputs",))
    if comp.type == "gp":
        return ComponentData(X, Y, X[:0], Y[:0], ds.origin, generated)
    if isinstance(comp.validation, float):
        return ComponentData(*split(X, Y, comp.validation, comp.seed), ds.origin, generated)
    vpath = path + ("validation",)
    source = comp.data if comp.data is not None else comp.generate
    vds = derive(Dataset({k: np.asarray(v, float) for k, v in problem.files.table(vpath).items()},
                         comp.validation.file), source.columns, problem.smap, vpath)
    return ComponentData(X, Y, pick(vds, comp.inputs, problem.smap, path + ("inputs",)),
                         pick(vds, comp.outputs, problem.smap, path + ("outputs",)), ds.origin, generated)


def prepare(problem, previous: Path | None, on_event: Callable[[str, str, dict], None] | None = None,
            retrain: bool = False) -> dict[str, Trained]:
    """Every component of the problem, trained or reused from ``previous`` (a results folder hilo wrote
    earlier: <previous>/learning/<name>/). ``on_event(name, what, info)`` reports progress: 'reuse',
    'train' (info: why), 'epoch' (info: epoch, train, validation), 'done'. Components trained on a teacher
    come last (the teacher's model may call the others); their reuse is decided before the teacher is asked,
    by a fingerprint of everything the samples follow from (loop/teacher.py)."""
    from hilo_cli.loop.teacher import reuse_taught, taught_data

    trained: dict[str, Trained] = {}
    order = sorted(trainable(problem.spec.learned).items(), key=lambda item: item[1].teacher is not None)
    for name, comp in order:
        folder = previous / "learning" / name if previous else None
        if comp.teacher is not None:
            got, why, fp = reuse_taught(problem, name, comp, folder, trained, retrain)
            data = None if got is not None else taught_data(problem, name, comp, trained)
        else:
            data = component_data(problem, name, comp)
            fp = data.fingerprint(comp)
            got, why = (None, "--retrain") if retrain else reuse(name, comp, folder, fp)
            if got is not None:
                X, Y = (data.Xv, data.Yv) if len(data.Xv) else (data.X, data.Y)
                got.parity = (Y, np.array(got.functions[name].map(len(X))(X.T)).T.reshape(Y.shape))
                got.generated = data.generated
        if got is not None:
            trained[name] = got
            if on_event:
                on_event(name, "reuse", {})
            continue
        if on_event:
            epochs = comp.epochs * (1 + comp.restarts) if comp.type == "ann" else None
            on_event(name, "train", {"why": why, "epochs": epochs})
        epoch = (lambda e, tr, va, n=name: on_event(n, "epoch", {"epoch": e, "train": tr, "validation": va})) \
            if on_event else None
        trained[name] = train(name, comp, data, why, epoch)
        trained[name].card["fingerprint"] = fp
        if on_event:
            on_event(name, "done", {"seconds": trained[name].card.get("seconds")})
    return trained
