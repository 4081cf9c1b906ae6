"""The front half of the pipeline as one call: file -> loader -> spec -> data files -> builders. Everything
a spec can get wrong is found here (or by check_problem), so `hilo validate` and `hilo run` refuse the same
specs with the same messages."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hilo_cli.control.base import check_controller, kind_of
from hilo_cli.load.data_files import DataFiles
from hilo_cli.load.overrides import apply_overrides
from hilo_cli.load.source_map import SourceMap
from hilo_cli.load.yaml_reader import load_file
from hilo_cli.model.build import build_model
from hilo_cli.model.dynamic_model import DynamicModel
from hilo_cli.model.plant import plant_parameters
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


def load_problem(path: str | Path, overrides: list[str] | None = None) -> Problem:
    """Load, validate and build a spec; every problem with it raises a located SpecError."""
    path = Path(path)
    data, smap = load_file(path)
    if overrides:
        data = apply_overrides(data, smap, overrides)
    spec = parse_spec(data, smap)
    digest = hashlib.sha256(path.read_bytes())
    for item in overrides or []:
        digest.update(b"\0--set " + item.encode())
    return build_problem(spec, smap, path, digest.hexdigest())


def build_problem(spec: Spec, smap: SourceMap, path: Path, sha256: str) -> Problem:
    """The builders on a validated spec whose data files lie beside ``path``."""
    files = DataFiles.read(data_refs(spec), path.parent, smap)
    model = build_model(spec.model, smap, files)
    plant_p = plant_parameters(model, spec.simulation, smap)
    cmodel, objective = (model, None) if spec.controller is None else \
        kind_of(spec.controller).prepare(spec, smap, model, files)
    return Problem(path, spec, smap, model, objective, sha256, cmodel, files, plant_p)


def check_problem(problem: Problem) -> None:
    """What `hilo validate` checks beyond loading: the controller as a run would set it up (nothing compiled)."""
    check_controller(problem)
