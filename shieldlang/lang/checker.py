"""Syntax tree to checked spec: every name resolved, every cell inside the grid, every template valid.

The checker walks the whole file and collects **all** its errors before raising one `SpecError`,
so a user fixes a file in one pass. Label names are resolved here (a plural such as `humans`
finds `human`), and the tree it returns carries the resolved names, so nothing downstream has to
know about synonyms.
"""

from __future__ import annotations

import dataclasses
import difflib
import re
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from shieldlang.errors import Diagnostic, SpecError, diagnostic_at
from shieldlang.lang import syntax as ast
from shieldlang.lang.spec import DEFAULT_REWARDS, DEFAULT_TEMPLATES, PLACEHOLDERS, GridLayout, Spec
from shieldlang.lang.syntax import Span

BUILTIN_LETTERS = {".": "free", "#": "obstacle", "S": "start", "G": "goal"}
BUILTIN_GRID_LABELS = ("obstacle", "goal", "start", "free")


class _Context:
    """Source text, filename and the growing list of diagnostics of one check."""

    def __init__(self, source: str, filename: str) -> None:
        self.source = source
        self.filename = filename
        self.lines = source.splitlines()
        self.errors: list[Diagnostic] = []

    def error(self, span: Span, message: str, hint: str | None = None) -> None:
        self.errors.append(diagnostic_at(self.source, self.filename, span, message, hint))

    def line(self, number: int) -> str:
        return self.lines[number - 1] if 0 < number <= len(self.lines) else ""

    def word_span(self, span: Span, word: str, last: bool = False) -> Span:
        """The span of `word` (a whole word) inside the first line of `span`, else `span` itself."""
        text = self.line(span.line)
        start = max(span.column - 1, 0)
        hits = [m for m in re.finditer(rf"(?<![\w-]){re.escape(word)}(?![\w-])", text) if m.start() >= start]
        if not hits:
            return span
        hit = hits[-1] if last else hits[0]
        return Span(span.line, hit.start() + 1, span.line, hit.end() + 1)

    def text_after(self, span: Span, keyword: str) -> Span:
        """The span of the token right after `keyword` on the first line of `span`."""
        text = self.line(span.line)
        match = re.search(rf"\b{re.escape(keyword)}\s+(\S+)", text[max(span.column - 1, 0) :])
        if not match:
            return span
        column = max(span.column - 1, 0) + match.start(1) + 1
        return Span(span.line, column, span.line, column + len(match.group(1)))


def _did_you_mean(name: str, known: Iterable[str]) -> str | None:
    known = sorted(set(known))
    match = difflib.get_close_matches(name, known, n=1, cutoff=0.6)
    if match:
        return f"did you mean `{match[0]}`?"
    if known:
        return "known labels here: " + ", ".join(f"`{k}`" for k in known)
    return None


class _Labels:
    """The label names of a world and how a written name resolves to one."""

    def __init__(self, context: _Context, state: Iterable[str], transition: Iterable[str]) -> None:
        self.context = context
        self.state = set(state)
        self.transition = set(transition)

    @staticmethod
    def _singular(name: str, known: set[str]) -> str | None:
        if name in known:
            return name
        for suffix in ("es", "s"):
            if name.endswith(suffix) and name[: -len(suffix)] in known:
                return name[: -len(suffix)]
        return None

    def resolve(self, name: str, span: Span, *, last: bool = False) -> str:
        found = self._singular(name, self.state)
        if found is not None:
            return found
        where = self.context.word_span(span, name, last=last)
        if self._singular(name, self.transition) is not None:
            self.context.error(
                where,
                f"`{name}` labels transitions, not places",
                f"use `never take {name}` for a transition label",
            )
        else:
            self.context.error(where, f"unknown label `{name}`", _did_you_mean(name, self.state))
        return name

    def resolve_transition(self, name: str, span: Span) -> str:
        found = self._singular(name, self.transition)
        if found is not None:
            return found
        where = self.context.word_span(span, name, last=True)
        if self._singular(name, self.state) is not None:
            self.context.error(
                where,
                f"`{name}` labels places, not transitions: `never take` needs a transition label",
                f"use `never enter {name}` for places",
            )
        elif not self.transition:
            self.context.error(
                where,
                f"`never take {name}`: this world has no transition labels",
                "transition labels are declared in a gym world: `label NAME = reward below N`",
            )
        else:
            self.context.error(where, f"unknown transition label `{name}`", _did_you_mean(name, self.transition))
        return name


# ------------------------------------------------------------------ the grid


def _map_cell_span(context: _Context, row: ast.MapRow, index: int) -> Span:
    """Where the `index`-th cell of a map row was written (spaces between cells skipped)."""
    text = context.line(row.span.line)
    seen = -1
    for position in range(max(row.span.column - 1, 0), len(text)):
        if not text[position].isspace():
            seen += 1
            if seen == index:
                return Span(row.span.line, position + 1, row.span.line, position + 2)
    return row.span


def _check_cells(context: _Context, cells: Sequence[ast.CellRef], rows: int, cols: int) -> list[tuple[int, int]]:
    inside = []
    for cell in cells:
        if 0 <= cell.row < rows and 0 <= cell.col < cols:
            inside.append((cell.row, cell.col))
        else:
            context.error(
                cell.span,
                f"cell ({cell.row}, {cell.col}) is outside the grid",
                f"this grid has rows 0..{rows - 1} and cols 0..{cols - 1}",
            )
    return inside


def _grid_label_names(world: ast.GridWorld) -> set[str]:
    names = set(BUILTIN_GRID_LABELS)
    for item in world.items:
        if isinstance(item, ast.Legend):
            names.add(item.label)
        elif isinstance(item, (ast.LabelDecl, ast.RegionRect, ast.RegionCells)):
            names.add(item.name)
    return names


def _check_grid(context: _Context, world: ast.GridWorld) -> GridLayout | None:
    maps = [item for item in world.items if isinstance(item, ast.MapLayout)]
    legends = [item for item in world.items if isinstance(item, ast.Legend)]
    for extra in maps[1:]:
        context.error(extra.span, "a second map; a grid has one", f"the first map is at line {maps[0].span.line}")
    layout_map = maps[0] if maps else None
    if layout_map is not None and world.size is not None:
        context.error(
            context.word_span(world.span, "by"),
            f"this grid has both a size ({world.size[0]} by {world.size[1]}) and a map",
            "remove `R by C`: the map gives the size",
        )
        return None
    if layout_map is None and world.size is None:
        context.error(
            context.word_span(world.span, "grid"),
            "a grid needs a map or a size",
            'write `world grid { map """ ... """ }` or `world grid 5 by 6 { ... }`',
        )
        return None

    legend_letters: dict[str, str] = {}
    for legend in legends:
        letter_span = context.word_span(legend.span, legend.letter) if legend.letter.isalnum() else legend.span
        if len(legend.letter) != 1 or legend.letter.isspace():
            context.error(letter_span, f"a legend letter is one character, not `{legend.letter}`", "e.g. `legend H = human`")
        elif legend.letter in BUILTIN_LETTERS:
            context.error(
                letter_span,
                f"`{legend.letter}` is built in ({BUILTIN_LETTERS[legend.letter]}); pick another letter",
                "the built-in letters are `.` free, `#` obstacle, `S` start, `G` goal",
            )
        elif legend.letter in legend_letters:
            context.error(letter_span, f"the letter `{legend.letter}` is declared twice", None)
        elif legend.label in ("start", "free"):
            context.error(
                context.word_span(legend.span, legend.label, last=True),
                f"`{legend.label}` is built in; a legend letter cannot mean it",
                None,
            )
        else:
            legend_letters[legend.letter] = legend.label

    if layout_map is not None:
        grid = _decode_map(context, layout_map, legend_letters)
        if grid is None:
            return None
        letters, rows, cols = grid
    else:
        assert world.size is not None
        rows, cols = world.size
        if rows < 1 or cols < 1:
            context.error(world.span, f"a grid needs at least one row and one column, not {rows} by {cols}", None)
            return None
        letters = np.full((rows, cols), ord("."), dtype=np.uint8)

    obstacles = letters == ord("#")
    goals = letters == ord("G")
    starts_in_map = [(int(r), int(c)) for r, c in np.argwhere(letters == ord("S"))]
    labels: dict[str, np.ndarray] = {}
    for letter, label in legend_letters.items():
        mask = letters == ord(letter)
        if label == "obstacle":
            obstacles |= mask
        elif label == "goal":
            goals |= mask
        else:
            labels[label] = labels.get(label, np.zeros_like(mask)) | mask

    start_decls = [item for item in world.items if isinstance(item, ast.StartDecl)]
    starts: list[tuple[tuple[int, int], Span]] = []
    for cell in starts_in_map:
        map_row = layout_map.rows[cell[0]] if layout_map else None
        span = _map_cell_span(context, map_row, cell[1]) if map_row else world.span
        starts.append((cell, span))
    for decl in start_decls:
        for inside in _check_cells(context, [decl.cell], rows, cols):
            starts.append((inside, decl.span))
    for item in world.items:
        if isinstance(item, ast.GoalDecl):
            for r, c in _check_cells(context, item.cells, rows, cols):
                goals[r, c] = True
        elif isinstance(item, ast.ObstacleDecl):
            for r, c in _check_cells(context, item.cells, rows, cols):
                obstacles[r, c] = True
    if not starts:
        context.error(
            context.word_span(world.span, "grid"),
            "the grid has no start",
            "mark one cell `S` in the map, or add `start (row, col)`",
        )
    for cell, span in starts[1:]:
        context.error(
            span,
            f"a second start at {cell}; a grid has exactly one",
            f"the first start is at {starts[0][0]}",
        )
    if not goals.any():
        context.error(
            context.word_span(world.span, "grid"),
            "the grid has no goal",
            "mark at least one cell `G` in the map, or add `goal (row, col)`",
        )
    clash = obstacles & goals
    if clash.any():
        r, c = (int(v) for v in np.argwhere(clash)[0])
        context.error(world.span, f"cell ({r}, {c}) is both an obstacle and a goal", None)
    start = starts[0][0] if starts else (0, 0)
    if starts and (obstacles[start] or goals[start]):
        context.error(starts[0][1], f"the start {start} is on an {'obstacle' if obstacles[start] else 'goal'}", None)

    regions: dict[str, Span] = {}
    for item in world.items:
        if isinstance(item, ast.LabelDecl):
            if item.name in BUILTIN_GRID_LABELS:
                context.error(context.word_span(item.span, item.name), f"`{item.name}` is a built-in label", "pick another name")
                continue
            if item.name in regions:
                context.error(
                    context.word_span(item.span, item.name), f"`{item.name}` is already a region (line {regions[item.name].line})", None
                )
                continue
            mask = labels.get(item.name, np.zeros((rows, cols), dtype=bool)).copy()
            for r, c in _check_cells(context, item.cells, rows, cols):
                mask[r, c] = True
            labels[item.name] = mask
        elif isinstance(item, (ast.RegionRect, ast.RegionCells)):
            name_span = context.word_span(item.span, item.name)
            if item.name in BUILTIN_GRID_LABELS:
                context.error(name_span, f"`{item.name}` is a built-in label", "pick another name")
                continue
            if item.name in labels or item.name in regions:
                context.error(name_span, f"`{item.name}` is already defined", "a region needs a name of its own")
                continue
            mask = np.zeros((rows, cols), dtype=bool)
            if isinstance(item, ast.RegionRect):
                (a, b), (c, d) = item.rows, item.cols
                if a > b or c > d:
                    context.error(item.span, f"region `{item.name}`: a range runs from low to high, not {a}..{b} / {c}..{d}", None)
                    continue
                if b >= rows or d >= cols:
                    context.error(
                        item.span,
                        f"region `{item.name}` (rows {a}..{b}, cols {c}..{d}) is outside the grid",
                        f"this grid has rows 0..{rows - 1} and cols 0..{cols - 1}",
                    )
                    continue
                mask[a : b + 1, c : d + 1] = True
            else:
                for r, c in _check_cells(context, item.cells, rows, cols):
                    mask[r, c] = True
            regions[item.name] = item.span
            labels[item.name] = mask

    free = ~obstacles & ~goals
    start_mask = np.zeros((rows, cols), dtype=bool)
    start_mask[start] = True
    all_labels = {"obstacle": obstacles, "goal": goals, "start": start_mask, "free": free, **labels}

    rewards = dict(DEFAULT_REWARDS)
    seen_rewards: dict[str, Span] = {}
    for item in world.items:
        if not isinstance(item, ast.RewardDecl):
            continue
        target_span = context.word_span(item.span, item.target)
        if item.target in seen_rewards:
            context.error(target_span, f"`reward {item.target}` is given twice", f"the first is at line {seen_rewards[item.target].line}")
            continue
        if item.target != "step" and item.target not in all_labels:
            context.error(target_span, f"`reward {item.target}`: unknown label", _did_you_mean(item.target, ["step", *all_labels]))
            continue
        seen_rewards[item.target] = item.span
        rewards[item.target] = item.value
    return GridLayout(rows, cols, start, obstacles, goals, all_labels, rewards)


def _decode_map(context: _Context, layout: ast.MapLayout, legend: dict[str, str]) -> tuple[np.ndarray, int, int] | None:
    """The map as a uint8 letter array, checked with numpy (no Python loop per cell)."""
    rows = layout.rows
    if not rows:
        context.error(layout.span, "the map is empty", 'give one line per row between the `"""`, e.g. `S . G`')
        return None
    width = len(rows[0].cells)
    ragged = False
    for index, row in enumerate(rows[1:], start=1):
        if len(row.cells) != width:
            ragged = True
            context.error(
                row.span,
                f"map row {index} has {len(row.cells)} cells, but row 0 has {width}",
                "every row of the map needs the same number of cells",
            )
    if ragged:
        return None
    text = "".join(row.cells for row in rows)
    if not text.isascii():
        position = next(i for i, ch in enumerate(text) if not ch.isascii())
        row_index, col_index = divmod(position, width)
        context.error(
            _map_cell_span(context, rows[row_index], col_index),
            f"map letter `{text[position]}` is not ASCII",
            "map cells are `.`, `#`, `S`, `G` or a letter declared with `legend`",
        )
        return None
    letters = np.frombuffer(text.encode("ascii"), dtype=np.uint8).reshape(len(rows), width)
    known = set(BUILTIN_LETTERS) | set(legend)
    for code in np.unique(letters):
        letter = chr(int(code))
        if letter in known:
            continue
        row_index, col_index = (int(v) for v in np.argwhere(letters == code)[0])
        context.error(
            _map_cell_span(context, rows[row_index], col_index),
            f"map letter `{letter}` is not declared",
            f"declare it in the world block, e.g. `legend {letter} = NAME`",
        )
    return letters.copy(), len(rows), width


# ------------------------------------------------------------------ rules


def _check_safety(context: _Context, safety: ast.Safety, labels: _Labels, is_grid: bool) -> ast.Safety:
    for extra in safety.lookahead_spans[1:]:
        context.error(extra, "`lookahead` is given twice", None)
    if safety.lookahead_spans:
        first = safety.lookahead_spans[0]
        if safety.lookahead != 1:
            context.error(
                context.text_after(first, "lookahead"),
                f"`lookahead {safety.lookahead}` is not supported; only `lookahead 1` (the paper's one-step shield)",
                "remove the line for the full shield (the default)",
            )
        if safety.rules and safety.rules[0].span.line < first.line:
            context.error(first, "`lookahead` must be the first line of the safety block", None)
    rules: list[ast.SafetyRule] = []
    for rule in safety.rules:
        if isinstance(rule, ast.NeverEnter):
            label = labels.resolve(rule.label, rule.span)
            if rule.probability is not None and not 0.0 <= rule.probability <= 1.0:
                context.error(
                    context.text_after(rule.span, "above"),
                    f"a probability is between 0 and 1, not {rule.probability:g}",
                    "e.g. `never enter hole with probability above 0.1`",
                )
            rules.append(dataclasses.replace(rule, label=label))
        elif isinstance(rule, ast.NeverLeaveGrid):
            if not is_grid:
                context.error(rule.span, "`never leave grid` needs a grid world", "a gym world keeps to its own edges")
            rules.append(rule)
        elif isinstance(rule, ast.NeverGo):
            rules.append(dataclasses.replace(rule, label=labels.resolve(rule.label, rule.span, last=True)))
        elif isinstance(rule, ast.NeverComeWithin):
            rules.append(dataclasses.replace(rule, label=labels.resolve(rule.label, rule.span, last=True)))
        elif isinstance(rule, ast.NeverTake):
            rules.append(dataclasses.replace(rule, label=labels.resolve_transition(rule.label, rule.span)))
    return dataclasses.replace(safety, rules=tuple(rules))


def _check_preferences(context: _Context, preferences: ast.Preferences, labels: _Labels) -> ast.Preferences:
    rules: list[ast.PreferenceRule] = []
    for rule in preferences.rules:
        scope = labels.resolve(rule.scope, rule.span, last=True) if rule.scope is not None else None
        if isinstance(rule, ast.PreferAwayFrom):
            label = labels.resolve(rule.label, rule.span)
            rules.append(dataclasses.replace(rule, label=label, scope=scope))
            continue
        if isinstance(rule, ast.PreferTowardsGoal) and "goal" not in labels.state:
            context.error(rule.span, "`prefer going towards goal` needs a `goal` label", 'in a gym world: `label goal = tile "G"`')
        if isinstance(rule, ast.PreferAvoiding) and "obstacle" not in labels.state:
            context.error(rule.span, "`prefer avoiding obstacles` needs an `obstacle` label", 'in a gym world: `label obstacle = tile "H"`')
        rules.append(dataclasses.replace(rule, scope=scope))
    return dataclasses.replace(preferences, rules=tuple(rules))


def _check_template(context: _Context, template: ast.Template) -> None:
    """Placeholders, braces: positions are read from the raw string on its line."""
    line = context.line(template.span.line)
    start = template.span.column - 1
    end = template.span.end_column - 1 if template.span.end_line == template.span.line else len(line)
    raw = line[start:end]
    position = 1  # skip the opening quote
    while position < len(raw) - 1:
        char = raw[position]
        column = template.span.column + position
        if char == "{":
            if raw.startswith("{{", position):
                position += 2
                continue
            close = raw.find("}", position)
            if close < 0 or close >= len(raw) - 1:
                context.error(
                    Span(template.span.line, column, template.span.line, column + 1),
                    "unclosed `{` in this template",
                    "close the placeholder with `}`, or write `{{` for a literal brace",
                )
                return
            name = raw[position + 1 : close]
            if name not in PLACEHOLDERS:
                match = difflib.get_close_matches(name, PLACEHOLDERS, n=1, cutoff=0.5)
                hint = f"did you mean `{{{match[0]}}}`?" if match else "placeholders: " + ", ".join(f"{{{p}}}" for p in PLACEHOLDERS)
                context.error(
                    Span(template.span.line, column, template.span.line, column + close - position + 1),
                    f"unknown placeholder `{{{name}}}`",
                    hint,
                )
            position = close + 1
            continue
        if char == "}":
            if raw.startswith("}}", position):
                position += 2
                continue
            context.error(
                Span(template.span.line, column, template.span.line, column + 1),
                "a `}` with no `{` before it",
                "write `}}` for a literal brace",
            )
            return
        position += 2 if char == "\\" else 1


def _check_explanations(context: _Context, explanations: ast.Explanations) -> dict[ast.TemplateKind, str]:
    templates = dict(DEFAULT_TEMPLATES)
    seen: dict[ast.TemplateKind, Span] = {}
    for template in explanations.templates:
        if template.kind in seen:
            context.error(template.span, f"a second `{template.kind.value}` template", f"the first is at line {seen[template.kind].line}")
            continue
        seen[template.kind] = template.span
        _check_template(context, template)
        templates[template.kind] = template.text
    return templates


# ------------------------------------------------------------------ the file


def check(tree: ast.SpecFile, source: str, filename: str = "<string>", *, allow_import: bool = False) -> Spec:
    """Check a parsed file; raise one SpecError holding every problem, sorted by position."""
    context = _Context(source, filename)
    world: GridLayout | ast.GymWorld | None
    if isinstance(tree.world, ast.GridWorld):
        world = _check_grid(context, tree.world)
        labels = _Labels(context, _grid_label_names(tree.world), ())
        is_grid = True
    else:
        world = tree.world
        _check_gym(context, tree.world, allow_import)
        state = [i.name for i in tree.world.items if isinstance(i, ast.TileLabel)]
        transition = [i.name for i in tree.world.items if isinstance(i, ast.RewardBelowLabel)]
        labels = _Labels(context, state, transition)
        is_grid = False

    safety = _check_safety(context, tree.safety, labels, is_grid) if tree.safety else None
    preferences = _check_preferences(context, tree.preferences, labels) if tree.preferences else None
    templates = _check_explanations(context, tree.explanations) if tree.explanations else dict(DEFAULT_TEMPLATES)
    if context.errors:
        raise SpecError(context.errors)
    assert world is not None
    resolved = dataclasses.replace(tree, safety=safety, preferences=preferences)
    name = tree.name or _stem(filename)
    return Spec(resolved, name, filename, source, world, templates)


def _check_gym(context: _Context, world: ast.GymWorld, allow_import: bool) -> None:
    seen: dict[str, Span] = {}
    for item in world.items:
        key = ("option " if isinstance(item, ast.GymOption) else "label ") + item.name
        if key in seen:
            context.error(context.word_span(item.span, item.name), f"`{key}` is given twice", f"the first is at line {seen[key].line}")
        seen[key] = item.span
    try:
        from shieldlang.worlds.gym import validate_gym_world
    except ImportError:  # pragma: no cover - only while the gym world module is absent
        return
    problems: Sequence[tuple[Span, str, Any]] = validate_gym_world(world, allow_import=allow_import)
    for span, message, hint in problems:
        context.error(span, message, hint)


def _stem(filename: str) -> str:
    base = re.split(r"[\\/]", filename)[-1]
    return base.rsplit(".", 1)[0] if "." in base else base
