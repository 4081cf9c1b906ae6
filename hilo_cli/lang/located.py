"""Equation strings that sit in a spec: parse and check them, turning a ParseError at a character offset
into a SpecError at the file, line and column of that character."""

from __future__ import annotations

from hilo_cli.errors import ParseError, SpecError, dotted
from hilo_cli.lang.functions import BUILTINS, FunctionTable
from hilo_cli.lang.nodes import Node
from hilo_cli.lang.parser import parse_expression
from hilo_cli.lang.translate import check_names
from hilo_cli.load.source_map import SourceMap


def located(err: ParseError, smap: SourceMap, path: tuple, text: str) -> SpecError:
    return SpecError(err.message, smap.locate(path, err.offset, text), dotted(path), hint=err.hint)


def parse_at(text: str, smap: SourceMap, path: tuple) -> Node:
    """Parse one expression string that sits at ``path`` in the spec."""
    try:
        return parse_expression(text)
    except ParseError as e:
        raise located(e, smap, path, text) from None


def check_at(node: Node, known, smap: SourceMap, path: tuple, text: str, what: str = "name",
             functions: FunctionTable = BUILTINS) -> None:
    """check_names for the expression at ``path``, located."""
    try:
        check_names(node, known, what, functions)
    except ParseError as e:
        raise located(e, smap, path, text) from None
