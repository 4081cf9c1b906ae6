"""The pydantic models of a spec (the single source of the JSON Schema and the spec reference)."""

from hilo_cli.spec.root import Simulation, Spec, parse_spec

__all__ = ["Spec", "Simulation", "parse_spec"]
