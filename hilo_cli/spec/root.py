"""The whole spec: one model, an optional controller, the closed-loop simulation and the embedded code."""

from __future__ import annotations

from typing import Annotated, Any, Literal, Union

from pydantic import Discriminator, Field, Tag

from hilo_cli.spec.base import DataField, Name, Strict
from hilo_cli.spec.codegen import Codegen
from hilo_cli.spec.control import Controller
from hilo_cli.spec.estimation import Estimator, Noise
from hilo_cli.spec.learning import Learned
from hilo_cli.spec.model import Model


class PlantFile(Strict):
    """The plant's model from another spec file in the same folder (its model section)."""

    file: str = Field(description="A spec file beside this one; its model: section is the plant.")


def _plant_tag(v: Any) -> str:
    return "file" if isinstance(v, dict) and "file" in v else "model"


Plant = Annotated[Union[Annotated[Model, Tag("model")], Annotated[PlantFile, Tag("file")]], Discriminator(_plant_tag)]


class InputTable(Strict):
    """The inputs from a table beside the spec, each row's values held from its t until the next row's t."""

    file: str = Field(description="A CSV file with a header row (or an NPZ file of vectors), relative to the spec's "
                                  "folder: a column t, increasing, and one column per input of the model, no other. "
                                  "It starts at t <= 0 and reaches the last sampling instant of the run (the last "
                                  "row holds over the last interval).")


def _inputs_tag(v: Any) -> str:
    return "file" if isinstance(v, dict) and set(v) == {"file"} else "expressions"


Inputs = Annotated[Union[Annotated[InputTable, Tag("file")],
                         Annotated[dict[Name, Union[str, float]], Tag("expressions")]], Discriminator(_inputs_tag),
                   DataField("dataset")]


class Simulation(Strict):
    """The closed loop run by `hilo run`."""

    steps: int = Field(100, ge=1, le=10_000_000, description="Number of closed-loop steps of model.dt. "
                                                            "Default: 100.")
    integrator: Literal["auto", "cvodes", "idas", "discretization"] = Field(
        "auto", description="How the plant is simulated: cvodes (ODE), idas (DAE), or the model's own "
                            "discretization. auto: cvodes for ODEs, idas for DAEs, the update itself for discrete "
                            "models. Default: auto.")
    abstol: float = Field(1e-10, gt=0, description="Absolute tolerance of cvodes/idas. Default: 1e-10.")
    reltol: float = Field(1e-10, gt=0, description="Relative tolerance of cvodes/idas. Default: 1e-10.")
    parameters: dict[str, float] = Field(default_factory=dict, description="Parameter values of the plant "
                                         "where they differ from the model's (plant-model mismatch). Default: none.")
    plant: Plant | None = Field(None, description="The simulated truth, where it differs from the controller's "
                                "model: a model section, or {file: other.yaml} (a spec in the same folder). It has "
                                "the model's states, inputs and algebraic variables, by name and in order, and may "
                                "not use learned components. Default: the spec's model.")
    inputs: Inputs = Field(default_factory=dict, description="Without a controller: each input as an expression "
                           "of time t and the parameters, e.g. {u: '-0.002'} or {F: '1 + sin(2*t)'} (inputs not "
                           "named stay at rest), or {file: inputs.csv}: a table of t and every input, held from "
                           "each row's t to the next (zero-order hold). Default: none.")
    noise: Noise | None = Field(None, description="Seeded Gaussian process and measurement noise of the plant. "
                                "Default: none.")
    on_solver_failure: Literal["stop", "continue"] = Field(
        "stop", description="stop: end the run at the first failed solve (results are kept and marked failed); "
                            "continue: apply the solver's last iterate, its inputs clipped to their bounds, and go "
                            "on. Default: stop.")
    x0_outside_bounds: Literal["error", "allow"] = Field(
        "error", description="error: a model.x0 outside a state's min or max is refused before the run; allow: "
                             "start there (MPC imposes state bounds on the predicted states x_1..x_N only, so "
                             "the first step is feasible only if the inputs can bring the state back inside in "
                             "one step; hilo run names the bound if not). model.u0 outside an input's bounds is "
                             "always an error. Default: error.")


class Spec(Strict):
    """A hilo problem: one model, an optional controller and a closed-loop simulation."""

    hilo: Literal[1] = Field(description="Format version of the spec. Must be 1.")
    name: str = Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$", max_length=100,
                      description="Problem name; results go to results/<name>/.")
    description: str = Field("", description="Free text. Default: empty.")
    model: Model = Field(description="The dynamic model.")
    controller: Controller | None = Field(None, description="The controller, chosen by its type: nmpc, lmpc, "
                                                            "lqr or pid. Default: none (open-loop simulation "
                                                            "with zero inputs).")
    estimator: Estimator | None = Field(None, description="A state estimator, chosen by its type: kf, ekf, ukf, "
                                        "pf or mhe. The controller then gets its estimate from the noisy measurements "
                                        "instead of the true state. Default: none.")
    learned: dict[Name, Learned] = Field(default_factory=dict, description="Learned components by name, each "
                                         "called by that name in equations, outputs, costs, constraints and "
                                         "references: type ann (a neural network) or gp (a Gaussian process). "
                                         "Default: none.")
    simulation: Simulation = Field(default_factory=Simulation, description="Closed-loop settings.")
    codegen: Codegen = Field(default_factory=Codegen, description="The embedded C solver of an lmpc "
                             "controller, or the C forward pass of a learned law (precision and name only) "
                             "(hilo codegen, hilo hil, and the solver 'generated').")
