"""The front half of the pipeline: file -> loader -> spec -> builders, as one call."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

from hilo_cli.dynamics import DynamicModel, build_model
from hilo_cli.loader import SourceMap, apply_overrides, load_file
from hilo_cli.objective import ControlObjective, build_objective
from hilo_cli.spec import Spec, parse_spec


@dataclass
class Problem:
    path: Path
    spec: Spec
    smap: SourceMap
    model: DynamicModel
    objective: ControlObjective | None
    sha256: str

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
    objective = build_objective(spec.controller, model, smap, base) if spec.controller else None
    digest = hashlib.sha256(path.read_bytes())
    for item in overrides or []:
        digest.update(b"\0--set " + item.encode())
    return Problem(path, spec, smap, model, objective, digest.hexdigest())
