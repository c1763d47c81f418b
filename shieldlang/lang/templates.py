"""The one parser of explanation templates: the checker and the runtime renderer both ask here,
so a template the checker accepts always renders, and one it refuses is never rendered.

`{name}` is a placeholder (exactly a name of PLACEHOLDERS, no spaces inside the braces),
`{{` and `}}` are literal braces; `\\{` and `\\}` are refused with a hint (they are not escapes).
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass

from shieldlang.errors import closest
from shieldlang.lang.spec import PLACEHOLDERS

_TOKEN = re.compile(r"\\[{}]|\{\{|\}\}|\{([^{}]*)\}|[{}]")


@dataclass(frozen=True, slots=True)
class TemplateProblem:
    """What is wrong with a template, and where: `start`, `end` index the decoded text."""

    code: str
    message: str
    hint: str | None
    start: int
    end: int


@dataclass(frozen=True, slots=True)
class ParsedTemplate:
    """Literal text and placeholder names, alternating (literal first; one more literal than names)."""

    literals: tuple[str, ...]
    names: tuple[str, ...]

    def render(self, values: Mapping[str, str]) -> str:
        parts = [self.literals[0]]
        for name, literal in zip(self.names, self.literals[1:]):
            parts.append(values[name])
            parts.append(literal)
        return "".join(parts)


def parse_template(text: str) -> ParsedTemplate | TemplateProblem:
    """The template split once, or its first problem (a template is short: the first is enough)."""
    literals: list[str] = []
    names: list[str] = []
    current: list[str] = []
    position = 0
    for match in _TOKEN.finditer(text):
        current.append(text[position : match.start()])
        position = match.end()
        token = match.group(0)
        if token in ("{{", "}}"):
            current.append(token[0])
        elif token.startswith("\\"):
            doubled = token[1] * 2
            return TemplateProblem(
                "template-backslash-brace",
                f"`{token}` is not an escape in a template",
                f"write `{doubled}` for a literal `{token[1]}`",
                match.start(),
                match.end(),
            )
        elif token == "{":
            return TemplateProblem(
                "template-unclosed-brace",
                "unclosed `{` in this template",
                "close the placeholder with `}`, or write `{{` for a literal brace",
                match.start(),
                match.end(),
            )
        elif token == "}":
            return TemplateProblem(
                "template-stray-brace", "a `}` with no `{` before it", "write `}}` for a literal brace", match.start(), match.end()
            )
        else:
            name = match.group(1)
            if name not in PLACEHOLDERS:
                if name.strip() in PLACEHOLDERS:
                    hint: str | None = f"write `{{{name.strip()}}}`, without spaces inside the braces"
                else:
                    close = closest(name, PLACEHOLDERS, cutoff=0.5)
                    hint = f"did you mean `{{{close}}}`?" if close else "placeholders: " + ", ".join(f"{{{p}}}" for p in PLACEHOLDERS)
                return TemplateProblem(
                    "template-unknown-placeholder", f"unknown placeholder `{{{name}}}`", hint, match.start(), match.end()
                )
            literals.append("".join(current))
            current = []
            names.append(name)
    current.append(text[position:])
    literals.append("".join(current))
    return ParsedTemplate(tuple(literals), tuple(names))
