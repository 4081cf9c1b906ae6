"""Reference tables: a column of a data file (CSV with a header, or NPZ) interpolated linearly over time or
the path variable, as a CasADi expression (exact piecewise-linear, held constant beyond the ends of the table)."""

from __future__ import annotations

import casadi as ca
import numpy as np

from hilo_cli.errors import SpecError, dotted, suggest
from hilo_cli.load.data_files import DataFiles
from hilo_cli.load.source_map import SourceMap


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


def table_reference(ref: dict, env: dict, smap: SourceMap, path: tuple, files: DataFiles):
    """The column ``ref['column']`` of the table named at ``path``, interpolated over ``ref['over']``."""
    cols = files.table(path)
    names = list(cols)
    fname = ref["table"]
    column = ref["column"]
    if column not in cols or column == names[0]:
        raise SpecError(f"no column '{column}' in {fname} (its columns: {', '.join(names[1:])})",
                        smap.locate(path + ("column",)), dotted(path + ("column",)),
                        hint=suggest(column, names[1:]))
    over = ref.get("over", "t")
    if over not in env:
        raise SpecError(f"'{over}' is neither time t nor the path variable", smap.locate(path + ("over",)),
                        dotted(path + ("over",)))
    grid = cols[names[0]]
    if np.any(np.diff(grid) <= 0):
        raise SpecError(f"{fname}: the first column ({names[0]}) must increase strictly",
                        smap.locate(path + ("table",)), dotted(path + ("table",)))
    return piecewise_linear(env[over], grid, cols[column])
