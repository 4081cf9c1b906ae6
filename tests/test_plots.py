"""Plots: constraints on one variable are drawn (soft ones marked), long and odd labels do not break them."""

import pytest

from hilo_cli.loop.closed_loop import run_closed_loop
from hilo_cli.output.plots import constraint_lines, write_plots

from helpers import PROBLEMS, problem_from_text


def test_constraints_on_one_variable_become_lines():
    text = (PROBLEMS / "soft_constraint_double_integrator.yaml").read_text().replace(
        '  constraints:\n', '  constraints:\n    - "-2 <= pos <= 2.5"\n    - "u*vel <= 1"\n    - "-0.9 >= u"\n')
    lines = constraint_lines(problem_from_text(text))
    assert lines == {"pos": [(-2.0, False), (2.5, False)], "u": [(-0.9, False)], "vel": [(-0.3, True)]}


def test_long_and_dollar_labels_plot(tmp_path):
    text = (PROBLEMS / "double_integrator_discrete.yaml").read_text()
    long = "a label far longer than any axis, with $x_{1^2 and \\\\frac{ that mathtext cannot parse"
    assert "pos: {unit: m, label: position}" in text
    text = text.replace("pos: {unit: m, label: position}", f"pos: {{unit: m, label: '{long}'}}")
    p = problem_from_text(text.replace("steps: 120", "steps: 5"))
    written = write_plots(p, run_closed_loop(p), tmp_path / "plots")
    assert written == ["plots/states.png", "plots/inputs.png"]
    assert all((tmp_path / w).stat().st_size > 10_000 for w in written)


@pytest.mark.parametrize("name", ["bike_setpoint.yaml", "tank_dae.yaml"])
def test_shipped_problems_plot(name, tmp_path):
    p = problem_from_text((PROBLEMS / name).read_text().replace("steps: ", "steps: 3 #"), base_dir=PROBLEMS)
    assert write_plots(p, run_closed_loop(p), tmp_path)
