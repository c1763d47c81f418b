"""Text to syntax tree: the Lark parser, the tree builder, and the one place Lark errors become ours.

The builder (a Lark Transformer) only builds `shieldlang.lang.syntax` nodes and never raises; the few
structural problems it can see (a block given twice, no world) are collected by `parse` and
reported with the checker's errors in one `SpecError`.
"""

from __future__ import annotations

import difflib
import functools
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from importlib import resources
from typing import Any

from lark import Lark, Token, Transformer, Tree, v_args
from lark.exceptions import UnexpectedCharacters, UnexpectedEOF, UnexpectedInput, UnexpectedToken

from shieldlang.errors import Diagnostic, SpecError, diagnostic_at
from shieldlang.lang import syntax as ast
from shieldlang.lang.syntax import Span

# ------------------------------------------------------------------ the parser


@functools.cache
def grammar_text() -> str:
    return resources.files("shieldlang.lang").joinpath("grammar.lark").read_text(encoding="utf-8")


@functools.cache
def lark_parser(strict: bool = False) -> Lark:
    """Built once per process. `strict=True` (tests) also proves the grammar conflict-free."""
    return Lark(
        grammar_text(),
        parser="lalr",
        lexer="basic",
        start=["start", "preference_sentence"],
        propagate_positions=True,
        maybe_placeholders=True,
        strict=strict,
        cache=not strict,
    )


# ------------------------------------------------------------------ human names of terminals

#: What a user reads for each terminal. A test fails when a terminal of the grammar lacks one.
TERMINAL_NAMES: dict[str, str] = {
    "NAME": "a name",
    "INT": "a whole number",
    "SIGNED_NUMBER": "a number",
    "ESCAPED_STRING": 'a quoted string ("...")',
    "MAP_STRING": 'a map in triple quotes ("""...""")',
    "_NL": "end of line",
    "$END": "end of file",
    "LBRACE": "`{`",
    "RBRACE": "`}`",
    "LPAR": "`(`",
    "RPAR": "`)`",
    "COMMA": "`,`",
    "EQUALS": "`=`",
    "DOTDOT": "`..`",
    "COMMENT": "a comment",
    "WS_INLINE": "spaces",
}


@functools.cache
def keyword_terminals() -> dict[str, str]:
    """Keyword terminal name -> the word, read from the grammar (`NEVER: "never"`)."""
    words: dict[str, str] = {}
    for match in re.finditer(r'^([A-Z_]+)(?:\.\d+)?:\s*"([^"]+)"\s*$', grammar_text(), re.M):
        words[match.group(1)] = match.group(2)
    return words


def human_name(terminal: str) -> str:
    if terminal in TERMINAL_NAMES:
        return TERMINAL_NAMES[terminal]
    word = keyword_terminals().get(terminal)
    if word is not None:
        return f"`{word}`"
    return terminal.lower()


def describe_token(token: Token) -> str:
    if token.type == "$END":
        return "end of file"
    if token.type == "_NL":
        return "end of line" if "\n" in token.value or not token.value else "`;`"
    if token.type in keyword_terminals():
        return f"keyword `{token.value}`"
    if token.type == "NAME":
        return f"name `{token.value}`"
    if token.type in ("INT", "SIGNED_NUMBER"):
        return f"number `{token.value}`"
    if token.type == "ESCAPED_STRING":
        return f"string {token.value}"
    if token.type == "MAP_STRING":
        return "a map string"
    return human_name(token.type)


# ------------------------------------------------------------------ the builder


def _span(meta: Any) -> Span:
    if getattr(meta, "empty", True):
        return ast.NO_SPAN
    return Span(meta.line, meta.column, meta.end_line, meta.end_column)


def _token_span(token: Token) -> Span:
    return Span(token.line or 1, token.column or 1, token.end_line or 1, token.end_column or 1)


def _tokens(children: Iterable[Any], *types: str) -> list[Token]:
    return [c for c in children if isinstance(c, Token) and (not types or c.type in types)]


def _nodes(children: Iterable[Any], kind: type) -> list[Any]:
    return [c for c in children if isinstance(c, kind)]


_ESCAPES = {"n": "\n", "t": "\t", '"': '"', "\\": "\\"}


def unquote(raw: str) -> str:
    """The text of an ESCAPED_STRING token: `\\"`, `\\\\`, `\\n`, `\\t` decoded."""
    body = raw[1:-1]
    return re.sub(r"\\(.)", lambda m: _ESCAPES.get(m.group(1), m.group(0)), body)


DIRECTION_WORDS: dict[str, ast.Direction] = {
    "up": ast.Direction.UP,
    "north": ast.Direction.UP,
    "right": ast.Direction.RIGHT,
    "east": ast.Direction.RIGHT,
    "down": ast.Direction.DOWN,
    "south": ast.Direction.DOWN,
    "left": ast.Direction.LEFT,
    "west": ast.Direction.LEFT,
}


@dataclass(frozen=True)
class _Header:
    name: str
    span: Span


@dataclass(frozen=True)
class _Word:
    """A resolved piece of text (a label, a direction, a number) with where it was written."""

    value: Any
    span: Span


@v_args(meta=True)
class _Builder(Transformer[Token, Any]):
    """Lark tree -> syntax nodes. Never raises: validation is the checker's job."""

    # ---- shared pieces
    def number(self, meta: Any, children: list[Any]) -> _Word:
        token = _tokens(children)[0]
        whole = re.fullmatch(r"[+-]?[0-9]+", token.value) is not None
        return _Word(int(token.value) if whole else float(token.value), _token_span(token))

    def label_word(self, meta: Any, children: list[Any]) -> _Word:
        token = _tokens(children)[0]
        return _Word(token.value, _token_span(token))

    def label_ref(self, meta: Any, children: list[Any]) -> _Word:
        return _nodes(children, _Word)[-1]

    def article(self, meta: Any, children: list[Any]) -> Token:
        return _tokens(children)[0]

    def direction(self, meta: Any, children: list[Any]) -> _Word:
        token = _tokens(children)[0]
        return _Word(DIRECTION_WORDS[token.value], _token_span(token))

    def rotation(self, meta: Any, children: list[Any]) -> _Word:
        token = _tokens(children)[0]
        rotation = ast.Rotation.CLOCKWISE if token.type == "CLOCKWISE" else ast.Rotation.ANTICLOCKWISE
        return _Word(rotation, _token_span(token))

    def rotation_phrase(self, meta: Any, children: list[Any]) -> _Word:
        return _nodes(children, _Word)[0]

    def scope(self, meta: Any, children: list[Any]) -> _Word:
        return _nodes(children, _Word)[0]

    def cell(self, meta: Any, children: list[Any]) -> ast.CellRef:
        row, col = _tokens(children, "INT")
        return ast.CellRef(int(row.value), int(col.value), _span(meta))

    def cell_list(self, meta: Any, children: list[Any]) -> tuple[ast.CellRef, ...]:
        return tuple(_nodes(children, ast.CellRef))

    def legend_letter(self, meta: Any, children: list[Any]) -> _Word:
        token = _tokens(children)[0]
        text = unquote(token.value) if token.type == "ESCAPED_STRING" else token.value
        return _Word(text, _token_span(token))

    # ---- top level
    def start(self, meta: Any, children: list[Any]) -> list[Any]:
        return [c for c in children if c is not None and not isinstance(c, Token)]

    def header(self, meta: Any, children: list[Any]) -> _Header:
        return _Header(unquote(_tokens(children, "ESCAPED_STRING")[0].value), _span(meta))

    # ---- world grid
    def grid_world(self, meta: Any, children: list[Any]) -> ast.GridWorld:
        ints = [t for t in children[2:5] if isinstance(t, Token) and t.type == "INT"]
        size = (int(ints[0].value), int(ints[1].value)) if len(ints) == 2 else None
        items = tuple(c for c in children if isinstance(c, ast.GridItem.__args__))  # type: ignore[attr-defined]
        return ast.GridWorld(size, items, _span(meta))

    def map_layout(self, meta: Any, children: list[Any]) -> ast.MapLayout:
        token = _tokens(children, "MAP_STRING")[0]
        return ast.MapLayout(tuple(decode_map(token)), _span(meta))

    def legend(self, meta: Any, children: list[Any]) -> ast.Legend:
        letter, label = _nodes(children, _Word)
        return ast.Legend(letter.value, label.value, _span(meta))

    def start_decl(self, meta: Any, children: list[Any]) -> ast.StartDecl:
        return ast.StartDecl(_nodes(children, ast.CellRef)[0], _span(meta))

    def goal_decl(self, meta: Any, children: list[Any]) -> ast.GoalDecl:
        return ast.GoalDecl(_nodes(children, tuple)[0], _span(meta))

    def obstacle_decl(self, meta: Any, children: list[Any]) -> ast.ObstacleDecl:
        return ast.ObstacleDecl(_nodes(children, tuple)[0], _span(meta))

    def label_decl(self, meta: Any, children: list[Any]) -> ast.LabelDecl:
        name = _nodes(children, _Word)[0].value
        return ast.LabelDecl(name, _nodes(children, tuple)[0], _span(meta))

    def region_rect(self, meta: Any, children: list[Any]) -> ast.RegionRect:
        name = _nodes(children, _Word)[0].value
        a, b, c, d = (int(t.value) for t in _tokens(children, "INT"))
        return ast.RegionRect(name, (a, b), (c, d), _span(meta))

    def region_cells(self, meta: Any, children: list[Any]) -> ast.RegionCells:
        name = _nodes(children, _Word)[0].value
        return ast.RegionCells(name, _nodes(children, tuple)[0], _span(meta))

    def reward_decl(self, meta: Any, children: list[Any]) -> ast.RewardDecl:
        target, value = _nodes(children, _Word)
        return ast.RewardDecl(target.value, float(value.value), _span(meta))

    # ---- world gym
    def gym_world(self, meta: Any, children: list[Any]) -> ast.GymWorld:
        env_id = unquote(_tokens(children, "ESCAPED_STRING")[0].value)
        items = tuple(c for c in children if isinstance(c, ast.GymItem.__args__))  # type: ignore[attr-defined]
        return ast.GymWorld(env_id, items, _span(meta))

    def gym_option(self, meta: Any, children: list[Any]) -> ast.GymOption:
        name = _tokens(children, "NAME")[0].value
        value = _nodes(children, _Word)[0].value
        return ast.GymOption(name, value, _span(meta))

    def option_string(self, meta: Any, children: list[Any]) -> _Word:
        return _Word(unquote(_tokens(children)[0].value), _span(meta))

    def option_number(self, meta: Any, children: list[Any]) -> _Word:
        return _nodes(children, _Word)[0]

    def option_true(self, meta: Any, children: list[Any]) -> _Word:
        return _Word(True, _span(meta))

    def option_false(self, meta: Any, children: list[Any]) -> _Word:
        return _Word(False, _span(meta))

    def tile_label(self, meta: Any, children: list[Any]) -> ast.TileLabel:
        name = _nodes(children, _Word)[0].value
        tile = unquote(_tokens(children, "ESCAPED_STRING")[0].value)
        return ast.TileLabel(name, tile, _span(meta))

    def reward_below_label(self, meta: Any, children: list[Any]) -> ast.RewardBelowLabel:
        name, threshold = _nodes(children, _Word)
        return ast.RewardBelowLabel(name.value, float(threshold.value), _span(meta))

    # ---- safety
    def safety(self, meta: Any, children: list[Any]) -> ast.Safety:
        lines = [c for c in children if c is not None and not isinstance(c, (Token, Tree))]
        lookaheads = [line for line in lines if isinstance(line, _Word)]
        rules = tuple(line for line in lines if not isinstance(line, _Word))
        lookahead = lookaheads[0].value if lookaheads else None
        return ast.Safety(rules, lookahead, _span(meta), tuple(w.span for w in lookaheads))

    def lookahead(self, meta: Any, children: list[Any]) -> _Word:
        return _Word(int(_tokens(children, "INT")[0].value), _span(meta))

    def never_enter(self, meta: Any, children: list[Any]) -> ast.NeverEnter:
        words = _nodes(children, _Word)
        probability = float(words[1].value) if len(words) > 1 else None
        return ast.NeverEnter(words[0].value, probability, _span(meta))

    def never_leave_grid(self, meta: Any, children: list[Any]) -> ast.NeverLeaveGrid:
        return ast.NeverLeaveGrid(_span(meta))

    def never_go(self, meta: Any, children: list[Any]) -> ast.NeverGo:
        direction, label = _nodes(children, _Word)
        return ast.NeverGo(direction.value, label.value, _span(meta))

    def never_come_within(self, meta: Any, children: list[Any]) -> ast.NeverComeWithin:
        distance = int(_tokens(children, "INT")[0].value)
        return ast.NeverComeWithin(distance, _nodes(children, _Word)[0].value, _span(meta))

    def never_take(self, meta: Any, children: list[Any]) -> ast.NeverTake:
        return ast.NeverTake(_nodes(children, _Word)[0].value, _span(meta))

    # ---- preferences
    def preferences(self, meta: Any, children: list[Any]) -> ast.Preferences:
        rules = tuple(c for c in children if isinstance(c, ast.PreferenceRule.__args__))  # type: ignore[attr-defined]
        return ast.Preferences(rules, _span(meta))

    def preference_sentence(self, meta: Any, children: list[Any]) -> Any:
        return [c for c in children if c is not None and not isinstance(c, Token)][0]

    @staticmethod
    def _scope(children: list[Any]) -> str | None:
        """`[scope]` is the last slot of every preference form (None when absent)."""
        last = children[-1] if children else None
        return str(last.value) if isinstance(last, _Word) else None

    def prefer_direction(self, meta: Any, children: list[Any]) -> ast.PreferDirection:
        direction = [w for w in _nodes(children, _Word) if isinstance(w.value, ast.Direction)][0]
        return ast.PreferDirection(direction.value, self._scope(children), _span(meta))

    def prefer_avoiding(self, meta: Any, children: list[Any]) -> ast.PreferAvoiding:
        rotation = [w for w in _nodes(children, _Word) if isinstance(w.value, ast.Rotation)][0]
        return ast.PreferAvoiding(rotation.value, self._scope(children), _span(meta))

    def prefer_goal(self, meta: Any, children: list[Any]) -> ast.PreferTowardsGoal:
        return ast.PreferTowardsGoal(self._scope(children), _span(meta))

    def prefer_away(self, meta: Any, children: list[Any]) -> ast.PreferAwayFrom:
        words = _nodes(children, _Word)
        scope = self._scope(children)
        return ast.PreferAwayFrom(words[0].value, scope, _span(meta))

    # ---- explanations
    def explanations(self, meta: Any, children: list[Any]) -> ast.Explanations:
        return ast.Explanations(tuple(_nodes(children, ast.Template)), _span(meta))

    def template(self, meta: Any, children: list[Any]) -> ast.Template:
        kind = _nodes(children, ast.TemplateKind)[0]
        token = _tokens(children, "ESCAPED_STRING")[0]
        return ast.Template(kind, unquote(token.value), _token_span(token))

    def template_kind(self, meta: Any, children: list[Any]) -> ast.TemplateKind:
        return ast.TemplateKind(_tokens(children)[0].value)


def decode_map(token: Token) -> list[ast.MapRow]:
    """The rows of a map string: cell characters with spaces removed, each with its position."""
    inner = token.value[3:-3]
    rows: list[ast.MapRow] = []
    base_line = token.line or 1
    for offset, raw in enumerate(inner.split("\n")):
        stripped = raw.strip()
        if not stripped:
            continue
        line = base_line + offset
        start_col = (token.column or 1) + 3 if offset == 0 else 1
        column = start_col + (len(raw) - len(raw.lstrip()))
        end_column = start_col + len(raw.rstrip())
        rows.append(ast.MapRow("".join(stripped.split()), Span(line, column, line, end_column)))
    return rows


# ------------------------------------------------------------------ parsing


def parse(text: str, filename: str = "<string>") -> ast.SpecFile:
    """Parse one file. Raises SpecError for syntax errors and for a block given twice or missing."""
    tree = _parse_tree(text, filename, "start")
    parts = _Builder().transform(tree)
    return _assemble(parts, text, filename)


def parse_preference_text(text: str, filename: str = "<preference>") -> ast.PreferenceRule:
    """Parse one `prefer ...` line on its own (the free-sentence API builds on this)."""
    tree = _parse_tree(text, filename, "preference_sentence")
    result: ast.PreferenceRule = _Builder().transform(tree)
    return result


def _parse_tree(text: str, filename: str, start: str) -> Tree[Token]:
    try:
        return lark_parser().parse(text, start=start)
    except UnexpectedInput as error:
        raise syntax_error(error, text, filename) from None


_BLOCK_NAMES = {
    ast.GridWorld: "world",
    ast.GymWorld: "world",
    ast.Safety: "safety",
    ast.Preferences: "preferences",
    ast.Explanations: "explanations",
    _Header: "shield",
}


def _assemble(parts: Sequence[Any], text: str, filename: str) -> ast.SpecFile:
    errors: list[Diagnostic] = []
    seen: dict[str, Any] = {}
    for part in parts:
        block = _BLOCK_NAMES[type(part)]
        if block in seen:
            first = seen[block].span
            errors.append(
                diagnostic_at(
                    text,
                    filename,
                    part.span,
                    f"a second `{block}` block; a spec has at most one",
                    f"the first one is at line {first.line}; merge the two",
                )
            )
            continue
        seen[block] = part
    if "world" not in seen:
        if not text.strip():
            message, hint = "the file is empty", 'a spec needs at least a world, e.g. `world grid { map """ S . G """ }`'
        else:
            message, hint = "the spec has no `world` block", 'add `world grid { map """ ... """ }` or `world gym "ID" { }`'
        errors.append(diagnostic_at(text, filename, Span(1, 1, 1, 2), message, hint))
    if errors:
        raise SpecError(errors)
    header = seen.get("shield")
    return ast.SpecFile(
        name=header.name if header else None,
        world=seen["world"],
        safety=seen.get("safety"),
        preferences=seen.get("preferences"),
        explanations=seen.get("explanations"),
        span=Span(1, 1, max(1, len(text.splitlines())), 1),
    )


# ------------------------------------------------------------------ Lark errors -> SpecError


def _end_position(text: str) -> tuple[int, int]:
    """Just after the last character: where "end of file" points."""
    if not text:
        return 1, 1
    lines = text.split("\n")
    if lines[-1] == "" and len(lines) > 1:
        return len(lines) - 1, len(lines[-2]) + 1
    return len(lines), len(lines[-1]) + 1


#: Keywords that may stand where a label name does; listed as "a name" when a name is expected.
_LABEL_KEYWORDS = {"GOAL", "OBSTACLE", "OBSTACLES", "START", "A", "AN", "THE"}
_DIRECTIONS = {"UP", "NORTH", "RIGHT", "EAST", "DOWN", "SOUTH", "LEFT", "WEST"}


def _expected_list(expected: Iterable[str]) -> str:
    expected = set(expected) - {"COMMENT", "WS_INLINE"}
    if "NAME" in expected:
        expected -= _LABEL_KEYWORDS
    if len(expected & _DIRECTIONS) > 1:
        expected = (expected - _DIRECTIONS) | {"<direction>"}
    names = sorted({"a direction" if t == "<direction>" else human_name(t) for t in expected})
    if len(names) > 8:
        names = names[:8] + ["..."]
    if len(names) == 1:
        return names[0]
    return ", ".join(names[:-1]) + " or " + names[-1]


def _suggest_keyword(word: str, expected: Iterable[str]) -> str | None:
    words = keyword_terminals()
    candidates = [words[t] for t in expected if t in words]
    candidates = [c for c in candidates if c != word]
    match = difflib.get_close_matches(word.lower(), candidates, n=1, cutoff=0.6)
    if not match:
        others = [w for w in words.values() if w != word]
        match = difflib.get_close_matches(word.lower(), others, n=1, cutoff=0.75)
    return f"did you mean `{match[0]}`?" if match else None


def syntax_error(error: UnexpectedInput, text: str, filename: str) -> SpecError:
    """The one function that turns Lark's exceptions into shieldlang's."""
    hint: str | None = None
    if isinstance(error, UnexpectedToken) or isinstance(error, UnexpectedEOF):
        token = getattr(error, "token", None)
        expected = set(getattr(error, "expected", ()) or ())
        if isinstance(error, UnexpectedToken):
            expected = set(error.accepts or error.expected)
        if token is None or token.type == "$END":
            line, column = _end_position(text)
            got = "end of file"
            if "RBRACE" in expected:
                hint = "a block is not closed: add `}`"
        else:
            line, column = token.line or 1, token.column or 1
            got = describe_token(token)
            if token.type in ("NAME",) or token.type in keyword_terminals():
                hint = _suggest_keyword(token.value, expected)
            if token.type == "_NL" and "\n" in token.value:
                line, column = _line_end(text, line, column)
                got = "end of line"
                hint = hint or "the statement on this line is incomplete"
            if hint is None and len(expected & _DIRECTIONS) > 1:
                hint = "a direction is north, east, south or west (or up, right, down, left)"
            if hint is None and token.type in ("INT", "SIGNED_NUMBER") and "INT" in expected:
                hint = "a whole number is needed here (no sign, no decimal point)"
        message = f"unexpected {got}; expected {_expected_list(expected)}"
        width = max(1, len(token.value)) if token is not None and token.type not in ("$END", "_NL") else 1
        source_line = _line(text, line)
        return SpecError(Diagnostic(filename, line, column, message, hint, "error", source_line, width))
    if isinstance(error, UnexpectedCharacters):
        line, column = error.line, error.column
        position = error.pos_in_stream or 0
        char = text[position] if 0 <= position < len(text) else ""
        if char == '"':
            if text.startswith('"""', position):
                message, hint = "this map string is never closed", 'end the map with `"""`'
            else:
                message, hint = "this string is never closed", 'end it with `"` on the same line'
        elif char == "'":
            message, hint = "unexpected `'`", 'strings use double quotes: "..."'
        else:
            shown = repr(char)[1:-1] if char.isprintable() else f"U+{ord(char):04X}" if char else "?"
            message = f"unexpected character `{shown}`"
            hint = "names are letters, digits and `_`; text goes in double quotes"
        return SpecError(Diagnostic(filename, line, column, message, hint, "error", _line(text, line), 1))
    line, column = getattr(error, "line", 1) or 1, getattr(error, "column", 1) or 1
    return SpecError(Diagnostic(filename, line, column, "the spec could not be parsed", None, "error", _line(text, line)))


def _line(text: str, line: int) -> str:
    lines = text.splitlines()
    return lines[line - 1] if 0 < line <= len(lines) else ""


def _line_end(text: str, line: int, column: int) -> tuple[int, int]:
    """An unexpected newline token starts at the end of the line it ends: point there."""
    source = _line(text, line)
    return line, max(1, min(column, len(source.rstrip()) + 1))
