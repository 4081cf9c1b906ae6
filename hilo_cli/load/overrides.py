"""``--set a.b[0].c=value`` overrides, applied to loaded spec data before validation; values are read as YAML
(scalars or flow collections) and errors point at the --set they came from."""

from __future__ import annotations

import re
from typing import Any

from hilo_cli.errors import Location, SpecError
from hilo_cli.load.source_map import SourceMap
from hilo_cli.load.yaml_reader import parse_text

_PATH_PART = re.compile(r"([A-Za-z_][A-Za-z0-9_\-]*)|\[(\d+)\]")


def _split_path(dotted: str) -> list:
    parts: list = []
    for chunk in dotted.split("."):
        pos = 0
        while pos < len(chunk):
            m = _PATH_PART.match(chunk, pos)
            if not m:
                raise SpecError(f"cannot read the path '{dotted}'", Location(f"--set {dotted}"),
                                hint="write it as section.key or section.list[0].key")
            parts.append(m.group(1) if m.group(1) is not None else int(m.group(2)))
            pos = m.end()
    return parts


def apply_overrides(data: Any, smap: SourceMap, overrides: list[str]) -> Any:
    """Apply ``--set a.b.c=value`` overrides; values are read as YAML scalars or flow collections."""
    for item in overrides:
        if "=" not in item:
            raise SpecError("an override is written KEY=VALUE", Location(f"--set {item}"),
                            hint="for example --set controller.horizon=30")
        dotted, raw = item.split("=", 1)
        parts = _split_path(dotted.strip())
        if not parts:
            raise SpecError("empty key", Location(f"--set {item}"))
        value, _ = parse_text(raw if raw.strip() else "''", f"--set {item}")
        if not isinstance(data, dict):
            raise SpecError("the spec is not a mapping", Location(smap.file))
        node = data
        for i, part in enumerate(parts[:-1]):
            nxt = parts[i + 1]
            if isinstance(node, dict):
                if part not in node or node[part] is None:
                    node[part] = [] if isinstance(nxt, int) else {}
                node = node[part]
            elif isinstance(node, list) and isinstance(part, int) and part < len(node):
                node = node[part]
            else:
                raise SpecError(f"'{'.'.join(map(str, parts[:i + 1]))}' does not name a place in the spec",
                                Location(f"--set {item}"))
        last = parts[-1]
        if isinstance(node, dict) and isinstance(last, str):
            node[last] = value
        elif isinstance(node, list) and isinstance(last, int) and last < len(node):
            node[last] = value
        else:
            raise SpecError(f"'{dotted}' does not name a place in the spec", Location(f"--set {item}"))
        smap.overrides[tuple(parts)] = item
    return data
