"""`hilo schema` and `hilo docs`: the JSON Schema and the spec reference, written from the spec models."""

from __future__ import annotations

from pathlib import Path

import typer


def schema_command(out: Path = typer.Option(Path("schemas/hilo.schema.json"), "--out",
                                            help="Where to write it.")) -> None:
    """Write the JSON Schema of specs.

    Editors use it for completion and hover help."""
    from hilo_cli.output.schema import json_schema

    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json_schema(), encoding="utf-8")
    typer.echo(f"wrote {out}")


def docs_command(out: Path = typer.Option(Path("docs/spec-reference.md"), "--out",
                                          help="Where to write it.")) -> None:
    """Write the spec reference (Markdown).

    Generated from the field descriptions of the spec models."""
    from hilo_cli.output.spec_docs import markdown_reference

    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(markdown_reference(), encoding="utf-8")
    typer.echo(f"wrote {out}")
