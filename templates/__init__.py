"""The Jinja templates of `hilo codegen`, installed as the package data hilo_cli.templates (pyproject.toml)."""
