"""The loader: YAML 1.2 core scalars, positions, JSON parity, safety limits, overrides, data paths."""

import json
from pathlib import Path

import numpy as np
import pytest

from hilo_cli.errors import SpecError
from hilo_cli.load.overrides import apply_overrides
from hilo_cli.load.yaml_reader import load_file, parse_text
from hilo_cli.loop.problem import load_problem

from helpers import PROBLEMS


def test_core_schema_scalars():
    data, _ = parse_text("a: 1e-3\nb: on\nc: no\nd: 0x10\ne: .inf\nf: ~\ng: True\nh: 1_000\ni: '5'\n", "x.yaml")
    assert data == {"a": 1e-3, "b": "on", "c": "no", "d": 16, "e": float("inf"), "f": None, "g": True,
                    "h": "1_000", "i": "5"}


def test_positions_of_values_keys_and_equation_characters():
    text = "hilo: 1\nmodel:\n  dt: 0.1\n  equations: |\n    dx/dt = v\n    dv/dt = a + bb\n  list: ['p', \"q + r\"]\n"
    _, smap = parse_text(text, "s.yaml")
    loc = smap.locate(("model", "dt"))
    assert (loc.line, loc.column) == (3, 7)
    loc = smap.locate(("model", "dt"), key=True)
    assert (loc.line, loc.column) == (3, 3)
    eq = "dx/dt = v\ndv/dt = a + bb\n"
    loc = smap.locate(("model", "equations"), eq.index("bb"), eq)
    assert (loc.line, loc.column) == (6, 17)
    loc = smap.locate(("model", "list", 1), 4, "q + r")
    assert (loc.line, loc.column) == (7, 20)  # the r of "q + r"


def test_json_and_yaml_mean_the_same(tmp_path):
    yaml_path = PROBLEMS / "bike_setpoint.yaml"
    data, _ = load_file(yaml_path)
    j = tmp_path / "bike.json"
    j.write_text(json.dumps(data, indent="\t"))
    data2, smap = load_file(j)
    assert data2 == data
    loc = smap.locate(("model", "dt"))
    assert loc.file == str(j) and loc.line is not None
    p = load_problem(j)
    assert p.model.states == ["px", "py", "v", "phi"]


def test_reasonable_aliases_are_fine():
    data, _ = parse_text("b: &b {min: -1, max: 1}\nc: [*b, *b]\n", "x.yaml")
    assert data["c"] == [{"min": -1, "max": 1}] * 2


def test_deep_nesting_is_refused():
    with pytest.raises(SpecError, match="nesting deeper"):
        parse_text("a: " + "[" * 100 + "]" * 100, "x.yaml")


def test_overrides_are_validated_like_the_file():
    data, smap = load_file(PROBLEMS / "bike_setpoint.yaml")
    apply_overrides(data, smap, ["controller.horizon=30", "controller.stage_cost[0].weight=5",
                                 "model.inputs.a.max=2", "simulation.integrator=cvodes"])
    assert data["controller"]["horizon"] == 30
    assert data["controller"]["stage_cost"][0]["weight"] == 5
    with pytest.raises(SpecError) as e:
        load_problem(PROBLEMS / "bike_setpoint.yaml", ["controller.horizon=many"])
    assert e.value.format() == ("--set controller.horizon=many: controller.horizon: expected an integer, "
                                "got 'many'")
    with pytest.raises(SpecError, match="does not name a place"):
        load_problem(PROBLEMS / "bike_setpoint.yaml", ["controller.stage_cost[7].weight=1"])
    with pytest.raises(SpecError, match="KEY=VALUE"):
        load_problem(PROBLEMS / "bike_setpoint.yaml", ["controller.horizon"])


SPEC_WITH_FILE = """hilo: 1
name: f
model:
  time: discrete
  dt: 0.1
  states: {{x: {{}}, v: {{}}}}
  inputs: {{a: {{}}}}
  linear:
    A: {{file: {name}}}
    B: [[0], [0.1]]
"""


def test_matrix_from_a_file_in_the_spec_folder(tmp_path):
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "A.csv").write_text("# A of a double integrator\n1, 0.1\n0, 1\n")
    spec = tmp_path / "s.yaml"
    spec.write_text(SPEC_WITH_FILE.format(name="data/A.csv"))
    m = load_problem(spec).model
    from hilo_cli.model.linearization import linearize

    np.testing.assert_array_equal(linearize(m, [0, 0], [0])["A"], [[1, 0.1], [0, 1]])


@pytest.mark.parametrize("content,message", [("1, 0.1\n0, nan\n", "NaN"), ("1, x\n0, 1\n", "numbers separated"),
                                             ("1, 0.1\n0\n", "same, non-zero number")])
def test_bad_matrix_files(tmp_path, content, message):
    (tmp_path / "A.csv").write_text(content)
    spec = tmp_path / "s.yaml"
    spec.write_text(SPEC_WITH_FILE.format(name="A.csv"))
    with pytest.raises(SpecError, match=message) as e:
        load_problem(spec)
    assert e.value.location.line == 9


def test_paths_may_not_leave_the_spec_folder(tmp_path):
    (tmp_path / "A.csv").write_text("1, 0\n0, 1\n")
    inner = tmp_path / "inner"
    inner.mkdir()
    (inner / "link.csv").symlink_to(tmp_path / "A.csv")
    for name, message in (("../A.csv", "outside"), (str(tmp_path / "A.csv"), "absolute"),
                          ("link.csv", "outside")):
        spec = inner / "s.yaml"
        spec.write_text(SPEC_WITH_FILE.format(name=json.dumps(name)))
        with pytest.raises(SpecError, match=message):
            load_problem(spec)


def test_missing_spec_file():
    with pytest.raises(SpecError, match="no such file"):
        load_file(Path("does/not/exist.yaml"))


@pytest.mark.parametrize("suffix", [".yaml", ".json"])
def test_brackets_nested_past_the_parsers_recursion_are_one_located_line(tmp_path, suffix):
    """20,000 nested brackets overflow PyYAML's and json's recursion before hilo's depth check: still one
    line at the bracket that passes 64 levels, exit 2."""
    from typer.testing import CliRunner

    from hilo_cli.cli.app import app

    body = "[" * 20000 + "]" * 20000
    text = f'{{"hilo": 1, "name": "x", "model": {body}}}' if suffix == ".json" else f"hilo: 1\nname: x\nmodel: {body}\n"
    (tmp_path / f"deep{suffix}").write_text(text)
    r = CliRunner().invoke(app, ["validate", str(tmp_path / f"deep{suffix}")])
    lines = r.output.strip().splitlines()
    assert r.exit_code == 2 and len(lines) == 1 and "nesting deeper than 64 levels" in lines[0], r.output
    assert f"deep{suffix}:{1 if suffix == '.json' else 3}:" in lines[0]
