"""The errors hilo reports. Every error meant for a user is a HiloError: the command line prints its
``format()`` as one paragraph, without a traceback, and exits with its ``exit_code``; anything else that
escapes is an internal error (exit code 3, the traceback written to a file).

    HiloError             exit 1 unless a subclass says otherwise
      SpecError           exit 2: what the user wrote is wrong (also a ValueError), located at file:line:column
        SpecErrors        several independent SpecErrors found in one pass, one line each
      ParseError          an equation string that does not parse, at a character offset (also a ValueError);
                          the builders turn it into a located SpecError
      LinkError           exit 1: a board did not answer over the serial line
      BoardError          exit 1: an emulated board could not be built or started
      ToolchainError      exit 1: the C compiler (or another tool hilo runs) is missing or failed
"""

from __future__ import annotations

import re
from dataclasses import dataclass

EXIT_RUN_FAILED = 1
EXIT_SPEC_ERROR = 2
EXIT_INTERNAL_ERROR = 3
EXIT_INTERRUPTED = 130  # 128 + SIGINT
EXIT_TERMINATED = 143  # 128 + SIGTERM


_BREAKS = re.compile(r"[\x00-\x1f\x7f\x85\u2028\u2029]")


def one_line(text: str) -> str:
    """``text`` with control characters and line breaks written as escapes (a form feed as \\x0c), so that
    a value from a spec or a file name can never split a message over lines."""
    return _BREAKS.sub(lambda m: m.group().encode("unicode_escape").decode("ascii"), text)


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


class HiloError(Exception):
    """The root of every error hilo reports to a user."""

    exit_code = EXIT_RUN_FAILED

    def format(self) -> str:
        return str(self)


class SpecError(HiloError, ValueError):
    """An error in what the user wrote. Printed as one paragraph, exit code 2, never with a traceback.

    ``path`` is the dotted spec path (``model.inputs.delta.max``), ``hint`` says what to do about it.
    """

    exit_code = EXIT_SPEC_ERROR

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
        return one_line(text)

    def __str__(self) -> str:
        return self.format()


class SpecErrors(SpecError):
    """Several independent spec errors found in one pass; each is printed on its own line."""

    def __init__(self, errors: list[SpecError]):
        self.errors = errors
        super().__init__(errors[0].message, errors[0].location, errors[0].path, errors[0].hint)

    def format(self) -> str:
        return "\n".join(e.format() for e in self.errors)


def rebase(e: SpecError, root: str, prefix: str) -> SpecError:
    """``e`` (and each of SpecErrors) with its dotted path under ``root`` moved under ``prefix``: the errors of
    a section that builders address by another root (a teacher's controller, built as 'controller')."""
    for err in (e.errors if isinstance(e, SpecErrors) else [e]):
        if err.path and (err.path == root or err.path.startswith(root + ".") or err.path.startswith(root + "[")):
            err.path = prefix + err.path[len(root):]
    return e


class ParseError(HiloError, ValueError):
    """An error at a character offset inside an equation string."""

    exit_code = EXIT_SPEC_ERROR

    def __init__(self, message: str, offset: int, hint: str | None = None):
        super().__init__(message)
        self.message = message
        self.offset = offset
        self.hint = hint


class LinkError(HiloError):
    """The board did not answer (a clear, one-paragraph reason)."""


class BoardError(HiloError):
    """The emulated board could not be built or started (what is missing and how to get it)."""


class ToolchainError(HiloError):
    """A tool hilo runs (the C compiler) is missing or failed; the message says which and what it printed."""


class CodeTooLarge(ToolchainError):
    """Generated C too large for auto to wait for its compiler (the message gives the size); auto runs uncompiled."""


class Terminated(KeyboardInterrupt):
    """SIGTERM outside the loop (the loop itself finishes its step first): a clean stop, exit 143."""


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
