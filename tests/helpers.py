"""Small helpers shared by the tests: build a problem from spec text."""

from pathlib import Path

from hilo_cli.dynamics import build_model
from hilo_cli.loader import parse_text
from hilo_cli.problem import Problem, nmpc_parts
from hilo_cli.spec import parse_spec

ROOT = Path(__file__).resolve().parent.parent
PROBLEMS = ROOT / "problems"


def problem_from_text(text: str, base_dir: Path = Path("."), name: str = "test.yaml") -> Problem:
    data, smap = parse_text(text, name)
    spec = parse_spec(data, smap)
    model = build_model(spec.model, smap, base_dir)
    cmodel, objective = nmpc_parts(spec, smap, model, base_dir)
    return Problem(base_dir / name, spec, smap, model, objective, "0" * 64, cmodel)
