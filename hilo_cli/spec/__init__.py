"""The pydantic models of a spec (the single source of the JSON Schema and the spec reference), their
validation with located errors (validation), and the data files a spec names (files)."""

from hilo_cli.spec.root import Simulation, Spec
from hilo_cli.spec.validation import parse_spec

__all__ = ["Spec", "Simulation", "parse_spec"]
