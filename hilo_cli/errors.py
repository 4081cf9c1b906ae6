"""The one error type a user ever sees: a problem in a spec, located at file:line:column."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Location:
    """A place in a source file; line and column are 1-based."""

    file: str
    line: int | None = None
    column: int | None = None

    def __str__(self) -> str:
        if self.line is None:
            return self.file
        if self.column is None:
            return f"{self.file}:{self.line}"
        return f"{self.file}:{self.line}:{self.column}"


class SpecError(Exception):
    """An error in what the user wrote. Printed as one paragraph, exit code 2, never with a traceback.

    ``path`` is the dotted spec path (``model.inputs.delta.max``), ``hint`` says what to do about it.
    """

    def __init__(self, message: str, location: Location | None = None, path: str | None = None,
                 hint: str | None = None):
        super().__init__(message)
        self.message = message
        self.location = location
        self.path = path
        self.hint = hint

    def format(self) -> str:
        head = f"{self.location}: " if self.location is not None else ""
        where = f"{self.path}: " if self.path else ""
        text = f"{head}{where}{self.message}"
        if self.hint:
            text += f" (hint: {self.hint})"
        return text

    def __str__(self) -> str:
        return self.format()


class SpecErrors(SpecError):
    """Several independent spec errors found in one pass; each is printed on its own line."""

    def __init__(self, errors: list[SpecError]):
        self.errors = errors
        super().__init__(errors[0].message, errors[0].location, errors[0].path, errors[0].hint)

    def format(self) -> str:
        return "\n".join(e.format() for e in self.errors)


def dotted(path) -> str:
    """('model', 'inputs', 'a', 'max') -> 'model.inputs.a.max'; list indices as [i]."""
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def suggest(name: str, candidates) -> str | None:
    """A 'did you mean' hint for a misspelled name, or None."""
    import difflib

    best = difflib.get_close_matches(name, list(candidates), n=1, cutoff=0.6)
    return f"did you mean '{best[0]}'?" if best else None
