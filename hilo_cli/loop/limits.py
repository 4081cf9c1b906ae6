"""How big a problem hilo sets up without being asked: the sizes a spec implies are estimated when it is loaded
(nothing built yet), and a spec beyond a limit is refused at the place that makes it big, unless the command
runs with --allow-large. The limits keep a student's typo (horizon: 100000) from exhausting the memory or the
afternoon of whoever runs it; docs/security.md lists them."""

from __future__ import annotations

from hilo_cli.control.base import Size, kind_of
from hilo_cli.errors import SpecError, dotted

MAX_TRAJECTORY_VALUES = 20_000_000  # numbers in trajectory.csv (about 400 MB of text)
MAX_MHE_VARIABLES = 2_000  # a window's variables: its dense Gauss-Newton matrix (32 MB) is factored each iteration
MAX_PARTICLE_VALUES = 10_000_000  # particles x estimated names (80 MB a copy; a step makes a few)


def simulation_sizes(problem) -> list[Size]:
    m, steps = problem.model, problem.spec.simulation.steps
    columns = 1 + m.nx + m.nz + m.nu + len(m.outputs)
    return [Size("the numbers of trajectory.csv", (steps + 1) * columns, MAX_TRAJECTORY_VALUES,
                 ("simulation", "steps"))]


def estimator_sizes(problem) -> list[Size]:
    est = problem.spec.estimator
    if est is None:
        return []
    n = problem.model.nx + len(est.parameters)
    if est.type == "mhe":
        return [Size("the variables of the estimation window", (est.horizon + 1) * n, MAX_MHE_VARIABLES,
                     ("estimator", "horizon"))]
    if est.type == "pf":
        return [Size("the particles' values", est.particles * n, MAX_PARTICLE_VALUES, ("estimator", "particles"))]
    return []


def check_sizes(problem, allow_large: bool = False, more: list[Size] | None = None) -> None:
    """SpecError for the first size beyond its limit, unless ``allow_large``."""
    if allow_large:
        return
    sizes = simulation_sizes(problem) + estimator_sizes(problem) + list(more or [])
    if problem.spec.controller is not None:
        sizes += kind_of(problem.spec.controller).sizes(problem)
    for s in sizes:
        if s.amount > s.limit:
            raise SpecError(f"{s.what} would be {s.amount:,}, more than hilo sets up without --allow-large "
                            f"({s.limit:,})", problem.smap.locate(s.path), dotted(s.path),
                            hint="make it smaller, or pass --allow-large if you mean it")
