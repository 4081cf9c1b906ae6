"""Where every value of a loaded spec came from: file, line and column by spec path, so that any later stage
can point at what the user must look at (also inside an equation string, and for values set with --set)."""

from __future__ import annotations

from dataclasses import dataclass

from hilo_cli.errors import Location

PathT = tuple  # tuple of str keys and int indices


@dataclass
class NodeInfo:
    line: int  # 1-based
    column: int  # 1-based
    style: str | None = None  # YAML scalar style: None (plain), "'", '"', '|', '>'
    block_indent: int | None = None  # 0-based column of the content of a literal block scalar


class SourceMap:
    """Positions of values and keys by spec path, and string-offset mapping for equations."""

    def __init__(self, file: str, text: str = ""):
        self.file = file
        self.lines = text.splitlines()
        self.values: dict[PathT, NodeInfo] = {}
        self.keys: dict[PathT, NodeInfo] = {}
        self.overrides: dict[PathT, str] = {}

    def _override(self, path: PathT) -> str | None:
        for n in range(len(path), -1, -1):
            if path[:n] in self.overrides:
                return self.overrides[path[:n]]
        return None

    def _nearest(self, table: dict, path: PathT) -> NodeInfo | None:
        for n in range(len(path), -1, -1):
            if path[:n] in table:
                return table[path[:n]]
        return None

    def locate(self, path: PathT, offset: int | None = None, value: str | None = None,
               key: bool = False) -> Location:
        """Where the value at ``path`` (or its key) is; with ``offset``, the character inside a string."""
        over = self._override(tuple(path))
        if over is not None:
            return Location(f"--set {over}")
        info = None
        if key:
            info = self.keys.get(tuple(path))
        if info is None:
            info = self._nearest(self.values, tuple(path))
        if info is None:
            return Location(self.file)
        if offset is None or value is None:
            return Location(self.file, info.line, info.column)
        if info.style == "|" and info.block_indent is not None:
            line_idx = value.count("\n", 0, offset)
            col = offset - (value.rfind("\n", 0, offset) + 1)
            return Location(self.file, info.line + 1 + line_idx, info.block_indent + col + 1)
        if "\n" not in value[:offset] and info.style in (None, "'", '"'):
            quote = 1 if info.style in ("'", '"') else 0
            return Location(self.file, info.line, info.column + quote + offset)
        return Location(self.file, info.line, info.column)


class RebasedMap(SourceMap):
    """The positions of a section that builders address by another root: the builders of a model address
    ('model', ...), and an inline plant under simulation.plant is located through this view."""

    def __init__(self, inner: SourceMap, root: str, prefix: PathT):
        self.__dict__.update(inner.__dict__)
        self._inner, self._root, self._prefix = inner, root, tuple(prefix)

    def locate(self, path: PathT, offset: int | None = None, value: str | None = None,
               key: bool = False) -> Location:
        path = tuple(path)
        if path[:1] == (self._root,):
            path = self._prefix + path[1:]
        return self._inner.locate(path, offset, value, key)
