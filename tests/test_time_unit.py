"""model.time_unit: shown on the plots' time axis, in summary.json and on the path speed's unit; nothing is
converted (the closed loop in hours is the closed loop in seconds, number for number)."""

import json
from pathlib import Path

import matplotlib.pyplot as plt
import pytest
from typer.testing import CliRunner

from hilo_cli.cli.app import app
from hilo_cli.loop.closed_loop import run_closed_loop
from hilo_cli.loop.problem import load_problem
from hilo_cli.output.plots import figures
from hilo_cli.output.results import summary

PROBLEMS = Path(__file__).parent.parent / "problems"
DI = PROBLEMS / "double_integrator_discrete.yaml"


def test_every_figure_labels_time_in_the_models_unit():
    p = load_problem(DI, ["model.time_unit=h", "simulation.steps=3"])
    res = run_closed_loop(p)
    seen = []
    for name, fig in figures(p, res):
        try:
            bottom = fig.axes[-1]
            assert bottom.get_xlabel() == "t [h]", (name, bottom.get_xlabel())
            assert all(ax.get_xlabel() in ("", "t [h]") for ax in fig.axes)
        finally:
            plt.close(fig)
        seen.append(name)
    assert seen == ["states", "inputs"]
    assert summary(p, res)["time_unit"] == "h"


def test_the_default_unit_is_seconds():
    p = load_problem(DI, ["simulation.steps=2"])
    res = run_closed_loop(p)
    name, fig = next(figures(p, res))
    plt.close(fig)
    assert fig.axes[-1].get_xlabel() == "t [s]" and summary(p, res)["time_unit"] == "s"


def test_a_run_in_hours_is_the_run_in_seconds_with_another_label(tmp_path):
    runs = {}
    for unit in ("s", "h"):
        out = tmp_path / unit
        r = CliRunner().invoke(app, ["run", str(DI), "--out", str(out), "--quiet", "--set", f"model.time_unit={unit}",
                                     "--set", "simulation.steps=5"])
        assert r.exit_code == 0, r.output
        runs[unit] = (json.loads((out / "summary.json").read_text()), (out / "trajectory.csv").read_text())
        assert (out / "plots" / "states.png").is_file()
    assert runs["h"][0]["time_unit"] == "h" and runs["s"][0]["time_unit"] == "s"
    assert runs["h"][1] == runs["s"][1]  # nothing converted: the same t column and the same numbers
    assert runs["h"][1].splitlines()[0].split(",")[0] == "t"
    times = [s["t"] for s in runs["h"][0]["steps"]]
    assert times == [s["t"] for s in runs["s"][0]["steps"]] and times == pytest.approx([0, 0.1, 0.2, 0.3, 0.4])


def test_the_path_speed_is_per_model_time_unit():
    p = load_problem(PROBLEMS / "bike_path_following.yaml", ["model.time_unit=min"])
    assert p.controller_model.meta["theta_speed"]["unit"] == "1/min"
    assert load_problem(PROBLEMS / "bike_path_following.yaml").controller_model.meta["theta_speed"]["unit"] == "1/s"
