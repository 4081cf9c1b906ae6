"""Suites: the wall time of a suite of every shipped problem with -j 1, -j 2 and on a Dask LocalCluster with 2
workers, and hilo's overhead per spec beyond the closed loop itself.

    .venv/bin/python bench/suites.py [--out bench/results/suites.txt]

The problems are copied to a temporary folder; each configuration first runs once with a work folder of its
own, so learned components are trained there, then the timed run reuses them (as a lab's CI would, with its
work folder kept between runs). Overhead per spec (from -j 1): the time from the start of the spec's process
to its outcome back in the engine, minus the closed loop's own time (its steps: solver and plant); it holds
the process start, loading and building the problem, writing the results and reading them back; for the
specs without learned components (those with one also load their artefacts, and a learned controller's
comparison runs its teacher's loop).
"""

from __future__ import annotations

import argparse
import datetime
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    from hilo_cli.suites.collect import collect
    from hilo_cli.suites.engine import run_dask, run_local

    lines = [f"# bench/suites.py: {datetime.date.today()}, python {platform.python_version()}, 2 cores (shared "
             "with other work)", ""]
    with tempfile.TemporaryDirectory() as tmp:
        suite = Path(tmp) / "problems"
        suite.mkdir()
        for p in (ROOT / "problems").glob("*.yaml"):
            shutil.copy(p, suite / p.name)
        shutil.copytree(ROOT / "problems" / "data", suite / "data")
        results = {}
        for label, jobs in (("-j 1", 1), ("-j 2", 2), ("dask, 2 workers", "dask")):
            items, _ = collect([str(suite)], Path(tmp) / f"work-{label[:4].strip()}")
            if jobs == "dask":
                from distributed import LocalCluster

                with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as c:
                    run_dask(items, c.scheduler_address)  # trains into the work folders
                    begun = time.perf_counter()
                    outs = run_dask(items, c.scheduler_address)
            else:
                run_local(items, jobs)
                begun = time.perf_counter()
                outs = run_local(items, jobs)
            results[label] = (time.perf_counter() - begun, outs)
            bad = [o.name for o in outs if o.kind != "ran"]
            lines.append(f"{label:16} {len(items)} specs in {results[label][0]:6.1f} s" +
                         (f" (not run: {', '.join(bad)})" if bad else ""))
            print(lines[-1], flush=True)
        base = results["-j 1"][0]
        lines.append("")
        lines += [f"speed-up of {k}: {base / v[0]:.2f}x" for k, v in results.items() if k != "-j 1"]
        from hilo_cli.loop.problem import load_problem

        plain = [o for o in results["-j 1"][1] if o.kind == "ran" and not load_problem(suite / f"{o.name}.yaml").spec
                 .learned]
        over = np.array([o.wall - o.loop_seconds for o in plain])
        lines += ["", f"overhead per spec beyond its closed loop (-j 1, {len(plain)} specs without learned "
                  f"components): median {np.median(over):.3f} s, max {over.max():.3f} s "
                  f"({plain[int(np.argmax(over))].name}); goal <= 0.3 s"]
        lines += [f"  {o.name:36} wall {o.wall:6.2f} s  loop {o.loop_seconds:6.2f} s  overhead "
                  f"{o.wall - o.loop_seconds:5.2f} s" for o in sorted(plain, key=lambda o: -(o.wall - o.loop_seconds))]
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        args.out.write_text(text)


if __name__ == "__main__":
    main()
