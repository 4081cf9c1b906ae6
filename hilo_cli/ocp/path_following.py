"""Builder: path following augments the controller's model with a virtual path state and its speed.

theta' = u_pf (continuous) or theta(k+1) = theta + dt*u_pf (discrete), theta(0) = path.start,
speed_min <= u_pf <= speed_max. References written in theta then follow the path at the pace the
controller chooses; past path.end they see min(theta, end), so the path's last point holds (a hard bound on
theta would make speed_min infeasible there). An optional speed_weight*(u_pf - speed_ref)^2 joins the
stage cost.

The warm start (``hold_path_variable``, applied by ocp/warm_start.py once the previous plan reaches the path's
end) keeps the path variable's predicted values where they were instead of shifting them by one stage with the
rest of the solution. Near a path's end the NLP has several local minima (brake early behind a slowing
reference, or late towards a reference that has already stopped at the end point); the shifted previous plan
keeps the closed loop in the late one. On the bike benchmark (N 20, end 2 pi) the shifted start strayed 0.18 m
from the path, the held one 0.011 m (do-mpc and HILO-MPC, which start from the unshifted previous solution:
0.010-0.021 m).
"""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np

from hilo_cli.errors import SpecError
from hilo_cli.load.source_map import SourceMap
from hilo_cli.model.dynamic_model import DynamicModel


def augment(model: DynamicModel, path, smap: SourceMap, reserved: set) -> tuple[DynamicModel, ca.SX, tuple | None]:
    """The augmented model, the extra stage cost (in its symbols) and the clamp of theta at the end;
    ``reserved``: the names no variable may take (time, constants, callables)."""
    name = path.name
    speed = f"{name}_speed"
    where = smap.locate(("controller", "path", "name"))
    if name in reserved or name == "dt":
        raise SpecError(f"'{name}' is reserved (time, a constant or a function) and cannot name the path variable",
                        where, "controller.path.name",
                        hint="keep the default theta, or choose another name")
    taken = set(model.states) | set(model.inputs) | set(model.algebraic) | set(model.parameters) \
        | set(model.outputs) | set(model.defs)
    for n in (name, speed):
        if n in taken:
            raise SpecError(f"the path variable needs the name '{n}', which the model already uses", where,
                            "controller.path.name", hint="choose another name for the path variable")
    theta, upf = ca.SX.sym(name), ca.SX.sym(speed)
    x = ca.vertcat(model.x, theta)
    u = ca.vertcat(model.u, upf)
    dtheta = upf if model.time == "continuous" else theta + model.dt * upf
    f = ca.vertcat(model.f, dtheta)
    hi = np.inf if path.end is None else path.end
    if path.start > hi:
        raise SpecError("path.start is beyond path.end", smap.locate(("controller", "path", "start")),
                        "controller.path.start")
    umax = np.inf if path.speed_max is None else path.speed_max
    if path.speed_min > umax:
        raise SpecError("speed_min is above speed_max", smap.locate(("controller", "path", "speed_min")),
                        "controller.path.speed_min")
    bounds = {
        "x": (np.append(model.bounds["x"][0], -np.inf), np.append(model.bounds["x"][1], np.inf)),
        "u": (np.append(model.bounds["u"][0], path.speed_min), np.append(model.bounds["u"][1], umax)),
        "z": model.bounds["z"],
    }
    meta = dict(model.meta)
    meta[name] = {"unit": None, "label": f"path variable {name}"}
    meta[speed] = {"unit": f"1/{model.time_unit}", "label": f"path speed d{name}/dt"}
    aug = dataclasses.replace(
        model, states=model.states + [name], inputs=model.inputs + [speed], x=x, u=u, f=f,
        x0=np.append(model.x0, path.start), bounds=bounds, meta=meta, u0=np.append(model.u_before, 0.0),
        scale={"x": np.append(model.scales("x"), 1.0), "u": np.append(model.scales("u"), 1.0),
               "z": model.scales("z")})
    extra = ca.SX(0)
    if path.speed_weight > 0:
        ref = 0.0 if path.speed_ref is None else path.speed_ref
        extra = path.speed_weight * (upf - ref) ** 2
    elif path.speed_ref is not None:
        raise SpecError("speed_ref needs a positive speed_weight", smap.locate(("controller", "path", "speed_ref")),
                        "controller.path.speed_ref")
    clamp = None if path.end is None else (theta, ca.fmin(theta, path.end))
    return aug, extra, clamp


def hold_path_variable(labels: list[tuple], shift: np.ndarray, plant_nx: int) -> np.ndarray:
    """The warm-start map of the NLP's variables (``shift``: for each entry the index it is taken from) with
    the path variable's state entries (name "x", index past the plant's states) taken from themselves, so
    that its guess at stage k is the previous plan's value at stage k rather than at k + 1."""
    held = np.array(shift, dtype=int, copy=True)
    for i, (_, name, j) in enumerate(labels):
        if name == "x" and j >= plant_nx:
            held[i] = i
    return held
