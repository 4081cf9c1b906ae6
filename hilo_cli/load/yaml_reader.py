"""Load a spec file (YAML or JSON) into plain Python data plus a source map of file:line:column.

YAML is read with a resolver of its own (the YAML 1.2 core schema: ``1e-3`` is a number, ``on``/``no`` are
strings) and constructed by hand from the node graph, so that:

* no tag can build a Python object (only the standard scalar, sequence and mapping tags are accepted);
* duplicate keys are errors;
* alias expansion is bounded (a "billion laughs" file fails fast) and recursive aliases are rejected;
* every value and every key keeps its position, for errors that point where the user must look.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any

import yaml
from yaml.composer import Composer
from yaml.nodes import MappingNode, Node, ScalarNode, SequenceNode
from yaml.parser import Parser
from yaml.reader import Reader
from yaml.resolver import BaseResolver
from yaml.scanner import Scanner

from hilo_cli.errors import Location, SpecError
from hilo_cli.load.source_map import NodeInfo, PathT, SourceMap

MAX_FILE_BYTES = 5_000_000
MAX_NODES = 200_000  # values constructed, aliases expanded; a real spec has a few hundred
MAX_DEPTH = 64


class _Resolver(BaseResolver):
    """YAML 1.2 core schema for plain scalars."""


_Resolver.yaml_implicit_resolvers = {}
_Resolver.add_implicit_resolver(
    "tag:yaml.org,2002:bool", re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$"), list("tTfF"))
_Resolver.add_implicit_resolver(
    "tag:yaml.org,2002:int", re.compile(r"^(?:[-+]?[0-9]+|0o[0-7]+|0x[0-9a-fA-F]+)$"),
    list("-+0123456789"))
_Resolver.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?"
               r"|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$"),
    list("-+0123456789."))
_Resolver.add_implicit_resolver(
    "tag:yaml.org,2002:null", re.compile(r"^(?:~|null|Null|NULL|)$"), ["~", "n", "N", ""])


class _Composer(Reader, Scanner, Parser, Composer, _Resolver):
    def __init__(self, stream):
        Reader.__init__(self, stream)
        Scanner.__init__(self)
        Parser.__init__(self)
        Composer.__init__(self)
        _Resolver.__init__(self)


def _shown(value: str, width: int = 40) -> str:
    """A value quoted for a message, cut short when it is long."""
    return repr(value) if len(value) <= width else f"'{value[:width]}...' ({len(value)} characters)"


def _err(message: str, mark, file: str, hint: str | None = None) -> SpecError:
    loc = Location(file, mark.line + 1, mark.column + 1) if mark is not None else Location(file)
    return SpecError(message, loc, hint=hint)


class _Builder:
    """Constructs plain data from a composed YAML node graph, recording positions."""

    SCALAR_TAGS = {"tag:yaml.org,2002:str", "tag:yaml.org,2002:int", "tag:yaml.org,2002:float",
                   "tag:yaml.org,2002:bool", "tag:yaml.org,2002:null"}

    def __init__(self, smap: SourceMap):
        self.smap = smap
        self.count = 0
        self.active: set[int] = set()

    def build(self, node: Node, path: PathT, depth: int = 0) -> Any:
        self.count += 1
        if self.count > MAX_NODES:
            raise _err(f"the document expands to more than {MAX_NODES} values (an alias bomb?)",
                       node.start_mark, self.smap.file,
                       hint="aliases (*name) may repeat a block a few times, not exponentially")
        if depth > MAX_DEPTH:
            raise _err(f"nesting deeper than {MAX_DEPTH} levels", node.start_mark, self.smap.file)
        if id(node) in self.active:
            raise _err("recursive alias: a node contains itself", node.start_mark, self.smap.file)
        info = NodeInfo(node.start_mark.line + 1, node.start_mark.column + 1)
        if path not in self.smap.values:
            self.smap.values[path] = info
        if isinstance(node, ScalarNode):
            info.style = node.style
            if node.style == "|":
                info.block_indent = self._block_indent(node)
            return self._scalar(node)
        self.active.add(id(node))
        try:
            if isinstance(node, SequenceNode):
                if node.tag != "tag:yaml.org,2002:seq":
                    raise self._bad_tag(node)
                return [self.build(item, path + (i,), depth + 1) for i, item in enumerate(node.value)]
            if isinstance(node, MappingNode):
                if node.tag != "tag:yaml.org,2002:map":
                    raise self._bad_tag(node)
                out: dict[str, Any] = {}
                for knode, vnode in node.value:
                    if knode.tag == "tag:yaml.org,2002:merge" or (isinstance(knode, ScalarNode)
                                                                   and knode.style is None and knode.value == "<<"):
                        raise _err("merge keys ('<<') are not supported", knode.start_mark, self.smap.file,
                                   hint="write the keys out, or use an alias for a whole value")
                    if not isinstance(knode, ScalarNode):
                        raise _err("a mapping key must be a plain name", knode.start_mark, self.smap.file)
                    key = self._scalar(knode)
                    if not isinstance(key, str):
                        key = knode.value  # keys are names: `1: x` means the key "1"
                    if key in out:
                        first = self.smap.keys.get(path + (key,))
                        at = f" (first at line {first.line})" if first else ""
                        raise _err(f"duplicate key '{key}'{at}", knode.start_mark, self.smap.file,
                                   hint="each key may appear once in a mapping")
                    self.smap.keys[path + (key,)] = NodeInfo(knode.start_mark.line + 1,
                                                             knode.start_mark.column + 1)
                    out[key] = self.build(vnode, path + (key,), depth + 1)
                return out
        finally:
            self.active.discard(id(node))
        raise _err("unsupported YAML node", node.start_mark, self.smap.file)

    def _bad_tag(self, node: Node) -> SpecError:
        return _err(f"the tag '{node.tag}' is not allowed in a spec", node.start_mark, self.smap.file,
                    hint="specs hold only plain data: numbers, strings, lists and mappings")

    def _block_indent(self, node: ScalarNode) -> int | None:
        lines = self.smap.lines
        for ln in range(node.start_mark.line + 1, min(node.end_mark.line + 1, len(lines))):
            text = lines[ln]
            if text.strip():
                return len(text) - len(text.lstrip(" "))
        return None

    def _scalar(self, node: ScalarNode) -> Any:
        tag, v = node.tag, node.value
        if tag not in self.SCALAR_TAGS:
            raise self._bad_tag(node)
        if tag == "tag:yaml.org,2002:str":
            return v
        if tag == "tag:yaml.org,2002:null":
            return None
        if tag == "tag:yaml.org,2002:bool":
            if v.lower() not in ("true", "false"):
                raise _err(f"{_shown(v)} is not a boolean", node.start_mark, self.smap.file)
            return v.lower() == "true"
        if tag == "tag:yaml.org,2002:int":
            try:
                return int(v, 0) if v.startswith(("0o", "0x")) else int(v)
            except ValueError:
                raise _err(f"{_shown(v)} is not an integer Python can read", node.start_mark, self.smap.file) from None
        low = v.lower()
        if low.endswith(".inf"):
            return -math.inf if low.startswith("-") else math.inf
        if low == ".nan":
            return math.nan
        try:
            return float(v)
        except ValueError:
            raise _err(f"{_shown(v)} is not a number", node.start_mark, self.smap.file) from None


def _too_deep(text: str, file: str) -> Location:
    """Where the brackets of flow collections first nest deeper than MAX_DEPTH (quotes ignored), else 1:1."""
    depth, line, col = 0, 1, 0
    for ch in text:
        col += 1
        if ch == "\n":
            line, col = line + 1, 0
        elif ch in "[{":
            depth += 1
            if depth > MAX_DEPTH:
                return Location(file, line, col)
        elif ch in "]}":
            depth -= 1
    return Location(file, 1, 1)


def parse_text(text: str, file: str, json_mode: bool = False) -> tuple[Any, SourceMap]:
    """Parse spec text; ``file`` is only used in messages."""
    if json_mode:
        try:
            json.loads(text)
        except json.JSONDecodeError as e:
            raise SpecError(f"invalid JSON: {e.msg}", Location(file, e.lineno, e.colno),
                            hint="check commas, quotes and brackets near this place") from None
        except ValueError:  # a number of more digits than Python converts: the reader below locates it
            pass
        except RecursionError:
            raise SpecError(f"nesting deeper than {MAX_DEPTH} levels", _too_deep(text, file),
                            hint="a spec nests a few levels of mappings and lists") from None
        text = text.replace("\t", " ")  # valid JSON has no raw tab inside strings; YAML refuses tabs
    smap = SourceMap(file, text)
    try:
        loader = _Composer(text)
        try:
            node = loader.get_single_node()
        finally:
            loader.dispose()
    except yaml.reader.ReaderError as e:  # a control character (NUL, form feed, ...), also in a comment
        line = text.count("\n", 0, e.position) + 1
        column = e.position - (text.rfind("\n", 0, e.position) + 1) + 1
        raise SpecError(f"the character U+{e.character:04X} is not allowed in a spec (not even in a comment)",
                        Location(file, line, column), hint="remove it; a spec is plain text") from None
    except yaml.MarkedYAMLError as e:
        mark = e.problem_mark or e.context_mark
        msg = e.problem or "invalid YAML"
        if e.context:
            msg = f"{msg} ({e.context})"
        raise _err(f"YAML syntax error: {msg}", mark, file,
                   hint="check indentation (spaces, not tabs), colons and quotes") from None
    except yaml.YAMLError as e:
        raise SpecError(f"YAML error: {e}", Location(file)) from None
    except RecursionError:  # PyYAML composes nested collections recursively, before _Builder's depth check
        raise SpecError(f"nesting deeper than {MAX_DEPTH} levels", _too_deep(text, file),
                        hint="a spec nests a few levels of mappings and lists") from None
    if node is None:
        raise SpecError("the file is empty", Location(file, 1, 1), hint="a spec starts with 'hilo: 1'")
    data = _Builder(smap).build(node, ())
    return data, smap


def load_bytes(path: str | Path) -> tuple[Any, SourceMap, bytes]:
    """Read and parse a spec file (the format by the extension: .json, else YAML); also the bytes read, so
    that what is hashed is what was parsed."""
    p = Path(path)
    shown = str(path)
    try:
        if not p.exists():
            raise SpecError("no such file", Location(shown), hint="check the path of the spec")
        if not p.is_file():
            raise SpecError("not a file", Location(shown))
        if p.is_symlink() and not p.resolve().is_relative_to(p.parent.resolve()):
            raise SpecError("the spec is a link to a file outside its folder; hilo reads a spec only where it lies",
                            Location(shown), hint="copy the file here instead of linking to it")
        size = p.stat().st_size
        if size > MAX_FILE_BYTES:
            raise SpecError(f"the file is {size} bytes; a spec may be at most {MAX_FILE_BYTES}", Location(shown))
        raw = p.read_bytes()
    except OSError as e:
        raise SpecError(f"cannot read the spec: {e.strerror or e}", Location(shown)) from None
    try:
        text = raw.decode("utf-8").replace("\r\n", "\n").replace("\r", "\n")  # as text mode reads it
    except UnicodeDecodeError as e:
        raise SpecError(f"not UTF-8 text (byte {e.start})", Location(shown)) from None
    data, smap = parse_text(text, shown, json_mode=p.suffix.lower() == ".json")
    return data, smap, raw


def load_file(path: str | Path) -> tuple[Any, SourceMap]:
    """Read and parse a spec file; the format is chosen by the extension (.json, else YAML)."""
    data, smap, _ = load_bytes(path)
    return data, smap
