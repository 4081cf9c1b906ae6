"""The checked-in JSON Schema and spec reference are what the models generate now."""

import json

import pytest

from hilo_cli.output.schema import json_schema
from hilo_cli.output.spec_docs import markdown_reference

from helpers import PROBLEMS, ROOT


def test_schema_has_not_drifted():
    assert (ROOT / "schemas" / "hilo.schema.json").read_text() == json_schema(), \
        "run `hilo schema` and commit schemas/hilo.schema.json"


def test_spec_reference_has_not_drifted():
    assert (ROOT / "docs" / "spec-reference.md").read_text() == markdown_reference(), \
        "run `hilo docs` and commit docs/spec-reference.md"


def test_every_field_is_described():
    schema = json.loads(json_schema())

    def walk(node, where):
        if isinstance(node, dict):
            for name, prop in node.get("properties", {}).items():
                assert prop.get("description"), f"{where}.{name} has no description"
            for k, v in node.items():
                walk(v, f"{where}.{k}")
        elif isinstance(node, list):
            for i, v in enumerate(node):
                walk(v, f"{where}[{i}]")

    walk(schema, "schema")


@pytest.mark.parametrize("spec", sorted(PROBLEMS.glob("*.yaml")), ids=lambda p: p.name)
def test_shipped_problems_validate_against_the_json_schema(spec):
    jsonschema = pytest.importorskip("jsonschema")
    from hilo_cli.load.yaml_reader import load_file

    data, _ = load_file(spec)
    jsonschema.validate(data, json.loads(json_schema()))
