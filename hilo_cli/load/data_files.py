"""The data files a spec names (matrices, reference tables), resolved and read once when the spec is loaded.

One path resolver: a name is relative to the spec's folder and may not leave it (no absolute paths, no
``..`` out of it, symbolic links followed before the check). One reader for every file: CSV (comma
separated; blank lines and lines starting with '#' skipped; a first row that is not all numbers is a header
of column names) or NPZ (numpy's archive, read without pickle); a network's ONNX file is read as bytes (within a
size limit), parsed by learning/onnx_import.py. The builders ask ``DataFiles`` for a matrix
or a table by the spec path of the value that named the file; they never see a path on disk.
"""

from __future__ import annotations

import csv
import math
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hilo_cli.errors import Location, SpecError, dotted
from hilo_cli.load.source_map import SourceMap

MAX_ROWS = 100_000
MAX_FILE_BYTES = 50_000_000
MAX_NUMBERS = 10_000_000  # in one file, after decompression (an NPZ may be compressed)
MAX_BINARY_BYTES = 50_000_000  # a file read as bytes (an ONNX graph: 6 million float64 weights)


@dataclass(frozen=True)
class DataRef:
    """A file named in a spec: ``path`` is the spec path of the value ({file: ...} or {table: ...}), ``name`` the
    file as written, at ``path + (key,)``; ``kind`` is 'matrix' (numbers only), 'table' (a header row) or
    'binary' (its bytes, for the one who reads them: a network's ONNX graph)."""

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
    lines: tuple[int, ...] | None = None  # CSV: the file's line of each row of values
    header: int | None = None  # CSV: the line of the header row


def resolve(name: str, base_dir: Path, smap: SourceMap, path: tuple) -> Path:
    """The file ``name`` relative to the spec's folder ``base_dir``; it must exist and stay inside the folder."""
    loc, where = smap.locate(path), dotted(path)
    if Path(name).is_absolute():
        raise SpecError(f"'{name}' is an absolute path; data paths are relative to the spec's folder", loc, where,
                        hint="put the file next to the spec (or in a folder below it)")
    return _inside(base_dir / name, base_dir, name, loc, where, "paths are relative to the spec file",
                   "a spec may only read files in its own folder and below")


def _inside(candidate: Path, base_dir: Path, name: str, loc: Location, where: str | None, relative: str,
            outside: str) -> Path:
    """``candidate`` with its links followed, refused unless it is a file inside ``base_dir``."""
    try:
        root = base_dir.resolve()
        full = candidate.resolve()
    except (OSError, RuntimeError, ValueError) as e:  # a loop of symbolic links, a NUL byte, a name too long
        raise SpecError(f"'{name[:80]}' is no usable path ({e})", loc, where) from None
    try:
        full.relative_to(root)
    except ValueError:
        raise SpecError(f"'{name}' points outside the spec's folder", loc, where, hint=outside) from None
    try:
        found = full.is_file()
    except OSError as e:  # a name too long for the system
        raise SpecError(f"'{name[:80]}' is no usable path ({e.strerror})", loc, where) from None
    if not found:
        raise SpecError(f"data file '{name}' not found (looked for {full})", loc, where,
                        hint=f"check the name; {relative}")
    return full


class _Bad(Exception):
    """A problem inside a data file. A file a spec names is located at the spec value that named it, the message
    naming the line (``str``); a file named on the command line at its own line and cell (``line``, ``field``:
    the 0-based column), with the message ``bare``."""

    def __init__(self, bare: str, line: int | None = None, field: int | None = None, text: str | None = None):
        super().__init__(text or (f"line {line}: {bare}" if line is not None else bare))
        self.bare, self.line, self.field = bare, line, field


def _number(cell: str, line: int, field: int, columns: list[str] | None) -> float:
    try:
        return float(cell)
    except ValueError:
        named = f" (column {columns[field][:40]})" if columns else ""
        raise _Bad(f"'{cell.strip()[:40]}' is not a number{named}", line, field) from None


def _read_csv(full: Path) -> Table:
    try:
        with open(full, newline="", encoding="utf-8") as fh:
            reader = csv.reader(fh)
            rows = [(reader.line_num, r) for r in reader
                    if r and any(c.strip() for c in r) and not r[0].lstrip().startswith("#")]
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise _Bad(f"cannot read it: {e}") from None
    if not rows:
        raise _Bad("it holds no numbers")
    if len(rows) > MAX_ROWS + 1:
        raise _Bad(f"more than {MAX_ROWS} rows")
    columns, header = None, None
    first = rows[0][1]
    try:
        [float(c) for c in first]
    except ValueError:
        columns, header = [c.strip() for c in first], rows[0][0]
        twice = sorted({c for c in columns if columns.count(c) > 1})
        if twice:  # the columns are looked up by name: the second would hide the first
            raise _Bad(f"the header names the column '{twice[0][:60]}' twice", header,
                       len(columns) - 1 - columns[::-1].index(twice[0]))
        rows = rows[1:]
    widths = {len(r) for _, r in rows}
    if columns is not None and widths - {len(columns)}:
        i, r = next((i, r) for i, r in rows if len(r) != len(columns))
        raise _Bad(f"{len(r)} values for {len(columns)} columns", i, min(len(r), len(columns)) - 1)
    if len(widths) > 1:
        raise _Bad("rows must all have the same, non-zero number of columns")
    width = len(columns) if columns is not None else len(rows[0][1])
    values = np.array([[_number(c, i, j, columns) for j, c in enumerate(r)] for i, r in rows],
                      dtype=float).reshape(len(rows), width)
    return Table(columns, values, tuple(i for i, _ in rows), header)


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
    # zipfile raises RuntimeError, or a subclass of it, for a compression method it does not support
    # (lzma-in-zip variants, deflate64) and for an encrypted member: a file hilo cannot read, reported like any
    # other unreadable archive
    except (OSError, ValueError, EOFError, RuntimeError, zipfile.BadZipFile, zipfile.LargeZipFile) as e:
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


def read_binary(full: Path) -> bytes:
    """The bytes of a file, at most MAX_BINARY_BYTES (checked before and while reading: it may grow)."""
    try:
        size = full.stat().st_size
        if size > MAX_BINARY_BYTES:
            raise _Bad(f"the file is {size} bytes; at most {MAX_BINARY_BYTES}")
        with open(full, "rb") as fh:
            data = fh.read(MAX_BINARY_BYTES + 1)
    except OSError as e:
        raise _Bad(f"cannot read it: {e.strerror or e}") from None
    if len(data) > MAX_BINARY_BYTES:
        raise _Bad(f"the file is more than {MAX_BINARY_BYTES} bytes")
    return data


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
        i, j = np.argwhere(~np.isfinite(table.values))[0]
        named = f" (column {table.columns[j][:40]})" if table.columns else ""
        raise _Bad(f"{float(table.values[i, j])!r} is not a finite number{named}",
                   table.lines[i] if table.lines else None, int(j), text="it holds NaN or infinite values")
    return table


class DataFiles:
    """The contents of every file a spec names, by the spec path of the value that named it."""

    def __init__(self, tables: dict[tuple, Table] | None = None, blobs: dict[tuple, bytes] | None = None):
        self._tables = dict(tables or {})
        self._blobs = dict(blobs or {})

    @classmethod
    def read(cls, refs: list[DataRef], base_dir: Path, smap: SourceMap) -> "DataFiles":
        tables, blobs = {}, {}
        for ref in refs:
            where = ref.path + (ref.key,)
            full = resolve(ref.name, base_dir, smap, where)
            try:
                if ref.kind == "binary":
                    blobs[where] = read_binary(full)
                else:
                    tables[ref.path] = read_data(full, ref)
            except _Bad as e:
                raise SpecError(f"{ref.name}: {e}", smap.locate(where), dotted(where)) from None
        return cls(tables, blobs)

    def binary(self, path: tuple) -> bytes:
        """The bytes of the file named at ``path`` (the spec path of the file's name, e.g. learned.f.onnx)."""
        return self._blobs[tuple(path)]

    def matrix(self, path: tuple) -> np.ndarray:
        """The numbers of the file named at ``path`` (a {file: ...} value), as a 2-d array."""
        return self._tables[tuple(path)].values

    def table(self, path: tuple) -> dict[str, np.ndarray]:
        """Column name -> values of the table named at ``path`` (a {table: ...} value), in the file's order."""
        t = self._tables[tuple(path)]
        return {name: t.values[:, j] for j, name in enumerate(t.columns)}

    def row_name(self, path: tuple, row: int) -> str:
        """Where data row ``row`` (0-based) of the file named at ``path`` lies, for messages: 'line N' of a CSV
        file, 'row N' of an NPZ archive."""
        lines = self._tables[tuple(path)].lines
        return f"line {lines[row]}" if lines else f"row {row + 1}"


@dataclass(frozen=True)
class GivenFile:
    """A table named on the command line (`hilo estimate --data`): the name as given, the file it is, its numbers;
    ``at`` locates a cell at the file's own line and column."""

    shown: str
    full: Path
    table: Table

    def at(self, row: int | None = None, field: int = 0) -> Location:
        """file:line:column of the cell ``field`` (0-based) of data row ``row`` (None: the header)."""
        t = self.table
        line = t.header if row is None else (t.lines[row] if t.lines else None)
        return cell_location(self.full, self.shown, line, field)


def cell_location(full: Path, shown: str, line: int | None, field: int | None) -> Location:
    """The Location of cell ``field`` (0-based) on ``line`` of a CSV file: its column is the character where the
    cell's text starts (exact for cells without quotes)."""
    if line is None:
        return Location(shown)
    try:
        with open(full, newline="", encoding="utf-8") as fh:
            text = next((x for i, x in enumerate(fh, 1) if i == line), "")
    except (OSError, UnicodeDecodeError):
        return Location(shown, line)
    cells = next(csv.reader([text.rstrip("\r\n")]), [])
    k = min(field or 0, max(len(cells) - 1, 0))
    column = 1 + sum(len(c) + 1 for c in cells[:k])
    if k < len(cells):
        column += len(cells[k]) - len(cells[k].lstrip())
    return Location(shown, line, column)


def read_given(given: Path, base_dir: Path, flag: str) -> GivenFile:
    """The table in the file ``given`` on the command line (a path from the current folder); like every file a spec
    reads it must lie in the spec's folder ``base_dir`` or below. Every problem is a SpecError: at ``flag`` for the
    path, at the file's line and column for what is inside it."""
    shown = str(given)
    full = _inside(Path(given), base_dir, shown, Location(f"{flag} {shown}"), None,
                   "the path is relative to the current folder",
                   "hilo reads data only from the spec's folder and below: put the file there")
    try:
        table = read_data(full, DataRef((), "file", shown, "table"))
    except _Bad as e:
        raise SpecError(e.bare, cell_location(full, shown, e.line, e.field)) from None
    return GivenFile(shown, full, table)
