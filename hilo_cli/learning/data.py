"""The data a learned component is trained on: columns from a file (a time window, every n-th row) or from a
simulation, derived columns computed in the equation language, and the input and output matrices picked by
column name. Every problem is a SpecError at the key that caused it."""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from hilo_cli.errors import SpecError, dotted, suggest
from hilo_cli.lang.located import check_at, parse_at
from hilo_cli.lang.translate import to_casadi
from hilo_cli.load.source_map import SourceMap


@dataclass
class Dataset:
    """Named columns of equal length; ``origin`` names where they came from, for messages."""

    columns: dict[str, np.ndarray]
    origin: str

    @property
    def rows(self) -> int:
        return len(next(iter(self.columns.values()))) if self.columns else 0

    def matrix(self, names: list[str]) -> np.ndarray:
        return np.column_stack([self.columns[n] for n in names]) if names else np.zeros((self.rows, 0))


def derive(ds: Dataset, derived: dict[str, str], smap: SourceMap, path: tuple) -> Dataset:
    """``ds`` with the derived columns (name -> expression of earlier columns) appended, in order."""
    cols = dict(ds.columns)
    for name, text in derived.items():
        where = path + (name,)
        if name in cols:
            raise SpecError(f"'{name}' is a column of {ds.origin} already", smap.locate(where, key=True),
                            dotted(where), hint="give the derived column another name")
        node = parse_at(text, smap, where)
        check_at(node, set(cols), smap, where, text, what="column")
        names = list(cols)
        sym = ca.SX.sym("c", len(names))
        expr = to_casadi(node, {n: sym[i] for i, n in enumerate(names)})
        fn = ca.Function("derived", [sym], [expr])
        values = np.array(fn.map(ds.rows)(np.vstack([cols[n] for n in names]))).ravel()
        if not np.all(np.isfinite(values)):
            k = int(np.flatnonzero(~np.isfinite(values))[0])
            raise SpecError(f"the derived column '{name}' is not finite in row {k + 1} of {ds.origin}",
                            smap.locate(where), dotted(where))
        cols[name] = values
    return Dataset(cols, ds.origin)


def from_table(table: dict[str, np.ndarray], source, smap: SourceMap, path: tuple) -> Dataset:
    """The rows of a file's table that the source keeps (window, every), with its derived columns."""
    origin = source.file
    cols = {k: np.asarray(v, float) for k, v in table.items()}
    if len(set(cols)) != len(table):
        raise SpecError(f"{origin}: two columns have the same name", smap.locate(path + ("file",)),
                        dotted(path + ("file",)))
    keep = np.ones(len(next(iter(cols.values()))), dtype=bool)
    if source.window is not None:
        if source.time not in cols:
            where = path + ("time",)
            raise SpecError(f"no time column '{source.time}' in {origin} (it has {', '.join(cols)})",
                            smap.locate(where if source.time != "t" else path + ("window",)), dotted(where),
                            hint="name the time column with time: <column>")
        lo, hi = source.window
        keep &= (cols[source.time] >= lo) & (cols[source.time] <= hi)
    index = np.flatnonzero(keep)[::source.every]
    if len(index) < 2:
        raise SpecError(f"{len(index)} rows of {origin} are left after the window and every; at least 2 are "
                        "needed", smap.locate(path), dotted(path))
    return derive(Dataset({k: v[index] for k, v in cols.items()}, origin), source.columns, smap, path + ("columns",))


def pick(ds: Dataset, names: list[str], smap: SourceMap, path: tuple) -> np.ndarray:
    """The columns ``names`` (the component's inputs or outputs, at ``path``) as an (rows x n) matrix."""
    for i, n in enumerate(names):
        if n not in ds.columns:
            where = path + (i,)
            raise SpecError(f"no column '{n}' in {ds.origin} (it has {', '.join(ds.columns)})", smap.locate(where),
                            dotted(where), hint=suggest(n, list(ds.columns)) or
                            "name a column of the data, or derive it under columns:")
    return ds.matrix(names)
