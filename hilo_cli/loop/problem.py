"""The front half of the pipeline as one call: file -> loader -> spec -> data files -> builders. What a spec
can get wrong before anything runs is found here or by check_problem (both `hilo validate` and `hilo run` go
through them, so they refuse the same specs with the same messages); what only shows while running (a solver
or the plant failing) is a failed run."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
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
    return problem


def build_problem(spec: Spec, smap: SourceMap, path: Path, sha256: str,
                  functions: FunctionTable = BUILTINS) -> Problem:
    """The builders on a validated spec whose data files lie beside ``path``; equation strings may call the
    names of ``functions`` (the learned components of a spec will extend the built-in table)."""
    files = DataFiles.read(data_refs(spec), path.parent, smap)
    model = build_model(spec.model, smap, files, functions)
    plant_p = check_simulation(model, spec.simulation, smap)
    cmodel, objective = (model, None) if spec.controller is None else \
        kind_of(spec.controller).prepare(spec, smap, model, files, functions)
    return Problem(path, spec, smap, model, objective, sha256, cmodel, files, plant_p, functions)


def check_problem(problem: Problem) -> None:
    """What `hilo validate` checks beyond loading: the controller as a run would set it up (nothing compiled)."""
    check_controller(problem)
