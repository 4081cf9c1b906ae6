"""The front half of the pipeline: file -> loader -> spec -> builders, as one call."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

from hilo_cli.dynamics import DynamicModel, build_model
from hilo_cli.errors import SpecError
from hilo_cli.loader import SourceMap, apply_overrides, load_file
from hilo_cli.objective import ControlObjective, build_objective
from hilo_cli.spec import Spec, parse_spec


@dataclass
class Problem:
    path: Path
    spec: Spec
    smap: SourceMap
    model: DynamicModel  # the plant's model
    objective: ControlObjective | None  # NMPC's costs and constraints
    sha256: str
    controller_model: DynamicModel | None = None  # NMPC's model: the plant's, with a path variable if any

    @property
    def base_dir(self) -> Path:
        return self.path.parent


def load_problem(path: str | Path, overrides: list[str] | None = None) -> Problem:
    """Load, validate and build a spec; every problem with it raises a located SpecError."""
    path = Path(path)
    data, smap = load_file(path)
    if overrides:
        data = apply_overrides(data, smap, overrides)
    spec = parse_spec(data, smap)
    base = path.parent
    model = build_model(spec.model, smap, base)
    cmodel, objective = nmpc_parts(spec, smap, model, base)
    digest = hashlib.sha256(path.read_bytes())
    for item in overrides or []:
        digest.update(b"\0--set " + item.encode())
    return Problem(path, spec, smap, model, objective, digest.hexdigest(), cmodel)


def nmpc_parts(spec: Spec, smap: SourceMap, model: DynamicModel, base: Path):
    """NMPC's model (with the path variable of path following) and its objective; (model, None) otherwise."""
    ctrl = spec.controller
    if ctrl is None or ctrl.type != "nmpc":
        return model, None
    if ctrl.free_dt is not None and model.time == "discrete":
        raise SpecError("free_dt needs a continuous-time model (a discrete model has its own step)",
                        smap.locate(("controller", "free_dt")), "controller.free_dt")
    if ctrl.transcription == "single_shooting":
        where = smap.locate(("controller", "transcription"))
        if model.nz:
            raise SpecError("single shooting needs a model without algebraic variables", where,
                            "controller.transcription", hint="use multiple_shooting for DAEs")
        if model.time == "continuous" and model.discretization.method == "collocation":
            raise SpecError("single shooting needs an explicit discretization (collocation states are variables)",
                            where, "controller.transcription", hint="set model.discretization.method to rk4")
    extra = clamp = None
    if ctrl.path is not None:
        from hilo_cli.path_following import augment

        model, extra, clamp = augment(model, ctrl.path, smap)
    return model, build_objective(ctrl, model, smap, base, extra, clamp)
