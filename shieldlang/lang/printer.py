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
        return [f"reward {item.target} {format_number(item.value)}"]
    raise TypeError(f"not a grid item: {item!r}")


def _format_option_value(value: ast.OptionValue) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return quote(value)
    if isinstance(value, int):
        return str(value)
    return repr(float(value))


def format_gym_item(item: ast.GymItem) -> str:
    if isinstance(item, ast.GymOption):
        return f"option {item.name} {_format_option_value(item.value)}"
    if isinstance(item, ast.TileLabel):
        return f"label {item.name} = tile {quote(item.tile)}"
    if isinstance(item, ast.RewardBelowLabel):
        return f"label {item.name} = reward below {format_number(item.threshold)}"
    raise TypeError(f"not a gym item: {item!r}")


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
        return f"never come within {rule.distance} of {rule.label}"
    if isinstance(rule, ast.NeverTake):
        return f"never take {rule.label}"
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
    else:
        raise TypeError(f"not a preference rule: {rule!r}")
    if rule.scope is not None:
        text += f" in {rule.scope}"
    return text


def format_preference_rule(rule: ast.PreferenceRule) -> str:
    """Canonical text of one preference rule: "prefer avoiding obstacles clockwise", ..."""
    if isinstance(rule, ast.PreferTowardsGoal):
        return "prefer going towards goal" + (f" in {rule.scope}" if rule.scope is not None else "")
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
        lines = [_Line(world.span.line, 0, f"world gym {quote(world.env_id)} {{")]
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
