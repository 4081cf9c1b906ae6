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
    import jsonschema

    from hilo_cli.load.yaml_reader import load_file

    data, _ = load_file(spec)
    jsonschema.validate(data, json.loads(json_schema()))


# bad specs whose fault the JSON Schema can see: wrong types, unknown keys, missing keys, out-of-range values
SCHEMA_BAD = ["bad_literal.yaml", "missing_dt.yaml", "missing_version.yaml", "nan_value.yaml",
              "string_number.yaml", "table_bad_keys.yaml", "unknown_controller_type.yaml", "unknown_nested_key.yaml",
              "unknown_top_key.yaml", "wrong_type_number.yaml", "wrong_version.yaml", "zero_horizon.yaml",
              "json_wrong_type.json", "several_errors.yaml"]


@pytest.mark.parametrize("name", SCHEMA_BAD)
def test_bad_specs_fail_the_json_schema(name):
    """The schema is not a schema of {}: what the models refuse for its shape, the schema refuses too."""
    import jsonschema

    from hilo_cli.load.yaml_reader import load_file

    data, _ = load_file(ROOT / "tests" / "bad_specs" / name)
    if name == "nan_value.yaml":  # JSON has no NaN: what an editor would hold is the string
        data["model"]["states"]["x"]["max"] = "nan"
    assert list(jsonschema.Draft202012Validator(json.loads(json_schema())).iter_errors(data)), name


def test_schema_and_docs_commands_write_what_is_committed(tmp_path):
    from typer.testing import CliRunner

    from hilo_cli.cli.app import app

    r = CliRunner().invoke(app, ["schema", "--out", str(tmp_path / "s" / "hilo.schema.json")])
    assert r.exit_code == 0 and "wrote" in r.output
    assert (tmp_path / "s" / "hilo.schema.json").read_text() == (ROOT / "schemas" / "hilo.schema.json").read_text()
    r = CliRunner().invoke(app, ["docs", "--out", str(tmp_path / "d" / "ref.md")])
    assert r.exit_code == 0
    assert (tmp_path / "d" / "ref.md").read_text() == (ROOT / "docs" / "spec-reference.md").read_text()


def test_version_command():
    import subprocess
    import sys
    from importlib import metadata

    out = subprocess.run([sys.executable, "-m", "hilo_cli", "--version"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and out.stdout.strip() == f"hilo {metadata.version('hilo')}"
