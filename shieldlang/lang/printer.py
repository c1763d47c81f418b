"""Syntax tree to canonical text. Parsing the output again gives an equal tree.

Printing needs no parser (no lark import), so the compiler can name rules with it cheaply.

Canonical layout: the `shield` line, then the world, safety, preferences and explanations blocks
in that order, separated by a blank line; two-space indentation; map cells separated by one
space; directions in preferences as compass words ("prefer going north", the paper's phrasing)
and in `never go` as action words ("never go up in kitchen").
"""

from __future__ import annotations

from shieldlang.lang import syntax as ast


def quote(text: str) -> str:
    """A string literal of the language; `shieldlang.lang.parser.unquote` reads it back."""
    escaped = text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n").replace("\t", "\\t")
    return f'"{escaped}"'


COMPASS = {
    ast.Direction.UP: "north",
    ast.Direction.RIGHT: "east",
    ast.Direction.DOWN: "south",
    ast.Direction.LEFT: "west",
}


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
        letter = item.letter if (item.letter.isalnum() and len(item.letter) == 1) else quote(item.letter)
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


def format_option_value(value: ast.OptionValue) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return quote(value)
    if isinstance(value, int):
        return str(value)
    return repr(float(value))


def format_gym_item(item: ast.GymItem) -> str:
    if isinstance(item, ast.GymOption):
        return f"option {item.name} {format_option_value(item.value)}"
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
        return f"never go {rule.direction.word} in {rule.label}"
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


def format_spec(tree: ast.SpecFile) -> str:
    """The whole file in canonical layout, ending in a newline."""
    blocks: list[list[str]] = []
    if tree.name is not None:
        blocks.append([f"shield {quote(tree.name)}"])
    world = tree.world
    if isinstance(world, ast.GridWorld):
        head = "world grid" + (f" {world.size[0]} by {world.size[1]}" if world.size else "") + " {"
        body = [line for item in world.items for line in format_grid_item(item)]
    else:
        head = f"world gym {quote(world.env_id)} {{"
        body = [format_gym_item(item) for item in world.items]
    blocks.append([head, *("  " + line for line in body), "}"])
    if tree.safety is not None:
        lines = ([f"lookahead {tree.safety.lookahead}"] if tree.safety.lookahead is not None else []) + [
            format_safety_rule(rule) for rule in tree.safety.rules
        ]
        blocks.append(["safety {", *("  " + line for line in lines), "}"])
    if tree.preferences is not None:
        lines = [format_preference_rule(rule) for rule in tree.preferences.rules]
        blocks.append(["preferences {", *("  " + line for line in lines), "}"])
    if tree.explanations is not None:
        width = max((len(t.kind.value) for t in tree.explanations.templates), default=0)
        lines = [f"{t.kind.value.ljust(width)} {quote(t.text)}" for t in tree.explanations.templates]
        blocks.append(["explanations {", *("  " + line for line in lines), "}"])
    return "\n\n".join("\n".join(block) for block in blocks) + "\n"
