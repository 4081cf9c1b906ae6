"""Writer: the JSON Schema of specs (schemas/hilo.schema.json), generated from the pydantic models."""

from __future__ import annotations

import json

from hilo_cli.spec import Spec

# shorthands that before-validators accept and the generated schema cannot know of
SHORTHANDS = {
    "#/$defs/Constraint": {"type": "string", "description": "A constraint as a comparison, e.g. 'x <= 1'."},
    "#/$defs/Soft": {"type": "boolean", "description": "true: soft with the default weights."},
    "#/$defs/Parameter": {"type": "number", "description": "The parameter's value."},
    "#/$defs/Variable": {"type": "null", "description": "Nothing but the name: no unit, label or bounds."},
}


def _shorthands(node):
    if isinstance(node, dict):
        ref = node.get("$ref")
        if ref in SHORTHANDS and len(node) == 1:
            return {"anyOf": [SHORTHANDS[ref], node]}
        return {k: _shorthands(v) for k, v in node.items()}
    if isinstance(node, list):
        return [_shorthands(v) for v in node]
    return node


def json_schema() -> str:
    schema = _shorthands(Spec.model_json_schema())
    schema = {"$schema": "https://json-schema.org/draft/2020-12/schema", **schema}
    return json.dumps(schema, indent=2, sort_keys=False) + "\n"
