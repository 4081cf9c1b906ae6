"""`hilo sweep SPEC --grid KEY=VALUES ...`: the product of override grids, run on the suite's engine."""

from __future__ import annotations

import time
from pathlib import Path
from typing import List, Optional

import typer

NAME = "sweep"


def command(spec: Path = typer.Argument(..., help="The spec file."),
            grid: List[str] = typer.Option(..., "--grid", help="KEY=v1,v2,... or KEY=start:stop:n (n points); "
                                                                "several --grid make their product. A model "
                                                                "parameter's KEY sets its value."),
            figure: str = typer.Option("closed_loop_cost", "--plot", help="The summary figure plotted against the "
                                                                          "first grid's values."),
            out: Optional[Path] = typer.Option(None, "--out", help="Folder of sweep.csv, sweep.png and the runs. "
                                                                   "Default: results/<spec name>-sweep/."),
            jobs: int = typer.Option(1, "-j", "--jobs", min=1, max=256, help="Runs at once, each in a process."),
            dask: Optional[str] = typer.Option(None, "--dask", metavar="ADDRESS", help="A Dask scheduler instead.")
            ) -> None:
    """Run a spec over a grid of overrides; write one CSV row of summary figures per run and a plot."""
    from hilo_cli.errors import SpecError
    from hilo_cli.suites import sweep as sw
    from hilo_cli.suites.engine import run_dask, run_local

    if figure not in sw.FIGURES:
        raise SpecError(f"--plot {figure}: not a figure of the sweep", hint=f"one of {', '.join(sw.FIGURES)}")
    out = out if out is not None else Path("results") / f"{spec.stem}-sweep"
    if out.exists() and (not out.is_dir() or (any(out.iterdir()) and not (out / sw.MARKER).is_file())):
        raise SpecError(f"--out {out}: not a folder hilo sweep wrote", hint="name a new folder")
    out.mkdir(parents=True, exist_ok=True)
    (out / sw.MARKER).write_text("written by hilo sweep\n")
    items, keys, combos = sw.sweep_items(spec, grid, out / "runs")
    (out / "runs").mkdir(exist_ok=True)
    begun = time.perf_counter()
    outcomes = run_dask(items, dask) if dask else run_local(items, jobs)
    states = next((list(o.summary.get("final_state") or {}) for o in outcomes if o.kind == "ran"), [])
    head, rows = sw.table(keys, combos, outcomes, states)
    (out / "sweep.csv").write_text(sw.csv_text(head, rows), encoding="utf-8")
    sw.plot(out / "sweep.png", keys, combos, outcomes, figure)
    bad = [o for o in outcomes if o.kind != "ran"]
    typer.echo(f"{len(items)} runs ({len(bad)} failed) in {time.perf_counter() - begun:.1f} s -> {out / 'sweep.csv'}")
    for o in bad[:5]:
        typer.echo(f"  {o.name}: {o.message}", err=True)
    raise typer.Exit(1 if bad else 0)
