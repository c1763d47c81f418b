"""The one error family a user sees: positioned diagnostics, and errors about data files.

A diagnostic formats as docs/language.md fixes it::

    FILE:LINE:COL: error: MESSAGE
        the source line
        ^^^^
    hint: did you mean `obstacle`?
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Literal


@dataclass(frozen=True, slots=True)
class Span:
    """Where a node stands in its source: 1-based line and column, end exclusive."""

    line: int = 1
    column: int = 1
    end_line: int = 1
    end_column: int = 1


NO_SPAN = Span()


Severity = Literal["error", "warning"]


@dataclass(frozen=True, slots=True)
class Diagnostic:
    filename: str
    line: int
    column: int
    message: str
    hint: str | None = None
    severity: Severity = "error"
    source_line: str | None = None
    width: int = 1

    def format(self) -> str:
        head = f"{self.filename}:{self.line}:{self.column}: {self.severity}: {self.message}"
        parts = [head]
        if self.source_line is not None:
            text = self.source_line.rstrip("\r\n").expandtabs(1)
            parts.append("    " + text)
            room = max(1, len(text) - (self.column - 1))
            parts.append("    " + " " * (self.column - 1) + "^" * max(1, min(self.width, room)))
        if self.hint:
            parts.append(f"hint: {self.hint}")
        return "\n".join(parts)

    @property
    def sort_key(self) -> tuple[str, int, int]:
        return (self.filename, self.line, self.column)


def diagnostic_at(
    source: str,
    filename: str,
    span: Span,
    message: str,
    hint: str | None = None,
    severity: Severity = "error",
) -> Diagnostic:
    """A diagnostic pointing at `span` in `source`, carrying the line it points into."""
    lines = source.splitlines()
    line = min(max(span.line, 1), max(len(lines), 1))
    source_line = lines[line - 1] if lines else ""
    width = span.end_column - span.column if span.end_line == span.line else len(source_line) - span.column + 1
    return Diagnostic(filename, line, max(span.column, 1), message, hint, severity, source_line, max(width, 1))


class ShieldlangError(Exception):
    """Base of every error shieldlang reports to a user (never a traceback)."""


class SpecError(ShieldlangError):
    """One or more errors in a spec. The first one's fields are exposed directly."""

    def __init__(self, diagnostics: Sequence[Diagnostic] | Diagnostic) -> None:
        if isinstance(diagnostics, Diagnostic):
            diagnostics = [diagnostics]
        self.diagnostics: tuple[Diagnostic, ...] = tuple(sorted(diagnostics, key=lambda d: d.sort_key))
        if not self.diagnostics:
            raise ValueError("SpecError needs at least one diagnostic")
        super().__init__(self.format())

    @property
    def first(self) -> Diagnostic:
        return self.diagnostics[0]

    @property
    def filename(self) -> str:
        return self.first.filename

    @property
    def line(self) -> int:
        return self.first.line

    @property
    def column(self) -> int:
        return self.first.column

    @property
    def message(self) -> str:
        return self.first.message

    @property
    def hint(self) -> str | None:
        return self.first.hint

    def format(self) -> str:
        return "\n".join(d.format() for d in self.diagnostics)

    def __str__(self) -> str:
        return self.format()


class DataError(ShieldlangError):
    """A file or value that is not what it should be: an artifact, an argument, a Q-table.

    Formats as `WHERE: error: MESSAGE` and a hint line, like a diagnostic without a position.
    """

    def __init__(self, message: str, hint: str | None = None, where: str | None = None) -> None:
        self.message = message
        self.hint = hint
        self.where = where
        super().__init__(self.format())

    def format(self) -> str:
        head = f"{self.where}: error: {self.message}" if self.where else f"error: {self.message}"
        return head + (f"\nhint: {self.hint}" if self.hint else "")

    def __str__(self) -> str:
        return self.format()


def format_all(diagnostics: Iterable[Diagnostic]) -> str:
    return "\n".join(d.format() for d in sorted(diagnostics, key=lambda d: d.sort_key))


def closest(word: str, candidates: Iterable[str], *, cutoff: float = 0.6) -> str | None:
    """The candidate nearest to `word` (case folded when no exact-case match is close), if any.

    The one "did you mean" search of the project: the checker, the gym world, the conditions,
    the agents and the command line all ask here, so they agree on what counts as close.
    """
    import difflib

    pool = sorted(set(candidates))
    match = difflib.get_close_matches(word, pool, n=1, cutoff=cutoff)
    if match:
        return match[0]
    folded = {c.lower(): c for c in pool}
    match = difflib.get_close_matches(word.lower(), list(folded), n=1, cutoff=cutoff)
    return folded[match[0]] if match else None


def did_you_mean(word: str, candidates: Iterable[str], *, known: str | None = None, cutoff: float = 0.6) -> str | None:
    """A hint: "did you mean `x`?", else (when `known` names them) the list of valid words."""
    pool = sorted(set(candidates))
    match = closest(word, pool, cutoff=cutoff)
    if match is not None:
        return f"did you mean `{match}`?"
    if known and pool:
        return f"{known}: " + ", ".join(f"`{c}`" for c in pool)
    return None
