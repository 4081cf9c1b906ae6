"""Start-up benchmark: `hilo --help` and `hilo validate` next to `python -c pass`, in one run.

    python bench/startup.py [--repeat 15]

Runs the three commands interleaved (so machine noise hits all alike), prints median and min wall time of
each and the ratios to the bare interpreter, and checks that neither hilo command imports torch.
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=15)
    args = ap.parse_args()
    hilo = shutil.which("hilo") or str(Path(sys.executable).parent / "hilo")
    spec = str(ROOT / "problems" / "bike_setpoint.yaml")
    cmds = {
        "python -c pass": [sys.executable, "-c", "pass"],
        "hilo --help": [hilo, "--help"],
        "hilo validate bike_setpoint": [hilo, "validate", spec],
    }
    times: dict[str, list[float]] = {k: [] for k in cmds}
    for _ in range(args.repeat):
        for name, cmd in cmds.items():
            t = time.perf_counter()
            subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            times[name].append(time.perf_counter() - t)
    base = statistics.median(times["python -c pass"])
    print(f"{'command':32s} {'median ms':>10s} {'min ms':>8s} {'x python':>9s}")
    for name, ts in times.items():
        med = statistics.median(ts)
        print(f"{name:32s} {med * 1e3:10.1f} {min(ts) * 1e3:8.1f} {med / base:9.1f}")
    probe = ("import sys; from typer.testing import CliRunner; from hilo_cli.cli.app import app; "
             f"CliRunner().invoke(app, ['--help']); CliRunner().invoke(app, ['validate', {spec!r}]); "
             "print('torch imported' if 'torch' in sys.modules else 'torch not imported')")
    print(subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True).stdout.strip())


if __name__ == "__main__":
    main()
