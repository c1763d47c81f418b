"""Syntax tree to canonical text. Parsing the output again gives an equal tree.

Printing needs no parser (no lark import), so the compiler can name rules with it cheaply.

Canonical layout: the `shield` line, then the world, safety, preferences and explanations blocks
in that order, separated by a blank line; two-space indentation; map cells separated by one
space; directions as compass words everywhere ("prefer going north", the paper's phrasing, and
"never go north in kitchen"). Comments are kept: a comment on its own line stays above the line
it stood above, a comment after code stays after that code.
"""

from __future__ import annotations

import bisect
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

from shieldlang.lang import syntax as ast


def quote(text: str) -> str:
    """A string literal of the language; `shieldlang.lang.parser.unquote` reads it back."""
    escaped = text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n").replace("\t", "\\t")
    return f'"{escaped}"'


COMPASS = {d: d.compass for d in ast.Direction}


def format_number(value: float) -> str:
    """`-1` for whole numbers, the shortest round-tripping text otherwise."""
    if float(value).is_integer() and abs(value) < 1e15:
        return str(int(value))
    return repr(float(value))


def _cells(cells: tuple[ast.CellRef, ...]) -> str:
    return ", ".join(f"({c.row}, {c.col})" for c in cells)


def format_grid_item(item: ast.GridItem) -> list[str]:
    if isinstance(item, ast.MapLayout):
        return ['map """', *("  " + " ".join(row.cells) for row in item.rows), '"""']
    if isinstance(item, ast.Legend):
        plain = len(item.letter) == 1 and item.letter.isascii() and item.letter.isalnum()
        letter = item.letter if plain else quote(item.letter)
        return [f"legend {letter} = {item.label}"]
    if isinstance(item, ast.StartDecl):
        return [f"start ({item.cell.row}, {item.cell.col})"]
    if isinstance(item, ast.GoalDecl):
        return [f"goal {_cells(item.cells)}"]
    if isinstance(item, ast.ObstacleDecl):
        return [f"obstacle {_cells(item.cells)}"]
    if isinstance(item, ast.LabelDecl):
        return [f"label {item.name} {_cells(item.cells)}"]
    if isinstance(item, ast.RegionRect):
        return [f"region {item.name} rows {item.rows[0]}..{item.rows[1]} cols {item.cols[0]}..{item.cols[1]}"]
    if isinstance(item, ast.RegionCells):
        return [f"region {item.name} cells {_cells(item.cells)}"]
    if isinstance(item, ast.RewardDecl):
        return [f"reward {item.target} {format_number(item.value)}" + (" once" if item.once else "")]
    if isinstance(item, ast.RegionAlgebra):
        return [format_region_algebra(item)]
    if isinstance(item, ast.MovesDecl):
        return [f"moves {item.count}" + (" with stay" if item.stay else "")]
    if isinstance(item, ast.SlipDecl):
        return [f"slip {format_number(item.probability)}"]
    if isinstance(item, ast.AgentDecl):
        head = f"agent {item.name} starts ({item.start.row}, {item.start.col})"
        if item.route is not None:
            return [f"{head} walks {_cells(item.route)}"]
        return [f"{head} wanders in {item.wanders_in}"]
    raise TypeError(f"not a grid item: {item!r}")


#: Binding strength of region operators: `not` binds tightest, then `and`, then `or`.
_REGION_LEVEL = {ast.RegionOr: 1, ast.RegionAnd: 2, ast.RegionNot: 3, ast.RegionName: 4}


def format_region_expr(expr: ast.RegionExpr, level: int = 0) -> str:
    """A region expression with the fewest parentheses that parse back to the same tree
    (`and`/`or` group to the left, so a right operand of the same operator is parenthesized)."""
    own = _REGION_LEVEL[type(expr)]
    if isinstance(expr, ast.RegionName):
        text = expr.name
    elif isinstance(expr, ast.RegionNot):
        text = "not " + format_region_expr(expr.operand, own)
    else:
        word = "or" if isinstance(expr, ast.RegionOr) else "and"
        text = f"{format_region_expr(expr.left, own)} {word} {format_region_expr(expr.right, own + 1)}"
    return f"({text})" if own < level else text


def format_region_algebra(item: ast.RegionAlgebra) -> str:
    return f"region {item.name} = {format_region_expr(item.expr)}"


#: Binding strength of formula operators, loosest first (`implies` groups to the right, `or`,
#: `and`, `since` to the left), then the unary operators and the atoms.
_FORMULA_LEVEL = {"implies": 1, "or": 2, "and": 3, "since": 4}
_UNARY_LEVEL = 5
_ATOM_LEVEL = 6


def format_formula(formula: ast.Formula, level: int = 0) -> str:
    """A past-time formula in canonical text, parenthesized only where the tree needs it."""
    if isinstance(formula, ast.FormulaConst):
        return "true" if formula.value else "false"
    if isinstance(formula, ast.FormulaIn):
        return f"in {formula.label}"
    if isinstance(formula, ast.FormulaDid):
        return f"did {COMPASS[formula.direction]}"
    if isinstance(formula, ast.FormulaBinary):
        own = _FORMULA_LEVEL[formula.op]
        right_assoc = formula.op == "implies"
        left = format_formula(formula.left, own + 1 if right_assoc else own)
        right = format_formula(formula.right, own if right_assoc else own + 1)
        text = f"{left} {formula.op} {right}"
    elif isinstance(formula, ast.FormulaNot):
        own = _UNARY_LEVEL
        text = "not " + format_formula(formula.operand, own)
    elif isinstance(formula, ast.FormulaUnary):
        own = _UNARY_LEVEL
        bound = f" within {formula.within}" if formula.within is not None else ""
        text = f"{formula.op}{bound} {format_formula(formula.operand, own)}"
    else:
        raise TypeError(f"not a formula: {formula!r}")
    return f"({text})" if own < level else text


def _format_option_value(value: ast.OptionValue) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return quote(value)
    if isinstance(value, int):
        return str(value)
    return repr(float(value))


def format_gym_item(item: ast.GymItem | ast.MinigridItem | ast.PrismItem) -> str:
    """One item of a gym, minigrid or prism world."""
    if isinstance(item, ast.GymOption):
        return f"option {item.name} {_format_option_value(item.value)}"
    if isinstance(item, ast.TileLabel):
        return f"label {item.name} = tile {quote(item.tile)}"
    if isinstance(item, ast.RewardBelowLabel):
        return f"label {item.name} = reward below {format_number(item.threshold)}"
    if isinstance(item, ast.RegionAlgebra):
        return format_region_algebra(item)
    if isinstance(item, ast.ObjectLabel):
        return f"label {item.name} = {item.kind} {quote(item.object_type)}"
    if isinstance(item, ast.ConstantDecl):
        return f"constant {item.name} {_format_option_value(item.value)}"
    if isinstance(item, ast.PrismLabel):
        return f"label {item.name} = {quote(item.expression)}"
    raise TypeError(f"not a world item: {item!r}")


def _steps(count: int, word: str) -> str:
    """`1 step`, `3 steps`: both parse to the same rule."""
    return f"{count} {word}" if count == 1 else f"{count} {word}s"


def format_safety_rule(rule: ast.SafetyRule) -> str:
    """Canonical text of one safety rule: "never enter obstacle", "never leave grid", ..."""
    if isinstance(rule, ast.NeverEnter):
        text = f"never enter {rule.label}"
        if rule.probability is not None:
            text += f" with probability above {format_number(rule.probability)}"
        return text
    if isinstance(rule, ast.NeverLeaveGrid):
        return "never leave grid"
    if isinstance(rule, ast.NeverGo):
        return f"never go {COMPASS[rule.direction]} in {rule.label}"
    if isinstance(rule, ast.NeverComeWithin):
        if rule.walking:
            return f"never come within {_steps(rule.distance, 'move')} of {rule.label}"
        return f"never come within {rule.distance} of {rule.label}"
    if isinstance(rule, ast.NeverTake):
        return f"never take {rule.label}"
    if isinstance(rule, ast.NeverEnterGoing):
        return f"never enter {rule.label} {'except going' if rule.exception else 'going'} {COMPASS[rule.direction]}"
    if isinstance(rule, ast.NeverEnterVisiting):
        return f"never enter {rule.label} {'after' if rule.after else 'before'} visiting {rule.visited}"
    if isinstance(rule, ast.NeverEnterMoreThan):
        return f"never enter {rule.label} more than {_steps(rule.times, 'time')}"
    if isinstance(rule, ast.NeverStayFor):
        return f"never stay in {rule.label} for more than {_steps(rule.steps, 'step')}"
    if isinstance(rule, ast.ReachWithin):
        return f"after visiting {rule.trigger}, reach {rule.target} within {_steps(rule.steps, 'step')}"
    if isinstance(rule, ast.Always):
        return f"always {format_formula(rule.formula)}"
    raise TypeError(f"not a safety rule: {rule!r}")


def preference_phrase(rule: ast.PreferenceRule) -> str:
    """The words after `prefer`: what `{preference}` renders ("avoiding obstacles clockwise")."""
    if isinstance(rule, ast.PreferDirection):
        text = f"going {COMPASS[rule.direction]}"
    elif isinstance(rule, ast.PreferAvoiding):
        text = f"avoiding obstacles {rule.rotation.value}"
    elif isinstance(rule, ast.PreferTowardsGoal):
        text = "going towards the goal"
    elif isinstance(rule, ast.PreferAwayFrom):
        text = f"staying away from {rule.label}"
    elif isinstance(rule, ast.PreferTowards):
        text = f"going towards {rule.label}"
    else:
        raise TypeError(f"not a preference rule: {rule!r}")
    return text + _preference_scopes(rule)


def _preference_scopes(rule: ast.PreferenceRule) -> str:
    """` in LABEL` and then ` until visiting L` / ` after visiting L`, as far as given."""
    text = f" in {rule.scope}" if rule.scope is not None else ""
    if rule.visit is not None:
        text += f" {'after' if rule.visit.after else 'until'} visiting {rule.visit.label}"
    return text


def format_preference_rule(rule: ast.PreferenceRule) -> str:
    """Canonical text of one preference rule: "prefer avoiding obstacles clockwise", ..."""
    if isinstance(rule, ast.PreferTowardsGoal):
        return "prefer going towards goal" + _preference_scopes(rule)
    return "prefer " + preference_phrase(rule)


@dataclass
class _Line:
    """One printed line, the source line it came from (0: none) and the comments it carries."""

    anchor: int
    indent: int
    text: str
    closes: bool = False
    above: list[str] = field(default_factory=list)
    after: list[str] = field(default_factory=list)


def _world_lines(world: ast.World) -> list[_Line]:
    if isinstance(world, ast.GridWorld):
        head = "world grid" + (f" {world.size[0]} by {world.size[1]}" if world.size else "") + " {"
        lines = [_Line(world.span.line, 0, head)]
        for item in world.items:
            if isinstance(item, ast.MapLayout):
                lines.append(_Line(item.span.line, 2, 'map """'))
                lines.extend(_Line(row.span.line, 4, " ".join(row.cells)) for row in item.rows)
                lines.append(_Line(item.span.end_line, 2, '"""'))
            else:
                lines.extend(_Line(item.span.line, 2, text) for text in format_grid_item(item))
    else:
        if isinstance(world, ast.GymWorld):
            head = f"world gym {quote(world.env_id)} {{"
        elif isinstance(world, ast.MinigridWorld):
            head = f"world minigrid {quote(world.env_id)} {{"
        else:
            head = f"world prism {quote(world.path)} {{"
        lines = [_Line(world.span.line, 0, head)]
        lines.extend(_Line(item.span.line, 2, format_gym_item(item)) for item in world.items)
    lines.append(_Line(world.span.end_line, 0, "}", closes=True))
    return lines


def _block(head: str, span: ast.Span, items: list[tuple[int, str]]) -> list[_Line]:
    return [
        _Line(span.line, 0, head + " {"),
        *(_Line(anchor, 2, text) for anchor, text in items),
        _Line(span.end_line, 0, "}", closes=True),
    ]


def _blocks(tree: ast.SpecFile) -> list[list[_Line]]:
    blocks: list[list[_Line]] = []
    if tree.name is not None:
        blocks.append([_Line(tree.header_span.line, 0, f"shield {quote(tree.name)}")])
    blocks.append(_world_lines(tree.world))
    if tree.safety is not None:
        safety = tree.safety
        items = [(r.span.line, format_safety_rule(r)) for r in safety.rules]
        if safety.lookahead is not None:
            anchor = safety.lookahead_spans[0].line if safety.lookahead_spans else 0
            items.insert(0, (anchor, f"lookahead {safety.lookahead}"))
        blocks.append(_block("safety", safety.span, items))
    if tree.preferences is not None:
        items = [(r.span.line, format_preference_rule(r)) for r in tree.preferences.rules]
        blocks.append(_block("preferences", tree.preferences.span, items))
    if tree.explanations is not None:
        width = max((len(t.kind.value) for t in tree.explanations.templates), default=0)
        items = [(t.span.line, f"{t.kind.value.ljust(width)} {quote(t.text)}") for t in tree.explanations.templates]
        blocks.append(_block("explanations", tree.explanations.span, items))
    return blocks


def _place_comments(lines: list[_Line], comments: Iterable[Any]) -> list[str]:
    """Attach each comment to a printed line; return the ones after every line (end of file).

    A comment on a line that also holds code stays after that code (on the last printed line
    from that source line); a comment on its own line goes above the first printed line that
    came from a later source line."""
    by_anchor: dict[int, _Line] = {}
    for line in lines:
        if line.anchor > 0:
            by_anchor[line.anchor] = line
    anchors = sorted(by_anchor)
    first_from: dict[int, _Line] = {}
    for line in lines:
        if line.anchor > 0:
            first_from.setdefault(line.anchor, line)
    tail: list[str] = []
    for comment in comments:
        if comment.line in by_anchor:
            by_anchor[comment.line].after.append(comment.text)
            continue
        later = bisect.bisect_right(anchors, comment.line)
        if later < len(anchors):
            first_from[anchors[later]].above.append(comment.text)
        else:
            tail.append(comment.text)
    return tail


def format_spec(tree: ast.SpecFile, comments: Iterable[Any] = ()) -> str:
    """The whole file in canonical layout, ending in a newline.

    `comments` (from `shieldlang.lang.parser.comments`) are kept where they were written."""
    blocks = _blocks(tree)
    tail = _place_comments([line for block in blocks for line in block], comments)
    out: list[str] = []
    for index, block in enumerate(blocks):
        if index:
            out.append("")
        for line in block:
            inner = line.indent + 2 if line.closes else line.indent
            out.extend(" " * inner + text for text in line.above)
            text = " " * line.indent + line.text
            out.append(text + "".join("  " + c for c in line.after))
    if tail:
        out.extend(tail)
    return "\n".join(out) + "\n"
