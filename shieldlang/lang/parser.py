"""Text to syntax tree: the Lark parser, the tree builder, and the one place Lark errors become ours.

The builder (a Lark Transformer) only builds `shieldlang.lang.syntax` nodes and never raises; the few
structural problems it can see (a block given twice, no world) are collected by `parse` and
reported with the checker's errors in one `SpecError`.
"""

from __future__ import annotations

import functools
import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from importlib import resources
from typing import Any

from lark import Lark, Token, Transformer, Tree, v_args
from lark.exceptions import UnexpectedCharacters, UnexpectedEOF, UnexpectedInput, UnexpectedToken
from lark.lexer import PatternStr

from shieldlang.errors import Diagnostic, SpecError, closest, diagnostic_at
from shieldlang.lang import syntax as ast
from shieldlang.lang.codes import register
from shieldlang.lang.limits import MAX_NESTING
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
    """Keyword terminal name -> the word (`NEVER` -> "never"), as Lark built them from the grammar."""
    return {
        terminal.name: terminal.pattern.value
        for terminal in lark_parser().terminals
        if isinstance(terminal.pattern, PatternStr) and re.fullmatch(r"[a-z][a-z-]*", terminal.pattern.value)
    }


def _human_name(terminal: str) -> str:
    if terminal in TERMINAL_NAMES:
        return TERMINAL_NAMES[terminal]
    word = keyword_terminals().get(terminal)
    if word is not None:
        return f"`{word}`"
    return terminal.lower()


def _describe_token(token: Token) -> str:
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
        return "map string"
    return _human_name(token.type)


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


#: The escapes a string may hold; any other backslash is kept as written.
STRING_ESCAPES: dict[str, str] = {"n": "\n", "t": "\t", '"': '"', "\\": "\\"}


def unquote(raw: str) -> str:
    """The text of an ESCAPED_STRING token: `\\"`, `\\\\`, `\\n`, `\\t` decoded."""
    body = raw[1:-1]
    return re.sub(r"\\(.)", lambda m: STRING_ESCAPES.get(m.group(1), m.group(0)), body)


#: The direction words the grammar accepts (action and compass words; `ast.Direction` owns them).
DIRECTION_WORDS: dict[str, ast.Direction] = {word: d for d in ast.Direction for word in d.words}


@dataclass(frozen=True)
class _Header:
    name: str
    span: Span


@dataclass(frozen=True)
class _Word:
    """A resolved piece of text (a label, a direction, a number) with where it was written."""

    value: Any
    span: Span


@dataclass(frozen=True)
class _Scope:
    """`in LABEL` after a preference (name None when absent)."""

    name: str | None
    span: Span


@dataclass(frozen=True)
class _Lookahead:
    value: int
    span: Span
    value_span: Span


#: Whole numbers (sizes, cells, distances) have at most this many digits: more is surely a typo,
#: and Python refuses to convert more than 4300 digits at all.
MAX_WHOLE_DIGITS = 18


@dataclass(frozen=True)
class _Problem:
    """A problem the builder sees in one token (a number too large); reported by `parse`."""

    span: Span
    code: str
    message: str
    hint: str | None


@v_args(meta=True)
class _Builder(Transformer[Token, Any]):
    """Lark tree -> syntax nodes. Never raises: the few problems a token itself shows (a number
    too large) are collected in `problems` and reported by `parse`; the rest is the checker's job."""

    def __init__(self) -> None:
        super().__init__()
        self.problems: list[_Problem] = []

    def _whole(self, token: Token) -> int:
        if len(token.value) > MAX_WHOLE_DIGITS:
            self.problems.append(
                _Problem(
                    _token_span(token),
                    "number-too-large",
                    f"this whole number has {len(token.value):,} digits; at most {MAX_WHOLE_DIGITS} are allowed",
                    "sizes, cells and distances are small whole numbers",
                )
            )
            return 0
        return int(token.value)

    # ---- shared pieces
    def number(self, meta: Any, children: list[Any]) -> _Word:
        token = _tokens(children)[0]
        text = token.value
        value: float = float(text[:400]) if len(text) > 400 else float(text)
        if len(text) > 400 or not math.isfinite(value):
            shown = text if len(text) <= 20 else f"{text[:12]}... ({len(text):,} characters)"
            self.problems.append(
                _Problem(
                    _token_span(token),
                    "number-too-large",
                    f"the number `{shown}` is too large",
                    "a number here is at most about 1.8e308 (and should be far smaller)",
                )
            )
            return _Word(0, _token_span(token))
        whole = re.fullmatch(r"[+-]?[0-9]{1,18}", text) is not None
        return _Word(int(text) if whole else value, _token_span(token))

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

    def any_direction(self, meta: Any, children: list[Any]) -> _Word:
        words = _nodes(children, _Word)
        if words:
            return words[0]
        return _Word(ast.Direction.STAY, _token_span(_tokens(children)[0]))

    def visit_scope(self, meta: Any, children: list[Any]) -> ast.VisitScope:
        word = _nodes(children, _Word)[0]
        return ast.VisitScope(word.value, _tokens(children)[0].type == "AFTER", _span(meta), word.span)

    def entry_word(self, meta: Any, children: list[Any]) -> Token:
        return _tokens(children)[0]

    def rotation(self, meta: Any, children: list[Any]) -> _Word:
        token = _tokens(children)[0]
        rotation = ast.Rotation.CLOCKWISE if token.type == "CLOCKWISE" else ast.Rotation.ANTICLOCKWISE
        return _Word(rotation, _token_span(token))

    def rotation_phrase(self, meta: Any, children: list[Any]) -> _Word:
        return _nodes(children, _Word)[0]

    def scope(self, meta: Any, children: list[Any]) -> _Scope:
        word = _nodes(children, _Word)[0]
        return _Scope(word.value, word.span)

    def cell(self, meta: Any, children: list[Any]) -> ast.CellRef:
        row, col = _tokens(children, "INT")
        return ast.CellRef(self._whole(row), self._whole(col), _span(meta))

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
        size = (self._whole(ints[0]), self._whole(ints[1])) if len(ints) == 2 else None
        size_span = Span(ints[0].line or 1, ints[0].column or 1, ints[1].end_line or 1, ints[1].end_column or 1) if size else ast.NO_SPAN
        keyword = _tokens(children, "GRID")[0]
        items = tuple(c for c in children if isinstance(c, ast.GridItem.__args__))  # type: ignore[attr-defined]
        return ast.GridWorld(size, items, _span(meta), _token_span(keyword), size_span)

    def map_layout(self, meta: Any, children: list[Any]) -> ast.MapLayout:
        token = _tokens(children, "MAP_STRING")[0]
        return ast.MapLayout(tuple(_decode_map(token)), _span(meta))

    def legend(self, meta: Any, children: list[Any]) -> ast.Legend:
        letter, label = _nodes(children, _Word)
        return ast.Legend(letter.value, label.value, _span(meta), letter.span, label.span)

    def start_decl(self, meta: Any, children: list[Any]) -> ast.StartDecl:
        return ast.StartDecl(_nodes(children, ast.CellRef)[0], _span(meta))

    def goal_decl(self, meta: Any, children: list[Any]) -> ast.GoalDecl:
        return ast.GoalDecl(_nodes(children, tuple)[0], _span(meta))

    def obstacle_decl(self, meta: Any, children: list[Any]) -> ast.ObstacleDecl:
        return ast.ObstacleDecl(_nodes(children, tuple)[0], _span(meta))

    def label_decl(self, meta: Any, children: list[Any]) -> ast.LabelDecl:
        name = _nodes(children, _Word)[0]
        return ast.LabelDecl(name.value, _nodes(children, tuple)[0], _span(meta), name.span)

    def region_rect(self, meta: Any, children: list[Any]) -> ast.RegionRect:
        name = _nodes(children, _Word)[0]
        a, b, c, d = (self._whole(t) for t in _tokens(children, "INT"))
        return ast.RegionRect(name.value, (a, b), (c, d), _span(meta), name.span)

    def region_cells(self, meta: Any, children: list[Any]) -> ast.RegionCells:
        name = _nodes(children, _Word)[0]
        return ast.RegionCells(name.value, _nodes(children, tuple)[0], _span(meta), name.span)

    def reward_decl(self, meta: Any, children: list[Any]) -> ast.RewardDecl:
        target, value = _nodes(children, _Word)
        once = bool(_tokens(children, "ONCE"))
        return ast.RewardDecl(target.value, float(value.value), _span(meta), target.span, once)

    # ---- v2 grid items
    def moves_decl(self, meta: Any, children: list[Any]) -> ast.MovesDecl:
        count = _tokens(children, "INT")[0]
        return ast.MovesDecl(self._whole(count), bool(_tokens(children, "STAY")), _span(meta), _token_span(count))

    def slip_decl(self, meta: Any, children: list[Any]) -> ast.SlipDecl:
        value = _nodes(children, _Word)[0]
        return ast.SlipDecl(float(value.value), _span(meta), value.span)

    def agent_walks(self, meta: Any, children: list[Any]) -> ast.AgentDecl:
        name = _nodes(children, _Word)[0]
        start = _nodes(children, ast.CellRef)[0]
        route = _nodes(children, tuple)[0]
        return ast.AgentDecl(name.value, start, route, None, _span(meta), name.span)

    def agent_wanders(self, meta: Any, children: list[Any]) -> ast.AgentDecl:
        name, region = _nodes(children, _Word)
        start = _nodes(children, ast.CellRef)[0]
        return ast.AgentDecl(name.value, start, None, region.value, _span(meta), name.span, region.span)

    # ---- region algebra
    def region_algebra(self, meta: Any, children: list[Any]) -> ast.RegionAlgebra:
        name = _nodes(children, _Word)[0]
        expr = [c for c in children if isinstance(c, ast.RegionExpr.__args__)][0]  # type: ignore[attr-defined]
        return ast.RegionAlgebra(name.value, expr, _span(meta), name.span)

    def region_name(self, meta: Any, children: list[Any]) -> ast.RegionName:
        word = _nodes(children, _Word)[0]
        return ast.RegionName(word.value, word.span)

    @staticmethod
    def _region_operands(children: list[Any]) -> list[Any]:
        return [c for c in children if isinstance(c, ast.RegionExpr.__args__)]  # type: ignore[attr-defined]

    def region_or(self, meta: Any, children: list[Any]) -> ast.RegionOr:
        left, right = self._region_operands(children)
        return ast.RegionOr(left, right, _span(meta))

    def region_and(self, meta: Any, children: list[Any]) -> ast.RegionAnd:
        left, right = self._region_operands(children)
        return ast.RegionAnd(left, right, _span(meta))

    def region_not(self, meta: Any, children: list[Any]) -> ast.RegionNot:
        return ast.RegionNot(self._region_operands(children)[0], _span(meta))

    def region_group(self, meta: Any, children: list[Any]) -> Any:
        return self._region_operands(children)[0]

    # ---- world gym
    def gym_world(self, meta: Any, children: list[Any]) -> ast.GymWorld:
        env_id = unquote(_tokens(children, "ESCAPED_STRING")[0].value)
        items = tuple(c for c in children if isinstance(c, ast.GymItem.__args__))  # type: ignore[attr-defined]
        return ast.GymWorld(env_id, items, _span(meta))

    def gym_option(self, meta: Any, children: list[Any]) -> ast.GymOption:
        name = _tokens(children, "NAME")[0]
        value = _nodes(children, _Word)[0].value
        return ast.GymOption(name.value, value, _span(meta), _token_span(name))

    def option_string(self, meta: Any, children: list[Any]) -> _Word:
        return _Word(unquote(_tokens(children)[0].value), _span(meta))

    def option_number(self, meta: Any, children: list[Any]) -> _Word:
        return _nodes(children, _Word)[0]

    def option_true(self, meta: Any, children: list[Any]) -> _Word:
        return _Word(True, _span(meta))

    def option_false(self, meta: Any, children: list[Any]) -> _Word:
        return _Word(False, _span(meta))

    def tile_label(self, meta: Any, children: list[Any]) -> ast.TileLabel:
        name = _nodes(children, _Word)[0]
        tile = unquote(_tokens(children, "ESCAPED_STRING")[0].value)
        return ast.TileLabel(name.value, tile, _span(meta), name.span)

    def reward_below_label(self, meta: Any, children: list[Any]) -> ast.RewardBelowLabel:
        name, threshold = _nodes(children, _Word)
        return ast.RewardBelowLabel(name.value, float(threshold.value), _span(meta), name.span)

    # ---- world minigrid, world prism
    def minigrid_world(self, meta: Any, children: list[Any]) -> ast.MinigridWorld:
        token = _tokens(children, "ESCAPED_STRING")[0]
        items = tuple(c for c in children if isinstance(c, ast.MinigridItem.__args__))  # type: ignore[attr-defined]
        return ast.MinigridWorld(unquote(token.value), items, _span(meta), _token_span(token))

    def object_kind(self, meta: Any, children: list[Any]) -> Token:
        return _tokens(children)[0]

    def object_label(self, meta: Any, children: list[Any]) -> ast.ObjectLabel:
        name = _nodes(children, _Word)[0]
        kind = _tokens(children, "TILE", "FACING", "CARRYING")[0]
        token = _tokens(children, "ESCAPED_STRING")[0]
        return ast.ObjectLabel(name.value, kind.value, unquote(token.value), _span(meta), name.span, _token_span(token))

    def prism_world(self, meta: Any, children: list[Any]) -> ast.PrismWorld:
        token = _tokens(children, "ESCAPED_STRING")[0]
        items = tuple(c for c in children if isinstance(c, ast.PrismItem.__args__))  # type: ignore[attr-defined]
        return ast.PrismWorld(unquote(token.value), items, _span(meta), _token_span(token))

    def constant_decl(self, meta: Any, children: list[Any]) -> ast.ConstantDecl:
        name = _tokens(children, "NAME")[0]
        value = _nodes(children, _Word)[0].value
        return ast.ConstantDecl(name.value, value, _span(meta), _token_span(name))

    def prism_label(self, meta: Any, children: list[Any]) -> ast.PrismLabel:
        name = _nodes(children, _Word)[0]
        token = _tokens(children, "ESCAPED_STRING")[0]
        return ast.PrismLabel(name.value, unquote(token.value), _span(meta), name.span, _token_span(token))

    # ---- safety
    def safety(self, meta: Any, children: list[Any]) -> ast.Safety:
        lines = [c for c in children if c is not None and not isinstance(c, (Token, Tree))]
        lookaheads = [line for line in lines if isinstance(line, _Lookahead)]
        rules = tuple(line for line in lines if not isinstance(line, _Lookahead))
        first = lookaheads[0] if lookaheads else None
        return ast.Safety(
            rules,
            first.value if first else None,
            _span(meta),
            tuple(w.span for w in lookaheads),
            first.value_span if first else ast.NO_SPAN,
        )

    def lookahead(self, meta: Any, children: list[Any]) -> _Lookahead:
        token = _tokens(children, "INT")[0]
        return _Lookahead(self._whole(token), _span(meta), _token_span(token))

    def never_enter(self, meta: Any, children: list[Any]) -> ast.NeverEnter:
        words = _nodes(children, _Word)
        probability = float(words[1].value) if len(words) > 1 else None
        probability_span = words[1].span if len(words) > 1 else ast.NO_SPAN
        return ast.NeverEnter(words[0].value, probability, _span(meta), words[0].span, probability_span)

    def never_leave_grid(self, meta: Any, children: list[Any]) -> ast.NeverLeaveGrid:
        return ast.NeverLeaveGrid(_span(meta))

    def never_go(self, meta: Any, children: list[Any]) -> ast.NeverGo:
        direction, label = _nodes(children, _Word)
        return ast.NeverGo(direction.value, label.value, _span(meta), label.span)

    def never_come_within(self, meta: Any, children: list[Any]) -> ast.NeverComeWithin:
        distance = self._whole(_tokens(children, "INT")[0])
        label = _nodes(children, _Word)[0]
        walking = bool(_tokens(children, "MOVES", "MOVE"))
        return ast.NeverComeWithin(distance, label.value, _span(meta), label.span, walking)

    # ---- safety over time, entry direction (v2)
    def never_enter_going(self, meta: Any, children: list[Any], exception: bool = False) -> ast.NeverEnterGoing:
        label, direction = _nodes(children, _Word)
        return ast.NeverEnterGoing(label.value, direction.value, exception, _span(meta), label.span, direction.span)

    def never_enter_except(self, meta: Any, children: list[Any]) -> ast.NeverEnterGoing:
        return self.never_enter_going(meta, children, exception=True)

    def never_enter_before(self, meta: Any, children: list[Any], after: bool = False) -> ast.NeverEnterVisiting:
        label, visited = _nodes(children, _Word)
        return ast.NeverEnterVisiting(label.value, visited.value, after, _span(meta), label.span, visited.span)

    def never_enter_after(self, meta: Any, children: list[Any]) -> ast.NeverEnterVisiting:
        return self.never_enter_before(meta, children, after=True)

    def never_enter_more_than(self, meta: Any, children: list[Any]) -> ast.NeverEnterMoreThan:
        label = _nodes(children, _Word)[0]
        times = _tokens(children, "INT")[0]
        return ast.NeverEnterMoreThan(label.value, self._whole(times), _span(meta), label.span, _token_span(times))

    def never_stay_for(self, meta: Any, children: list[Any]) -> ast.NeverStayFor:
        label = _nodes(children, _Word)[0]
        steps = _tokens(children, "INT")[0]
        return ast.NeverStayFor(label.value, self._whole(steps), _span(meta), label.span, _token_span(steps))

    def reach_within(self, meta: Any, children: list[Any]) -> ast.ReachWithin:
        trigger, target = _nodes(children, _Word)
        steps = _tokens(children, "INT")[0]
        return ast.ReachWithin(trigger.value, target.value, self._whole(steps), _span(meta), trigger.span, target.span, _token_span(steps))

    def always(self, meta: Any, children: list[Any]) -> ast.Always:
        return ast.Always(self._formulas(children)[0], _span(meta))

    # ---- formulas
    @staticmethod
    def _formulas(children: list[Any]) -> list[Any]:
        return [c for c in children if isinstance(c, ast.Formula.__args__)]  # type: ignore[attr-defined]

    def _binary(self, op: str, meta: Any, children: list[Any]) -> ast.FormulaBinary:
        left, right = self._formulas(children)
        return ast.FormulaBinary(op, left, right, _span(meta))

    def formula_implies(self, meta: Any, children: list[Any]) -> ast.FormulaBinary:
        return self._binary("implies", meta, children)

    def formula_or(self, meta: Any, children: list[Any]) -> ast.FormulaBinary:
        return self._binary("or", meta, children)

    def formula_and(self, meta: Any, children: list[Any]) -> ast.FormulaBinary:
        return self._binary("and", meta, children)

    def formula_since(self, meta: Any, children: list[Any]) -> ast.FormulaBinary:
        return self._binary("since", meta, children)

    def formula_not(self, meta: Any, children: list[Any]) -> ast.FormulaNot:
        return ast.FormulaNot(self._formulas(children)[0], _span(meta))

    def _unary(self, op: str, meta: Any, children: list[Any]) -> ast.FormulaUnary:
        bound = _tokens(children, "INT")
        within = self._whole(bound[0]) if bound else None
        return ast.FormulaUnary(op, self._formulas(children)[0], within, _span(meta))

    def formula_previously(self, meta: Any, children: list[Any]) -> ast.FormulaUnary:
        return self._unary("previously", meta, children)

    def formula_once(self, meta: Any, children: list[Any]) -> ast.FormulaUnary:
        return self._unary("once", meta, children)

    def formula_historically(self, meta: Any, children: list[Any]) -> ast.FormulaUnary:
        return self._unary("historically", meta, children)

    def formula_in(self, meta: Any, children: list[Any]) -> ast.FormulaIn:
        word = _nodes(children, _Word)[0]
        return ast.FormulaIn(word.value, word.span)

    def formula_did(self, meta: Any, children: list[Any]) -> ast.FormulaDid:
        word = _nodes(children, _Word)[0]
        return ast.FormulaDid(word.value, _span(meta))

    def formula_true(self, meta: Any, children: list[Any]) -> ast.FormulaConst:
        return ast.FormulaConst(True, _span(meta))

    def formula_false(self, meta: Any, children: list[Any]) -> ast.FormulaConst:
        return ast.FormulaConst(False, _span(meta))

    def formula_group(self, meta: Any, children: list[Any]) -> Any:
        return self._formulas(children)[0]

    def never_take(self, meta: Any, children: list[Any]) -> ast.NeverTake:
        label = _nodes(children, _Word)[0]
        return ast.NeverTake(label.value, _span(meta), label.span)

    # ---- preferences
    def preferences(self, meta: Any, children: list[Any]) -> ast.Preferences:
        rules = tuple(c for c in children if isinstance(c, ast.PreferenceRule.__args__))  # type: ignore[attr-defined]
        return ast.Preferences(rules, _span(meta))

    def preference_sentence(self, meta: Any, children: list[Any]) -> Any:
        return [c for c in children if c is not None and not isinstance(c, Token)][0]

    @staticmethod
    def _scope(children: list[Any]) -> _Scope:
        """`[scope]` is the slot before the last of every preference form (empty when absent)."""
        last = children[-2] if len(children) > 1 else None
        return last if isinstance(last, _Scope) else _Scope(None, ast.NO_SPAN)

    @staticmethod
    def _visit(children: list[Any]) -> ast.VisitScope | None:
        """`[visit_scope]` is the last slot of every preference form (v2)."""
        last = children[-1] if children else None
        return last if isinstance(last, ast.VisitScope) else None

    def prefer_direction(self, meta: Any, children: list[Any]) -> ast.PreferDirection:
        direction = [w for w in _nodes(children, _Word) if isinstance(w.value, ast.Direction)][0]
        scope = self._scope(children)
        return ast.PreferDirection(direction.value, scope.name, _span(meta), scope.span, self._visit(children))

    def prefer_avoiding(self, meta: Any, children: list[Any]) -> ast.PreferAvoiding:
        rotation = [w for w in _nodes(children, _Word) if isinstance(w.value, ast.Rotation)][0]
        scope = self._scope(children)
        return ast.PreferAvoiding(rotation.value, scope.name, _span(meta), scope.span, self._visit(children))

    def prefer_towards(self, meta: Any, children: list[Any]) -> ast.PreferTowardsGoal | ast.PreferTowards:
        """`goal` keeps v1's node (`PreferTowardsGoal`); any other label is `PreferTowards`."""
        label = [w for w in _nodes(children, _Word) if isinstance(w.value, str)][0]
        scope = self._scope(children)
        if label.value == "goal":
            return ast.PreferTowardsGoal(scope.name, _span(meta), scope.span, self._visit(children))
        return ast.PreferTowards(label.value, scope.name, _span(meta), label.span, scope.span, self._visit(children))

    def prefer_away(self, meta: Any, children: list[Any]) -> ast.PreferAwayFrom:
        label = _nodes(children, _Word)[0]
        scope = self._scope(children)
        return ast.PreferAwayFrom(label.value, scope.name, _span(meta), label.span, scope.span, self._visit(children))

    # ---- explanations
    def explanations(self, meta: Any, children: list[Any]) -> ast.Explanations:
        return ast.Explanations(tuple(_nodes(children, ast.Template)), _span(meta))

    def template(self, meta: Any, children: list[Any]) -> ast.Template:
        kind = _nodes(children, ast.TemplateKind)[0]
        token = _tokens(children, "ESCAPED_STRING")[0]
        return ast.Template(kind, unquote(token.value), _token_span(token), token.value)

    def template_kind(self, meta: Any, children: list[Any]) -> ast.TemplateKind:
        return ast.TemplateKind(_tokens(children)[0].value)


def _decode_map(token: Token) -> list[ast.MapRow]:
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
        raw_row = raw.strip()
        rows.append(ast.MapRow("".join(raw_row.split()), Span(line, column, line, end_column), raw_row))
    return rows


# ------------------------------------------------------------------ parsing


def parse(text: str, filename: str = "<string>") -> ast.SpecFile:
    """Parse one file. Raises SpecError for syntax errors and for a block given twice or missing."""
    tree = _parse_tree(text, filename, "start")
    _check_nesting(tree, text, filename)
    builder = _Builder()
    parts = builder.transform(tree)
    return _assemble(parts, builder.problems, text, filename)


def parse_preference_text(text: str, filename: str = "<preference>") -> ast.PreferenceRule:
    """Parse one `prefer ...` line on its own (the free-sentence API builds on this)."""
    tree = _parse_tree(text, filename, "preference_sentence")
    builder = _Builder()
    result: ast.PreferenceRule = builder.transform(tree)
    if builder.problems:
        raise SpecError([_problem_diagnostic(p, text, filename) for p in builder.problems])
    return result


def _nesting_kind(data: str) -> str | None:
    """`formula` or `region` for the tree nodes of nested expressions, else None."""
    if data.startswith("formula_"):
        return "formula"
    if data.startswith("region_") and data != "region_algebra":
        return "region expression"
    return None


def _check_nesting(tree: Tree[Token], text: str, filename: str) -> None:
    """Refuse a formula or region expression nested deeper than `MAX_NESTING`, before the
    (recursive) builder meets it: walked with an explicit stack, so no depth can overflow it."""
    stack: list[tuple[Tree[Token], int]] = [(tree, 0)]
    while stack:
        node, depth = stack.pop()
        kind = _nesting_kind(str(node.data))
        if kind is not None:
            depth += 1
            if depth > MAX_NESTING:
                span = _span(node.meta)
                message = f"this {kind} is nested more than {MAX_NESTING} levels deep"
                hint = "split it: a region can name other regions, and a rule can be written as several rules"
                raise SpecError(diagnostic_at(text, filename, span, message, hint, code=register("nested-too-deep")))
        stack.extend((child, depth) for child in node.children if isinstance(child, Tree))


def _problem_diagnostic(problem: _Problem, text: str, filename: str) -> Diagnostic:
    return diagnostic_at(text, filename, problem.span, problem.message, problem.hint, code=register(problem.code))


def _parse_tree(text: str, filename: str, start: str) -> Tree[Token]:
    try:
        return lark_parser().parse(text, start=start)
    except UnexpectedInput as error:
        raise _syntax_error(error, text, filename) from None


_BLOCK_NAMES = {
    ast.GridWorld: "world",
    ast.GymWorld: "world",
    ast.MinigridWorld: "world",
    ast.PrismWorld: "world",
    ast.Safety: "safety",
    ast.Preferences: "preferences",
    ast.Explanations: "explanations",
    _Header: "shield",
}


def _assemble(parts: Sequence[Any], problems: Sequence[_Problem], text: str, filename: str) -> ast.SpecFile:
    errors: list[Diagnostic] = [_problem_diagnostic(p, text, filename) for p in problems]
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
                    code="second-block",
                )
            )
            continue
        seen[block] = part
    if "world" not in seen:
        if not text.strip():
            code, message, hint = (
                "empty-file",
                "the file is empty",
                'a spec needs at least a world, e.g. `world grid { map """ S . G """ }`',
            )
        else:
            code, message = "no-world", "the spec has no `world` block"
            hint = 'add `world grid { map """ ... """ }` or `world gym "ID" { }`'
        errors.append(diagnostic_at(text, filename, Span(1, 1, 1, 2), message, hint, code=code))
    if errors:
        raise SpecError(errors)
    header = seen.get("shield")
    return ast.SpecFile(
        name=header.name if header else None,
        world=seen["world"],
        safety=seen.get("safety"),
        preferences=seen.get("preferences"),
        explanations=seen.get("explanations"),
        span=Span(1, 1, max(1, text.count("\n") + 1), 1),
        header_span=header.span if header else ast.NO_SPAN,
    )


@dataclass(frozen=True)
class Comment:
    """A `# ...` comment: its line, its column, and its text from `#` on (trailing spaces cut)."""

    line: int
    column: int
    text: str


def comments(text: str) -> list[Comment]:
    """Every comment of a spec, in order, read from the lexer's tokens (comments fold into the
    end-of-line token, so those are read too): what `fmt` keeps. Raises SpecError as `parse` does."""
    found: list[Comment] = []
    try:
        tokens = list(lark_parser().lex(text, dont_ignore=True))
    except UnexpectedInput as error:
        raise _syntax_error(error, text, "<string>") from None
    for token in tokens:
        if token.type == "COMMENT":
            found.append(Comment(token.line or 1, token.column or 1, token.value.rstrip()))
        elif token.type == "_NL" and "#" in token.value:
            line, column = token.line or 1, token.column or 1
            position = 0
            value = token.value
            while position < len(value):
                char = value[position]
                if char == "\n":
                    line, column = line + 1, 1
                    position += 1
                elif char == "#":
                    end = value.find("\n", position)
                    end = len(value) if end < 0 else end
                    found.append(Comment(line, column, value[position:end].rstrip()))
                    column += end - position
                    position = end
                else:
                    column += 1
                    position += 1
    return found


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
_LABEL_KEYWORDS = {"GOAL", "OBSTACLE", "OBSTACLES", "START", "STEP", "TIME", "A", "AN", "THE"}
_DIRECTIONS = (
    {"UP", "NORTH", "RIGHT", "EAST", "DOWN", "SOUTH", "LEFT", "WEST"}
    | {f"{a}_{b}" for a, b in (("UP", "RIGHT"), ("DOWN", "RIGHT"), ("DOWN", "LEFT"), ("UP", "LEFT"))}
    | {"NORTH_EAST", "SOUTH_EAST", "SOUTH_WEST", "NORTH_WEST", "NE", "SE", "SW", "NW", "STAY"}
)


def _expected_list(expected: Iterable[str]) -> str:
    expected = set(expected) - {"COMMENT", "WS_INLINE"}
    if "NAME" in expected:
        expected -= _LABEL_KEYWORDS
    if len(expected & _DIRECTIONS) > 1:
        expected = (expected - _DIRECTIONS) | {"<direction>"}
    names = sorted({"a direction" if t == "<direction>" else _human_name(t) for t in expected})
    if len(names) == 1:
        return names[0]
    return ", ".join(names[:-1]) + " or " + names[-1]


def _suggest_keyword(word: str, expected: Iterable[str], *, is_keyword: bool) -> str | None:
    """A keyword the parser expects that `word` may be a misspelling of. A correctly spelt
    keyword in the wrong place is only compared with the expected ones (`with` is not `within`)."""
    words = keyword_terminals()
    candidates = [words[t] for t in expected if t in words and words[t] != word]
    match = closest(word.lower(), candidates)
    if match is None and not is_keyword:
        match = closest(word.lower(), [w for w in words.values() if w != word], cutoff=0.75)
    return f"did you mean `{match}`?" if match else None


#: Hints for a keyword that stands where it cannot, keyed by the keyword's terminal.
_MISPLACED_HINTS = {
    "WITH": "`with probability above P` follows `never enter LABEL` only; `never take LABEL` ends at its label",
    "PROBABILITY": "write `never enter LABEL with probability above P`",
}


#: Direction words written without their hyphen (`northeast`, `up_right`), to the right word.
_UNHYPHENATED = {re.sub(r"[-_]", "", word): word for d in ast.Direction for word in d.words if "-" in word} | {
    word.replace("-", "_"): word for d in ast.Direction for word in d.words if "-" in word
}

_DEADLINE_HINT = (
    "a distance is `within K of X` (Manhattan) or `within K moves of X` (walking); "
    "`within K steps` is a deadline: `after visiting X, reach Y within K steps`"
)


def _wrong_form_hint(token: Token, expected: set[str], source_line: str) -> str | None:
    """The right form for the common wrong ones: `never enter X until Y`, `at most N times`,
    `within K steps` outside a deadline, `northeast`, a bare label in a formula, ..."""
    words = source_line.split("#", 1)[0]
    label = r"(?:(?:the|a|an)\s+)?([A-Za-z_][A-Za-z0-9_]*)"
    if token.type == "UNTIL" and "UNTIL" not in expected:
        found = re.search(rf"never\s+enter\s+{label}\s+until\s+(?:visiting\s+)?{label}", words)
        x, y = found.groups() if found else ("X", "Y")
        return f"to keep out of {x} until {y} has been visited, write `never enter {x} before visiting {y}`"
    if token.type == "NAME" and token.value == "at":
        found = re.search(rf"never\s+enter\s+{label}\s+at\s+most\s+([0-9]+)", words)
        if found:
            x, n = found.groups()
            return f"at most {n} entries: write `never enter {x} more than {n} times`"
    if token.type in ("STEPS", "STEP") and ("OF" in expected or "MOVES" in expected):
        return _DEADLINE_HINT
    if token.type == "WITHIN" and "WITHIN" not in expected and re.search(r"\bnever\s+enter\b", words):
        return _DEADLINE_HINT
    if token.type == "NAME":
        fixed = _UNHYPHENATED.get(token.value.lower())
        if fixed is not None:
            return f"write `{fixed}`, with a hyphen"
        misspelt = _suggest_keyword(token.value, expected, is_keyword=False)
        if misspelt is not None and token.value != "at":
            return misspelt  # `visitng`, `onec`: a keyword misspelt, not a wrong form
        if {"IN", "DID", "TRUE"} <= expected:
            return f"in a formula, a place is `in {token.value}` and a move is `did north`"
        if expected == {"VISITING"}:
            return f"write `visiting {token.value}`"
    if expected == {"VISITING"}:
        return "`before`, `after` and `until` are followed by `visiting LABEL`"
    spelled = {"once": 1, "twice": 2, "thrice": 3, "one": 1, "two": 2, "three": 3, "four": 4, "five": 5}
    if token.value in spelled and expected == {"INT"} and re.search(r"\bmore\s+than\s*$", words[: (token.column or 1) - 1]):
        n = spelled[token.value]
        unit = "step" if re.search(r"\bstay\b", words) else "time"
        return f"write the number: `more than {n} {unit if n == 1 else unit + 's'}`"
    if token.type == "EQUALS" and "IMPLIES" in expected:
        return "write `implies` (`always in kitchen implies once in charger`)"
    if expected == {"FOR"}:
        return "write `never stay in LABEL for more than K steps`"
    return None


def _syntax_error(error: UnexpectedInput, text: str, filename: str) -> SpecError:
    """The one function that turns Lark's exceptions into shieldlang's."""
    hint: str | None = None
    if isinstance(error, UnexpectedToken) or isinstance(error, UnexpectedEOF):
        token = getattr(error, "token", None)
        expected = set(getattr(error, "expected", ()) or ())
        if isinstance(error, UnexpectedToken):
            expected = set(error.accepts or error.expected)
        code = "syntax"
        if token is None or token.type == "$END":
            line, column = _end_position(text)
            got = "end of file"
            if "RBRACE" in expected:
                hint = "a block is not closed: add `}`"
        else:
            line, column = token.line or 1, token.column or 1
            got = _describe_token(token)
            if token.type in _MISPLACED_HINTS and token.type not in expected:
                hint = _MISPLACED_HINTS[token.type]
            if token.type == "MAP_STRING" and "MAP" in expected:
                hint = 'a map follows the word `map`: `map """ ... """`'
            if hint is None:
                hint = _wrong_form_hint(token, expected, _line(text, line))
            if hint is None and (token.type == "NAME" or token.type in keyword_terminals()):
                hint = _suggest_keyword(token.value, expected, is_keyword=token.type != "NAME")
            if token.type == "_NL" and "\n" in token.value:
                line, column = _line_end(text, line, column)
                got = "end of line"
                hint = hint or "the statement on this line is incomplete"
            if hint is None and len(expected & _DIRECTIONS) > 1:
                hint = (
                    "a direction is north, east, south or west (or up, right, down, left); "
                    "a grid with `moves 8` also has north-east, south-east, south-west and north-west"
                )
            if hint is None and token.type in ("INT", "SIGNED_NUMBER") and "INT" in expected:
                hint = "a whole number is needed here (no sign, no decimal point)"
        message = f"unexpected {got}; expected {_expected_list(expected)}"
        width = max(1, len(token.value)) if token is not None and token.type not in ("$END", "_NL") else 1
        source_line = _line(text, line)
        return SpecError(Diagnostic(filename, line, column, message, hint, "error", source_line, width, code))
    if isinstance(error, UnexpectedCharacters):
        line, column = error.line, error.column
        position = error.pos_in_stream or 0
        char = text[position] if 0 <= position < len(text) else ""
        if char == '"':
            if text.startswith('"""', position):
                code, message, hint = "unclosed-map", "this map string is never closed", 'end the map with `"""`'
            else:
                code, message, hint = "unclosed-string", "this string is never closed", 'end it with `"` on the same line'
        elif char == "'":
            code, message, hint = "single-quote", "unexpected `'`", 'strings use double quotes: "..."'
        else:
            shown = char if char.isprintable() else f"U+{ord(char):04X}" if char else "?"
            code, message = "unexpected-character", f"unexpected character `{shown}`"
            hint = "names are letters, digits and `_`; text goes in double quotes"
            if char in "&|!-<>~" and re.match(r"\s*(always|region)\b", _line(text, line)):
                hint = "formulas and regions use words: `and`, `or`, `not`, `implies` (formulas only)"
        return SpecError(Diagnostic(filename, line, column, message, hint, "error", _line(text, line), 1, code))
    line, column = getattr(error, "line", 1) or 1, getattr(error, "column", 1) or 1
    return SpecError(Diagnostic(filename, line, column, "the spec could not be parsed", None, "error", _line(text, line), 1, "syntax"))


def _line(text: str, line: int) -> str:
    """One line of `text` (a syntax error reports one, so a scan of the text is paid once)."""
    start = 0
    for _ in range(line - 1):
        start = text.find("\n", start) + 1
        if start == 0:
            return ""
    end = text.find("\n", start)
    return text[start : end if end >= 0 else len(text)].rstrip("\r")


def _line_end(text: str, line: int, column: int) -> tuple[int, int]:
    """An unexpected newline token starts at the end of the line it ends: point there."""
    source = _line(text, line)
    return line, max(1, min(column, len(source.rstrip()) + 1))
