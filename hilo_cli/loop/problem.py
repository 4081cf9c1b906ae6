"""The front half of the pipeline as one call: file -> loader -> spec -> data files -> builders. What a spec
can get wrong before anything runs is found here or by check_problem (both `hilo validate` and `hilo run` go
through them, so they refuse the same specs with the same messages); what only shows while running (a solver
or the plant failing) is a failed run."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hilo_cli.control.base import check_controller, kind_of
from hilo_cli.lang.functions import BUILTINS, FunctionTable
from hilo_cli.load.data_files import DataFiles
from hilo_cli.load.overrides import apply_overrides
from hilo_cli.load.source_map import SourceMap
from hilo_cli.load.yaml_reader import load_bytes
from hilo_cli.loop.limits import check_sizes
from hilo_cli.model.build import build_model
from hilo_cli.model.dynamic_model import DynamicModel
from hilo_cli.model.plant import check_simulation
from hilo_cli.ocp.objective import ControlObjective
from hilo_cli.spec import Spec, parse_spec
from hilo_cli.spec.files import data_refs


@dataclass
class Problem:
    path: Path
    spec: Spec
    smap: SourceMap
    model: DynamicModel  # the plant's model
    objective: ControlObjective | None  # NMPC's costs and constraints
    sha256: str  # of the spec file's bytes and the overrides
    controller_model: DynamicModel | None = None  # NMPC's model: the plant's, with a path variable if any
    files: DataFiles | None = None  # every data file the spec names, read
    plant_p: np.ndarray | None = None  # the plant's parameter values (simulation.parameters applied)
    functions: FunctionTable = BUILTINS  # what equation strings may call
    plant_model: DynamicModel | None = None  # the simulated truth: simulation.plant, else the model
    model_uses_learned: set = field(default_factory=set)  # learned components the model's equations call
    datasets: dict = field(default_factory=dict)  # component -> its data read from a file
    trained: dict = field(default_factory=dict)  # component -> Trained, once trained or reused
    teachers: dict = field(default_factory=dict)  # component trained on a teacher -> the teacher's Problem

    @property
    def plant_differs(self) -> bool:
        """Whether the plant is not the controller's model (simulation.plant, or other parameter values)."""
        return self.plant_model is not self.model or bool(self.spec.simulation.parameters)


def load_problem(path: str | Path, overrides: list[str] | None = None, allow_large: bool = False) -> Problem:
    """Load, validate and build a spec; every problem with it raises a located SpecError. Sizes beyond the
    limits of loop/limits.py are errors unless ``allow_large``."""
    path = Path(path)
    data, smap, raw = load_bytes(path)
    if overrides:
        data = apply_overrides(data, smap, overrides)
    spec = parse_spec(data, smap)
    digest = hashlib.sha256(raw)
    for item in overrides or []:
        digest.update(b"\0--set " + item.encode())
    problem = build_problem(spec, smap, path, digest.hexdigest())
    check_sizes(problem, allow_large)
    check_start(problem)
    return problem


def check_start(problem: Problem) -> None:
    """model.x0 within the states' bounds (unless simulation.x0_outside_bounds: allow). Every such value is
    reported, each at its place in model.x0 (at the bound when the value is the default 0). model.u0 is not
    held to the inputs' bounds: it is what the plant ran with before the controller took over (do-mpc's CSTR
    example starts its rate term from a feed of 0, below the controller's minimum of 5)."""
    from hilo_cli.errors import SpecError, SpecErrors

    m, spec, smap = problem.model, problem.spec, problem.smap
    checks = []
    if spec.simulation.x0_outside_bounds == "error":
        checks.append(("x0", "states", m.states, m.x0, m.bounds["x"], spec.model.x0))
    errors = []
    for key, section, names, values, (lb, ub), given in checks:
        for i, name in enumerate(names):
            v = float(values[i])
            side, bound = ("min", lb[i]) if v < lb[i] else ("max", ub[i]) if v > ub[i] else (None, None)
            if side is None:
                continue
            bound_path = ("model", section, name, side)
            where = ("model", key, name) if name in given else bound_path
            shown = f"{v:g}" if name in given else f"{v:g} (the default: model.{key} does not name it)"
            message = f"{key} of {name} is {shown}, {'below' if side == 'min' else 'above'} its {side} {bound:g} " \
                      f"(model.{section}.{name}.{side})"
            span = f"within [{lb[i]:g}, {ub[i]:g}]" if np.isfinite(lb[i]) and np.isfinite(ub[i]) else \
                f"at most {ub[i]:g}" if side == "max" else f"at least {lb[i]:g}"
            hint = f"give model.x0.{name} a value {span}, or correct the bound; to start outside on purpose " \
                       "(the controller must bring the state back inside in one step) set " \
                       "simulation.x0_outside_bounds: allow, or move the bound into controller.constraints as a " \
                       "soft constraint"
            errors.append(SpecError(message, smap.locate(where), f"model.{key}.{name}", hint=hint))
    if len(errors) == 1:
        raise errors[0]
    if errors:
        raise SpecErrors(errors)


def build_problem(spec: Spec, smap: SourceMap, path: Path, sha256: str, functions: FunctionTable | None = None,
                  trained: dict | None = None, teachers: bool = True) -> Problem:
    """The builders on a validated spec whose data files lie beside ``path``. Equation strings may call the
    names of ``functions`` (the built-in table unless given) and the spec's learned components: the
    ``trained`` ones, stand-ins (of the same arity and outputs) for the others."""
    files = DataFiles.read(data_refs(spec), path.parent, smap)
    used: set = set()
    functions = functions or BUILTINS
    if spec.learned:
        from hilo_cli.learning.components import check_names, table_entries

        check_names(spec.learned, smap)
        functions = functions.extended(table_entries(spec.learned, trained, used, files, smap))
    model = build_model(spec.model, smap, files, functions)
    model_uses = set(used)
    plant = model
    if spec.simulation.plant is not None:
        from hilo_cli.loop.learned import plant_model

        plant = plant_model(spec, smap, path.parent, files, model)
    plant_p = check_simulation(plant, spec.simulation, smap)
    cmodel, objective = (model, None) if spec.controller is None else \
        kind_of(spec.controller).prepare(spec, smap, model, files, functions)
    problem = Problem(path, spec, smap, model, objective, sha256, cmodel, files, plant_p, functions, plant,
                      model_uses, trained=dict(trained or {}))
    if spec.learned:
        from hilo_cli.loop.learned import check_learned

        if teachers:
            problem.teachers = {name: teacher_problem(problem, name, comp.teacher)
                                for name, comp in spec.learned.items() if comp.teacher is not None}
        problem.datasets = check_learned(problem)
    return problem


def teacher_problem(problem: Problem, name: str, teacher, estimator: bool = False) -> Problem:
    """The problem a teacher controller runs in: the spec with the teacher as its controller (its errors
    located under learned.<name>.teacher.controller), or another spec file of the same folder, whose model
    must have the spec's states and inputs. Components trained on teachers are left out of it. An inline
    teacher sees the true state (its samples are the law at the plant's states) unless ``estimator``: then
    it keeps the spec's estimator, as the learned controller's loop has it (loop/compare.py)."""
    from hilo_cli.errors import SpecError, dotted, rebase
    from hilo_cli.load.data_files import resolve
    from hilo_cli.load.source_map import RebasedMap

    where = ("learned", name, "teacher")
    if teacher.file is not None:
        full = resolve(teacher.file, problem.path.parent, problem.smap, where + ("file",))
        data, smap2, raw = load_bytes(full)
        spec2 = parse_spec(data, smap2)
        tp = build_problem(spec2, smap2, full, hashlib.sha256(raw).hexdigest(), teachers=False)
        if spec2.learned:
            raise SpecError(f"the teacher {teacher.file} has learned components of its own; a teacher file is "
                            "taught from as it is", problem.smap.locate(where + ("file",)), dotted(where + ("file",)),
                            hint="give the teacher inline (controller:), or a teacher file without learned:")
        m, tm = problem.model, tp.model
        if tm.states != m.states or tm.inputs != m.inputs or spec2.controller is None \
                or spec2.controller.type == "learned":
            raise SpecError(f"the teacher {teacher.file} needs the spec's states ({', '.join(m.states)}) and inputs "
                            f"({', '.join(m.inputs)}) and a controller that is not learned",
                            problem.smap.locate(where + ("file",)), dotted(where + ("file",)))
        return tp
    keep = {k: v for k, v in problem.spec.learned.items() if v.teacher is None}
    spec2 = problem.spec.model_copy(update={"controller": teacher.controller, "learned": keep,
                                            "estimator": problem.spec.estimator if estimator else None})
    trained = {k: v for k, v in problem.trained.items() if k in keep}
    try:
        return build_problem(spec2, RebasedMap(problem.smap, "controller", where + ("controller",)), problem.path,
                             problem.sha256, trained=trained, teachers=False)
    except SpecError as e:
        raise rebase(e, "controller", f"learned.{name}.teacher.controller") from None


def with_trained(problem: Problem, trained: dict) -> Problem:
    """The problem rebuilt with its learned components trained (their stand-ins replaced)."""
    return build_problem(problem.spec, problem.smap, problem.path, problem.sha256, trained=trained)


def check_problem(problem: Problem) -> None:
    """What `hilo validate` checks beyond loading: the controller as a run would set it up (nothing compiled),
    the estimator and the plant's noise. With learned components not trained yet, the controller's numeric
    checks (a set point's equilibrium, a linearization) would compute with stand-ins: they run after training."""
    if not (problem.model_uses_learned and not problem.trained):
        check_controller(problem)
    from hilo_cli.loop.estimate import Sensors
    from hilo_cli.loop.inputs import input_schedule

    Sensors.of(problem)
    input_schedule(problem)
