"""The data files a spec names (matrices, reference tables), resolved and read once when the spec is loaded.

One path resolver: a name is relative to the spec's folder and may not leave it (no absolute paths, no
``..`` out of it, symbolic links followed before the check). One reader for every file: CSV (comma
separated; blank lines and lines starting with '#' skipped; a first row that is not all numbers is a header
of column names) or NPZ (numpy's archive, read without pickle). The builders ask ``DataFiles`` for a matrix
or a table by the spec path of the value that named the file; they never see a path on disk.
"""

from __future__ import annotations

import csv
import math
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hilo_cli.errors import SpecError, dotted
from hilo_cli.load.source_map import SourceMap

MAX_ROWS = 100_000
MAX_FILE_BYTES = 50_000_000
MAX_NUMBERS = 10_000_000  # in one file, after decompression (an NPZ may be compressed)


@dataclass(frozen=True)
class DataRef:
    """A file named in a spec: ``path`` is the spec path of the value ({file: ...} or {table: ...}), ``name`` the
    file as written, at ``path + (key,)``; ``kind`` is 'matrix' (numbers only) or 'table' (a header row)."""

    path: tuple
    key: str
    name: str
    kind: str
    array: str | None = None  # NPZ: the array holding the matrix


@dataclass(frozen=True)
class Table:
    """Numbers read from a file: ``columns`` from its header (tables) or None, ``values`` 2-d."""

    columns: list[str] | None
    values: np.ndarray


def resolve(name: str, base_dir: Path, smap: SourceMap, path: tuple) -> Path:
    """The file ``name`` relative to the spec's folder ``base_dir``; it must exist and stay inside the folder."""
    loc, where = smap.locate(path), dotted(path)
    p = Path(name)
    if p.is_absolute():
        raise SpecError(f"'{name}' is an absolute path; data paths are relative to the spec's folder", loc, where,
                        hint="put the file next to the spec (or in a folder below it)")
    try:
        root = base_dir.resolve()
        full = (root / p).resolve()
    except (OSError, RuntimeError, ValueError) as e:  # a loop of symbolic links, a NUL byte, a name too long
        raise SpecError(f"'{name[:80]}' is no usable path ({e})", loc, where) from None
    try:
        full.relative_to(root)
    except ValueError:
        raise SpecError(f"'{name}' points outside the spec's folder", loc, where,
                        hint="a spec may only read files in its own folder and below") from None
    try:
        found = full.is_file()
    except OSError as e:  # a name too long for the system
        raise SpecError(f"'{name[:80]}' is no usable path ({e.strerror})", loc, where) from None
    if not found:
        raise SpecError(f"data file '{name}' not found (looked for {full})", loc, where,
                        hint="check the name; paths are relative to the spec file")
    return full


class _Bad(Exception):
    """A problem inside a data file; the caller locates it at the spec value that named the file."""


def _number(cell: str, where: str) -> float:
    try:
        return float(cell)
    except ValueError:
        raise _Bad(f"{where}: '{cell.strip()[:40]}' is not a number") from None


def _read_csv(full: Path) -> Table:
    try:
        with open(full, newline="", encoding="utf-8") as fh:
            rows = [(i, r) for i, r in enumerate(csv.reader(fh), 1)
                    if r and any(c.strip() for c in r) and not r[0].lstrip().startswith("#")]
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise _Bad(f"cannot read it: {e}") from None
    if not rows:
        raise _Bad("it holds no numbers")
    if len(rows) > MAX_ROWS + 1:
        raise _Bad(f"more than {MAX_ROWS} rows")
    columns = None
    first = rows[0][1]
    try:
        [float(c) for c in first]
    except ValueError:
        columns = [c.strip() for c in first]
        twice = sorted({c for c in columns if columns.count(c) > 1})
        if twice:  # the columns are looked up by name: the second would hide the first
            raise _Bad(f"line {rows[0][0]}: the header names the column '{twice[0][:60]}' twice")
        rows = rows[1:]
    widths = {len(r) for _, r in rows}
    if columns is not None and widths - {len(columns)}:
        i, r = next((i, r) for i, r in rows if len(r) != len(columns))
        raise _Bad(f"line {i}: {len(r)} values for {len(columns)} columns")
    if len(widths) > 1:
        raise _Bad("rows must all have the same, non-zero number of columns")
    width = len(columns) if columns is not None else len(rows[0][1])
    values = np.array([[_number(c, f"line {i}") for c in r] for i, r in rows], dtype=float).reshape(len(rows), width)
    return Table(columns, values)


def _check_npz_sizes(full: Path) -> None:
    """Every member's declared sizes, read from the zip directory and the .npy headers before anything is
    decompressed: a small archive may claim (or unpack to) gigabytes."""
    with zipfile.ZipFile(full) as z:
        total = 0
        for info in z.infolist():
            if info.file_size > 8 * MAX_NUMBERS + 4096:
                raise _Bad(f"member '{info.filename[:60]}' unpacks to {info.file_size} bytes; at most "
                           f"{MAX_NUMBERS} numbers a file")
            with z.open(info) as member:
                version = np.lib.format.read_magic(member)
                if version == (1, 0):
                    shape, _, dtype = np.lib.format.read_array_header_1_0(member)
                else:
                    shape, _, dtype = np.lib.format.read_array_header_2_0(member)
            if dtype.hasobject:
                raise _Bad(f"member '{info.filename[:60]}' holds Python objects, not numbers")
            total += math.prod(shape)
            if total > MAX_NUMBERS:
                raise _Bad(f"the archive declares more than {MAX_NUMBERS} numbers")


def _read_npz(full: Path, ref: DataRef) -> Table:
    try:
        _check_npz_sizes(full)
        with np.load(full, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    # zipfile raises NotImplementedError for a compression method it does not support (lzma-in-zip variants,
    # deflate64): a file hilo cannot read, reported like any other unreadable archive
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zipfile.LargeZipFile, NotImplementedError) as e:
        raise _Bad(f"not a readable NPZ file ({str(e)[:200]})") from None
    if not arrays:
        raise _Bad("the archive holds no arrays")
    for k, a in arrays.items():
        if a.dtype.kind not in "biuf" or a.ndim > 2:
            raise _Bad(f"array '{k}' is not a vector or matrix of numbers")
    if ref.kind == "matrix":
        if ref.array is None and len(arrays) > 1:
            raise _Bad(f"the archive holds {len(arrays)} arrays ({', '.join(arrays)}); name one with 'array'")
        key = ref.array if ref.array is not None else next(iter(arrays))
        if key not in arrays:
            raise _Bad(f"no array '{key}' in the archive (it holds {', '.join(arrays)})")
        return Table(None, np.atleast_2d(np.asarray(arrays[key], dtype=float)))
    lengths = {a.size for a in arrays.values()}
    if any(a.ndim != 1 for a in arrays.values()) or len(lengths) != 1:
        raise _Bad("a table archive holds vectors of one length, one per column (the first is the abscissa)")
    return Table(list(arrays), np.column_stack([np.asarray(a, dtype=float) for a in arrays.values()]))


def read_data(full: Path, ref: DataRef) -> Table:
    """The numbers of one file, checked for the use ``ref.kind``; raises _Bad with what is wrong."""
    size = full.stat().st_size
    if size > MAX_FILE_BYTES:
        raise _Bad(f"the file is {size} bytes; a data file may be at most {MAX_FILE_BYTES}")
    table = _read_npz(full, ref) if full.suffix.lower() == ".npz" else _read_csv(full)
    if ref.kind == "matrix" and table.columns is not None:
        raise _Bad("a matrix file holds numbers separated by commas, without a header row")
    if ref.kind == "table":
        if table.columns is None:
            raise _Bad("a table needs a header row naming its columns")
        if table.values.shape[0] < 2:
            raise _Bad("a table needs a header row and at least two rows of numbers")
    if table.values.shape[0] > MAX_ROWS:
        raise _Bad(f"more than {MAX_ROWS} rows")
    if not np.all(np.isfinite(table.values)):
        raise _Bad("it holds NaN or infinite values")
    return table


class DataFiles:
    """The contents of every file a spec names, by the spec path of the value that named it."""

    def __init__(self, tables: dict[tuple, Table] | None = None):
        self._tables = dict(tables or {})

    @classmethod
    def read(cls, refs: list[DataRef], base_dir: Path, smap: SourceMap) -> "DataFiles":
        tables = {}
        for ref in refs:
            where = ref.path + (ref.key,)
            full = resolve(ref.name, base_dir, smap, where)
            try:
                tables[ref.path] = read_data(full, ref)
            except _Bad as e:
                raise SpecError(f"{ref.name}: {e}", smap.locate(where), dotted(where)) from None
        return cls(tables)

    def matrix(self, path: tuple) -> np.ndarray:
        """The numbers of the file named at ``path`` (a {file: ...} value), as a 2-d array."""
        return self._tables[tuple(path)].values

    def table(self, path: tuple) -> dict[str, np.ndarray]:
        """Column name -> values of the table named at ``path`` (a {table: ...} value), in the file's order."""
        t = self._tables[tuple(path)]
        return {name: t.values[:, j] for j, name in enumerate(t.columns)}
