"""The suite file (suite.yaml): which specs a suite runs, with per-spec overrides and the tolerances their
results are held to against their goldens."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, ValidationError, field_validator

from hilo_cli.errors import SpecError, SpecErrors, dotted
from hilo_cli.spec.base import Name, Strict


class ColumnTolerance(Strict):
    atol: float | None = Field(None, ge=0, description="Absolute tolerance.")
    rtol: float | None = Field(None, ge=0, description="Relative tolerance (of the golden value).")


class Tolerances(ColumnTolerance):
    """|result - golden| <= atol + rtol |golden| for every number; per column (a trajectory column, or a summary
    figure such as closed_loop_cost or final_state.x) where given."""

    columns: dict[str, ColumnTolerance] = Field(default_factory=dict, description="Per column.")


class SuiteEntry(Strict):
    spec: str = Field(description="The spec file, relative to the suite file.")
    name: Name | None = Field(None, description="The entry's name (its golden is <name>.golden/ beside the spec); "
                                                "needed when the same spec is run twice. Default: the spec's "
                                                "file name.")
    set: list[str] = Field(default_factory=list, description="Overrides, as hilo run's --set KEY=VALUE.")
    tolerance: Tolerances | None = Field(None, description="This entry's tolerances. Default: the suite's.")


class SuiteFile(Strict):
    suite: Literal[1] = Field(description="Format version of the suite file. Must be 1.")
    tolerance: Tolerances = Field(default_factory=Tolerances, description="Default tolerances. Default: atol "
                                  "1e-8, rtol 1e-6.")
    specs: list[SuiteEntry] = Field(min_length=1, description="The specs of the suite.")

    @field_validator("specs")
    @classmethod
    def _names_once(cls, v):
        seen = set()
        for e in v:
            key = e.name or e.spec
            if key in seen:
                raise ValueError(f"'{key}' is in the suite twice: give the entries different names")
            seen.add(key)
        return v


def parse_suite(data, smap) -> SuiteFile:
    """The suite file's data validated; every problem a located SpecError."""
    try:
        return SuiteFile.model_validate(data)
    except ValidationError as e:
        errors = []
        for err in e.errors(include_url=False):
            loc = tuple(err["loc"])
            msg = err["msg"].removeprefix("Value error, ")
            errors.append(SpecError(msg, smap.locate(loc), dotted(loc) if loc else None))
        raise (errors[0] if len(errors) == 1 else SpecErrors(errors)) from None
