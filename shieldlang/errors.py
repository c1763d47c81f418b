"""The one error family a user sees: positioned diagnostics, and errors about data files.

A diagnostic formats as docs/language.md fixes it::

    FILE:LINE:COL: error: MESSAGE
        the source line
        ^^^^
    hint: did you mean `obstacle`?

Every diagnostic and data error carries a stable `code` ("unknown-label", "syntax", ...) that
tests and tools key on; the text a user reads may improve, the code does not change. Everything
printed passes through `printable`, so a control character or a bidirectional-text mark in a
spec (a comment, a string, a name) is shown escaped, never sent raw to the terminal.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any, Literal


@dataclass(frozen=True, slots=True)
class Span:
    """Where a node stands in its source: 1-based line and column, end exclusive."""

    line: int = 1
    column: int = 1
    end_line: int = 1
    end_column: int = 1


NO_SPAN = Span()


Severity = Literal["error", "warning"]

#: Marks that reorder text on a terminal (Trojan Source): shown escaped and warned about.
BIDI_MARKS = frozenset("\u061c\u200e\u200f\u202a\u202b\u202c\u202d\u202e\u2066\u2067\u2068\u2069")


def _escape_table() -> dict[int, str]:
    table = {code: f"\\x{code:02x}" for code in [*range(0x00, 0x20), 0x7F, *range(0x80, 0xA0)]}
    table[ord("\t")] = " "
    table.update({ord(mark): f"\\u{ord(mark):04x}" for mark in BIDI_MARKS})
    table.update({code: f"\\u{code:04x}" for code in (0x2028, 0x2029, 0xFEFF)})
    return table


_ESCAPES = _escape_table()
_LAYOUT_ESCAPES = {code: shown for code, shown in _ESCAPES.items() if code not in (ord("\n"), ord("\t"))}


def printable(text: str, *, keep_layout: bool = False) -> str:
    """`text` safe for a terminal: control characters and bidi marks as `\\x1b`-style escapes
    (a tab as one space, so columns still count characters), lone surrogates as `\\udXXX`.
    `keep_layout` keeps newlines and tabs (a whole file shown on a terminal)."""
    shown = text.translate(_LAYOUT_ESCAPES if keep_layout else _ESCAPES)
    if not shown.isascii():
        shown = shown.encode("utf-8", "backslashreplace").decode("utf-8")
    return shown


#: A source line longer than this is cut around the column it points at.
MAX_SHOWN_LINE = 100
#: At most this many diagnostics are printed; the rest are counted ("... and 39,990 more").
MAX_SHOWN_DIAGNOSTICS = 25


def _excerpt(line: str, column: int, width: int) -> tuple[str, int, int]:
    """The part of `line` shown (escaped), the caret's offset in it and the caret's width."""
    start = 0
    end = len(line)
    if len(line) > MAX_SHOWN_LINE:
        start = max(0, min(column - 1 - MAX_SHOWN_LINE // 3, len(line) - MAX_SHOWN_LINE))
        end = start + MAX_SHOWN_LINE
    before = printable(line[start : max(start, column - 1)])
    marked = printable(line[max(start, column - 1) : min(end, column - 1 + width)])
    after = printable(line[min(end, column - 1 + width) : end])
    prefix = "..." if start > 0 else ""
    suffix = "..." if end < len(line) else ""
    return prefix + before + marked + after + suffix, len(prefix) + len(before), max(1, len(marked))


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
    #: Stable name of the problem ("unknown-label"); docs/language.md lists them.
    code: str = "unclassified"

    def format(self) -> str:
        head = f"{_shown_name(self.filename)}:{self.line}:{self.column}: {self.severity}: {printable(self.message)}"
        parts = [head]
        if self.source_line is not None:
            text = self.source_line.rstrip("\r\n")
            shown, offset, width = _excerpt(text, self.column, max(1, self.width))
            parts.append("    " + shown)
            parts.append("    " + " " * offset + "^" * width)
        if self.hint:
            parts.append(f"hint: {printable(self.hint)}")
        return "\n".join(parts)

    @property
    def sort_key(self) -> tuple[str, int, int]:
        return (self.filename, self.line, self.column)


def _shown_name(name: str) -> str:
    """A file name as printed: escaped, and cut in the middle when absurdly long."""
    shown = printable(name)
    return shown if len(shown) <= 200 else shown[:90] + "..." + shown[-90:]


@functools.lru_cache(maxsize=8)
def _source_lines(source: str) -> list[str]:
    """The lines of a source, split once (a str caches its hash, so a hit costs no rescan).

    Split at "\\n" only, as the lexer counts lines: `splitlines` would also split at a form feed
    or U+2028 and quote the wrong line."""
    lines = source.split("\n")
    return lines[:-1] if lines and lines[-1] == "" else lines


def diagnostic_at(
    source: str,
    filename: str,
    span: Span,
    message: str,
    hint: str | None = None,
    severity: Severity = "error",
    code: str = "unclassified",
) -> Diagnostic:
    """A diagnostic pointing at `span` in `source`, carrying the line it points into."""
    lines = _source_lines(source)
    line = min(max(span.line, 1), max(len(lines), 1))
    source_line = lines[line - 1] if lines else ""
    width = span.end_column - span.column if span.end_line == span.line else len(source_line) - span.column + 1
    return Diagnostic(filename, line, max(span.column, 1), message, hint, severity, source_line, max(width, 1), code)


class ShieldlangError(Exception):
    """Base of every error shieldlang reports to a user (never a traceback)."""

    code: str = "unclassified"


class SpecError(ShieldlangError):
    """One or more errors in a spec. The first one's fields are exposed directly.

    Pickles with every diagnostic (the experiment's process pool sends errors back)."""

    def __init__(self, diagnostics: Sequence[Diagnostic] | Diagnostic) -> None:
        if isinstance(diagnostics, Diagnostic):
            diagnostics = [diagnostics]
        self.diagnostics: tuple[Diagnostic, ...] = tuple(sorted(diagnostics, key=lambda d: d.sort_key))
        if not self.diagnostics:
            raise ValueError("SpecError needs at least one diagnostic")
        super().__init__(self.first.message)

    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        return (type(self), (self.diagnostics,))

    @property
    def first(self) -> Diagnostic:
        return self.diagnostics[0]

    @property
    def code(self) -> str:  # type: ignore[override]
        return self.first.code

    @property
    def codes(self) -> tuple[str, ...]:
        """The code of every diagnostic, in order."""
        return tuple(d.code for d in self.diagnostics)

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
        return format_all(self.diagnostics)

    def __str__(self) -> str:
        return self.format()


class DataError(ShieldlangError):
    """A file or value that is not what it should be: an artifact, an argument, a Q-table.

    Formats as `WHERE: error: MESSAGE` and a hint line, like a diagnostic without a position.
    """

    def __init__(self, message: str, hint: str | None = None, where: str | None = None, code: str = "unclassified") -> None:
        self.message = message
        self.hint = hint
        self.where = where
        self.code = code
        super().__init__(message)

    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        return (type(self), (self.message, self.hint, self.where, self.code))

    def format(self) -> str:
        message = printable(self.message)
        head = f"{_shown_name(self.where)}: error: {message}" if self.where else f"error: {message}"
        return head + (f"\nhint: {printable(self.hint)}" if self.hint else "")

    def __str__(self) -> str:
        return self.format()


def format_all(diagnostics: Iterable[Diagnostic], limit: int = MAX_SHOWN_DIAGNOSTICS) -> str:
    """Diagnostics in position order, at most `limit` of them, then how many were left out."""
    ordered = sorted(diagnostics, key=lambda d: d.sort_key)
    shown = [d.format() for d in ordered[:limit]]
    if len(ordered) > limit:
        shown.append(f"... and {len(ordered) - limit:,} more")
    return "\n".join(shown)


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
