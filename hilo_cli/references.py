"""Reference tables: a CSV column interpolated linearly over time or the path variable, as a CasADi
expression (exact piecewise-linear, held constant beyond the ends of the table)."""

from __future__ import annotations

import csv
from pathlib import Path

import casadi as ca
import numpy as np

from hilo_cli.errors import SpecError, dotted, suggest
from hilo_cli.loader import SourceMap
from hilo_cli.matrices import safe_path

MAX_ROWS = 100_000


def read_table(full: Path, smap: SourceMap, path: tuple) -> dict[str, np.ndarray]:
    """A CSV file with a header row, all numbers; returns column name -> values."""
    loc = smap.locate(path)
    try:
        with open(full, newline="", encoding="utf-8") as fh:
            rows = [r for r in csv.reader(fh) if r and not r[0].lstrip().startswith("#")]
    except (OSError, UnicodeDecodeError) as e:
        raise SpecError(f"cannot read '{full.name}': {e}", loc, dotted(path)) from None
    if len(rows) < 3:
        raise SpecError(f"{full.name}: a reference table needs a header row and at least two rows of numbers",
                        loc, dotted(path))
    if len(rows) > MAX_ROWS:
        raise SpecError(f"{full.name}: more than {MAX_ROWS} rows", loc, dotted(path))
    header = [h.strip() for h in rows[0]]
    data = []
    for i, r in enumerate(rows[1:], 2):
        if len(r) != len(header):
            raise SpecError(f"{full.name}:{i}: {len(r)} values for {len(header)} columns", loc, dotted(path))
        try:
            data.append([float(c) for c in r])
        except ValueError:
            raise SpecError(f"{full.name}:{i}: a reference table holds numbers below its header", loc,
                            dotted(path)) from None
    arr = np.array(data)
    if not np.all(np.isfinite(arr)):
        raise SpecError(f"{full.name}: the table holds NaN or infinite values", loc, dotted(path))
    return {h: arr[:, j] for j, h in enumerate(header)}


def piecewise_linear(s, grid: np.ndarray, values: np.ndarray):
    """y(s) interpolating (grid, values) linearly, constant outside; a sum of ramps, exact in SX."""
    slopes = np.diff(values) / np.diff(grid)
    s = ca.fmin(ca.fmax(s, grid[0]), grid[-1])
    out = values[0] + slopes[0] * (s - grid[0])
    for i in range(1, len(slopes)):
        change = slopes[i] - slopes[i - 1]
        if change != 0.0:
            out = out + change * ca.fmax(0, s - grid[i])
    return out


def table_reference(ref: dict, env: dict, smap: SourceMap, path: tuple, base_dir: Path):
    full = safe_path(ref["table"], base_dir, smap, path + ("table",))
    cols = read_table(full, smap, path + ("table",))
    names = list(cols)
    column = ref["column"]
    if column not in cols or column == names[0]:
        raise SpecError(f"no column '{column}' in {full.name} (its columns: {', '.join(names[1:])})",
                        smap.locate(path + ("column",)), dotted(path + ("column",)),
                        hint=suggest(column, names[1:]))
    over = ref.get("over", "t")
    if over not in env:
        raise SpecError(f"'{over}' is neither time t nor the path variable", smap.locate(path + ("over",)),
                        dotted(path + ("over",)))
    grid = cols[names[0]]
    if np.any(np.diff(grid) <= 0):
        raise SpecError(f"{full.name}: the first column ({names[0]}) must increase strictly",
                        smap.locate(path + ("table",)), dotted(path + ("table",)))
    return piecewise_linear(env[over], grid, cols[column])
