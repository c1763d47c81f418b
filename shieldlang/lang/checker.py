"""Syntax tree to checked spec: every name resolved, every cell inside the grid, every template valid.

The checker walks the whole file and collects **all** its errors before raising one `SpecError`,
so a user fixes a file in one pass. Label names are resolved here (a plural such as `humans`
finds `human`), and the tree it returns carries the resolved names, so nothing downstream has to
know about synonyms.
"""

from __future__ import annotations

import dataclasses
import re
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from collections.abc import Set as AbstractSet

import numpy as np

from shieldlang.errors import BIDI_MARKS, Diagnostic, SpecError, diagnostic_at, did_you_mean
from shieldlang.lang import region_algebra
from shieldlang.lang import syntax as ast
from shieldlang.lang.codes import register
from shieldlang.lang.limits import DEFAULT_MAX_STATES, MAX_FORMULA_DEPTH, MAX_MONITOR_STATES, MAX_TEMPORAL_BOUND, SLOTS_PER_STATE
from shieldlang.lang.parser import STRING_ESCAPES
from shieldlang.lang.spec import BUILTIN_LABELS, BUILTIN_LETTERS, DEFAULT_REWARDS, DEFAULT_TEMPLATES, AgentSpec, GridLayout, Spec
from shieldlang.lang.syntax import Span
from shieldlang.lang.templates import TemplateProblem, parse_template


class _Context:
    """Filename, source and the growing list of diagnostics of one check.

    Every position comes from the syntax tree; the source is only where a diagnostic finds the
    line it quotes (split once for the whole check, see `errors.diagnostic_at`)."""

    def __init__(self, source: str, filename: str) -> None:
        self.source = source
        self.filename = filename
        self.errors: list[Diagnostic] = []

    def error(self, code: str, span: Span, message: str, hint: str | None = None) -> None:
        self.errors.append(diagnostic_at(self.source, self.filename, span, message, hint, code=register(code)))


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

    def resolve(self, name: str, where: Span) -> str:
        found = self._singular(name, self.state)
        if found is not None:
            return found
        if self._singular(name, self.transition) is not None:
            self.context.error(
                "transition-label-as-place",
                where,
                f"`{name}` labels transitions, not places",
                f"use `never take {name}` for a transition label",
            )
        else:
            hint = did_you_mean(name, self.state, known="known labels here")
            self.context.error("unknown-label", where, f"unknown label `{name}`", hint)
        return name

    def resolve_transition(self, name: str, where: Span) -> str:
        found = self._singular(name, self.transition)
        if found is not None:
            return found
        if self._singular(name, self.state) is not None:
            self.context.error(
                "place-label-as-transition",
                where,
                f"`{name}` labels places, not transitions: `never take` needs a transition label",
                f"use `never enter {name}` for places",
            )
        elif not self.transition:
            self.context.error(
                "no-transition-labels",
                where,
                f"`never take {name}`: this world has no transition labels",
                "transition labels are declared in a gym world: `label NAME = reward below N`",
            )
        else:
            hint = did_you_mean(name, self.transition, known="known transition labels here")
            self.context.error("unknown-transition-label", where, f"unknown transition label `{name}`", hint)
        return name


# ------------------------------------------------------------------ the grid


def _check_cells(context: _Context, cells: Sequence[ast.CellRef], rows: int, cols: int) -> list[tuple[int, int]]:
    inside = []
    for cell in cells:
        if 0 <= cell.row < rows and 0 <= cell.col < cols:
            inside.append((cell.row, cell.col))
        else:
            context.error(
                "cell-outside-grid",
                cell.span,
                f"cell ({cell.row}, {cell.col}) is outside the grid",
                f"this grid has rows 0..{rows - 1} and cols 0..{cols - 1}",
            )
    return inside


def _grid_label_names(world: ast.GridWorld) -> set[str]:
    names = set(BUILTIN_LABELS)
    for item in world.items:
        if isinstance(item, ast.Legend):
            names.add(item.label)
        elif isinstance(item, (ast.LabelDecl, ast.RegionRect, ast.RegionCells, ast.RegionAlgebra, ast.AgentDecl)):
            names.add(item.name)
    return names


def _grid_size(context: _Context, world: ast.GridWorld, layout_map: ast.MapLayout | None, max_states: int) -> bool:
    """Whether the grid's size is within `max_states`, reported before any array exists."""
    if layout_map is not None:
        rows, cols = len(layout_map.rows), max((len(row.cells) for row in layout_map.rows), default=0)
        where = layout_map.span
    else:
        assert world.size is not None
        rows, cols = world.size
        where = world.size_span
    if rows * cols <= max_states:
        return True
    context.error(
        "grid-too-large",
        where,
        f"this grid has {rows:,} x {cols:,} = {rows * cols:,} states, more than the limit of {max_states:,}",
        f"if the size is meant, raise the limit: `--max-states {rows * cols}` on the command line, "
        f"`load(..., max_states={rows * cols})` in Python (the tables need about {_bytes(rows * cols * 40)})",
    )
    return False


def _bytes(count: int) -> str:
    for unit in ("bytes", "KB", "MB", "GB", "TB"):
        if count < 1000 or unit == "TB":
            return f"{count:,.0f} {unit}"
        count //= 1000
    return f"{count} TB"  # pragma: no cover - the loop always returns


def _check_legends(context: _Context, legends: Sequence[ast.Legend]) -> dict[str, str]:
    legend_letters: dict[str, str] = {}
    for legend in legends:
        letter_span = legend.letter_span
        if len(legend.letter) != 1 or legend.letter.isspace():
            context.error(
                "legend-letter-length",
                letter_span,
                f"a legend letter is one character, not `{legend.letter}`",
                "e.g. `legend H = human`",
            )
        elif legend.letter in BUILTIN_LETTERS:
            context.error(
                "legend-builtin-letter",
                letter_span,
                f"`{legend.letter}` is built in ({BUILTIN_LETTERS[legend.letter]}); pick another letter",
                "the built-in letters are `.` free, `#` obstacle, `S` start, `G` goal",
            )
        elif legend.letter in legend_letters:
            context.error("legend-letter-twice", letter_span, f"the letter `{legend.letter}` is declared twice", None)
        elif legend.label in ("start", "free"):
            context.error("legend-builtin-label", legend.label_span, f"`{legend.label}` is built in; a legend letter cannot mean it", None)
        else:
            legend_letters[legend.letter] = legend.label
    return legend_letters


def _check_grid(context: _Context, world: ast.GridWorld, max_states: int) -> GridLayout | None:
    maps = [item for item in world.items if isinstance(item, ast.MapLayout)]
    for extra in maps[1:]:
        context.error("second-map", extra.span, "a second map; a grid has one", f"the first map is at line {maps[0].span.line}")
    layout_map = maps[0] if maps else None
    if layout_map is not None and world.size is not None:
        context.error(
            "size-and-map",
            world.size_span,
            f"this grid has both a size ({world.size[0]} by {world.size[1]}) and a map",
            "remove `R by C`: the map gives the size",
        )
        return None
    if layout_map is None and world.size is None:
        context.error(
            "no-map-or-size",
            world.keyword_span,
            "a grid needs a map or a size",
            'write `world grid { map """ ... """ }` or `world grid 5 by 6 { ... }`',
        )
        return None
    if not _grid_size(context, world, layout_map, max_states):
        return None

    legend_letters = _check_legends(context, [item for item in world.items if isinstance(item, ast.Legend)])
    if layout_map is not None:
        grid = _decode_map(context, layout_map, legend_letters)
        if grid is None:
            return None
        letters, rows, cols = grid
    else:
        assert world.size is not None
        rows, cols = world.size
        if rows < 1 or cols < 1:
            context.error("empty-grid", world.size_span, f"a grid needs at least one row and one column, not {rows} by {cols}", None)
            return None
        letters = np.full((rows, cols), ord("."), dtype=np.uint8)

    obstacles = letters == ord("#")
    goals = letters == ord("G")
    labels: dict[str, np.ndarray] = {}
    for letter, label in legend_letters.items():
        mask = letters == ord(letter)
        if label == "obstacle":
            obstacles |= mask
        elif label == "goal":
            goals |= mask
        else:
            labels[label] = labels.get(label, np.zeros_like(mask)) | mask

    starts: list[tuple[tuple[int, int], Span]] = []
    for r, c in np.argwhere(letters == ord("S"))[:2]:
        cell = (int(r), int(c))
        starts.append((cell, layout_map.rows[cell[0]].cell_span(cell[1]) if layout_map else world.span))
    goal_written = False
    for item in world.items:
        if isinstance(item, ast.StartDecl):
            for inside in _check_cells(context, [item.cell], rows, cols):
                starts.append((inside, item.span))
        elif isinstance(item, ast.GoalDecl):
            goal_written = True
            for r, c in _check_cells(context, item.cells, rows, cols):
                goals[r, c] = True
        elif isinstance(item, ast.ObstacleDecl):
            for r, c in _check_cells(context, item.cells, rows, cols):
                obstacles[r, c] = True
    starts.sort(key=lambda found: (found[1].line, found[1].column))
    if not starts and not any(isinstance(item, ast.StartDecl) for item in world.items):
        context.error("no-start", world.keyword_span, "the grid has no start", "mark one cell `S` in the map, or add `start (row, col)`")
    for cell, span in starts[1:]:
        context.error("second-start", span, f"a second start at {cell}; a grid has exactly one", f"the first start is at {starts[0][0]}")
    if not goals.any() and not goal_written:
        context.error(
            "no-goal",
            world.keyword_span,
            "the grid has no goal",
            "mark at least one cell `G` in the map, or add `goal (row, col)`",
        )
    clash = obstacles & goals
    if clash.any():
        r, c = (int(v) for v in np.argwhere(clash)[0])
        context.error("obstacle-and-goal", world.keyword_span, f"cell ({r}, {c}) is both an obstacle and a goal", None)
    start = starts[0][0] if starts else (0, 0)
    if starts and (obstacles[start] or goals[start]):
        what = "an obstacle" if obstacles[start] else "a goal"
        context.error("start-not-free", starts[0][1], f"the start {start} is on {what}", "the robot starts on a free cell")

    _check_regions(context, world, labels, rows, cols)
    free = ~obstacles & ~goals
    start_mask = np.zeros((rows, cols), dtype=bool)
    start_mask[start] = True
    all_labels = {"obstacle": obstacles, "goal": goals, "start": start_mask, "free": free, **labels}
    agent_items = [item for item in world.items if isinstance(item, ast.AgentDecl)]
    agent_names = {item.name for item in agent_items}
    definitions = [item for item in world.items if isinstance(item, ast.RegionAlgebra)]
    for definition in _check_region_algebra(context, definitions, set(all_labels), agent_names):
        all_labels[definition.name] = region_algebra.evaluate(definition.expr, all_labels)
    agents = _check_agents(context, agent_items, all_labels, obstacles)
    moves, stay, slip = _check_motion(context, world)
    rewards, once = _check_rewards(context, world, all_labels, agent_names)
    layout = GridLayout(
        rows, cols, start, obstacles, goals, all_labels, rewards, moves=moves, stay=stay, slip=slip, agents=agents, once_rewards=once
    )
    if not _slots_fit(context, world, layout, max_states):
        return None
    if agents and not _agents_fit(context, layout, agent_items, max_states):
        return None
    return layout


def _slots_fit(context: _Context, world: ast.GridWorld, layout: GridLayout, max_states: int) -> bool:
    """Whether a slippery grid's transitions fit the limit (`limits.SLOTS_PER_STATE` per state),
    known before any array exists; reported at the `slip` line."""
    slots = layout.transition_slots
    if slots <= max_states * SLOTS_PER_STATE:
        return True
    where = next((item.span for item in world.items if isinstance(item, ast.SlipDecl)), world.keyword_span)
    needed = -(-slots // SLOTS_PER_STATE)
    context.error(
        "grid-too-large",
        where,
        f"on a slippery floor this grid has {slots:,} transitions ({layout.n_states:,} cells x "
        f"{len(layout.directions)} actions x 3 outcomes), more than the limit of {max_states:,} states allows "
        f"({SLOTS_PER_STATE} transitions per state)",
        f"if the size is meant, raise the limit: `--max-states {needed}` on the command line, "
        f"`load(..., max_states={needed})` in Python (compiling needs about {_bytes(slots * 50)}); or make the "
        "grid smaller, or drop `stay` and the diagonals",
    )
    return False


def _agents_fit(context: _Context, layout: GridLayout, items: Sequence[ast.AgentDecl], max_states: int) -> bool:
    """Whether the joint world of the robot and its agents is within `max_states`, known
    from the layout before any joint array exists (`worlds.agents.joint_size`)."""
    from shieldlang.worlds.agents import size_hint, size_problem

    problem = size_problem(layout, max_states)
    if problem is None:
        return True
    context.error("agents-too-large", items[0].span, problem, size_hint(layout))
    return False


def _check_regions(context: _Context, world: ast.GridWorld, labels: dict[str, np.ndarray], rows: int, cols: int) -> None:
    """`label` and `region` declarations, added to `labels` in place."""
    regions: dict[str, Span] = {}
    for item in world.items:
        if not isinstance(item, (ast.LabelDecl, ast.RegionRect, ast.RegionCells)):
            continue
        if item.name in BUILTIN_LABELS:
            context.error("builtin-label", item.name_span, f"`{item.name}` is a built-in label", "pick another name")
            continue
        if isinstance(item, ast.LabelDecl):
            if item.name in regions:
                message = f"`{item.name}` is already a region (line {regions[item.name].line})"
                context.error("label-defined-twice", item.name_span, message, "a label and a region need names of their own")
                continue
            mask = labels.get(item.name, np.zeros((rows, cols), dtype=bool)).copy()
            for r, c in _check_cells(context, item.cells, rows, cols):
                mask[r, c] = True
            labels[item.name] = mask
            continue
        if item.name in labels or item.name in regions:
            context.error("label-defined-twice", item.name_span, f"`{item.name}` is already defined", "a region needs a name of its own")
            continue
        mask = np.zeros((rows, cols), dtype=bool)
        if isinstance(item, ast.RegionRect):
            (a, b), (c, d) = item.rows, item.cols
            if a > b or c > d:
                context.error(
                    "region-range-reversed",
                    item.span,
                    f"region `{item.name}`: a range runs from low to high, not {a}..{b} / {c}..{d}",
                    f"write `rows {min(a, b)}..{max(a, b)} cols {min(c, d)}..{max(c, d)}`",
                )
                continue
            if b >= rows or d >= cols:
                context.error(
                    "region-outside-grid",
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


def _check_rewards(
    context: _Context, world: ast.GridWorld, all_labels: dict[str, np.ndarray], agent_names: AbstractSet[str] = frozenset()
) -> tuple[dict[str, float], frozenset[str]]:
    """The reward of each label (an agent's name included: paid when the robot runs into it),
    and the labels whose reward is paid `once` (v2)."""
    rewards = dict(DEFAULT_REWARDS)
    once: set[str] = set()
    seen_rewards: dict[str, Span] = {}
    for item in world.items:
        if not isinstance(item, ast.RewardDecl):
            continue
        if item.target in seen_rewards:
            first = seen_rewards[item.target].line
            context.error("reward-twice", item.target_span, f"`reward {item.target}` is given twice", f"the first is at line {first}")
            continue
        if item.target != "step" and item.target not in all_labels and item.target not in agent_names:
            hint = did_you_mean(item.target, ["step", *all_labels, *agent_names], known="rewards can be given for")
            context.error("reward-unknown-label", item.target_span, f"`reward {item.target}`: unknown label", hint)
            continue
        if item.once and item.target == "step":
            context.error(
                "once-reward-step",
                item.span,
                "`reward step N once`: `step` is paid on every move, so it cannot be paid once",
                "write `reward LABEL N once` for a place, e.g. `reward charger 5 once`",
            )
            continue
        if item.once and item.target in agent_names:
            context.error(
                "once-reward-agent",
                item.span,
                f"`reward {item.target} N once`: `once` pays for the first visit to a place, and {item.target} is not a place: it moves",
                f"write `reward {item.target} N` (paid each time the robot runs into {item.target}), or put `once` on a region",
            )
            continue
        seen_rewards[item.target] = item.span
        rewards[item.target] = item.value
        if item.once:
            once.add(item.target)
    return rewards, frozenset(once)


# ------------------------------------------------------------------ v2: regions, agents, motion


def _resolve_name(name: str, known: Iterable[str]) -> str | None:
    """`name` itself, or its singular (`kitchens` -> `kitchen`) when only that is known."""
    return _Labels._singular(name, set(known))


def _rename_region(expr: ast.RegionExpr, names: Mapping[str, str]) -> ast.RegionExpr:
    """The expression with each name replaced by what it resolved to."""
    if isinstance(expr, ast.RegionName):
        return dataclasses.replace(expr, name=names.get(expr.name, expr.name))
    if isinstance(expr, ast.RegionNot):
        return dataclasses.replace(expr, operand=_rename_region(expr.operand, names))
    return dataclasses.replace(expr, left=_rename_region(expr.left, names), right=_rename_region(expr.right, names))


def _check_region_algebra(
    context: _Context, definitions: Sequence[ast.RegionAlgebra], known: set[str], agents: set[str]
) -> list[ast.RegionAlgebra]:
    """The `region NAME = EXPR` definitions whose names all resolve, in an order where each
    comes after the regions it uses, names resolved (`known`: the world's other labels)."""
    defined: dict[str, ast.RegionAlgebra] = {}
    for definition in definitions:
        if definition.name in BUILTIN_LABELS:
            context.error("builtin-label", definition.name_span, f"`{definition.name}` is a built-in label", "pick another name")
        elif definition.name in known or definition.name in defined:
            context.error(
                "label-defined-twice", definition.name_span, f"`{definition.name}` is already defined", "a region needs a name of its own"
            )
        elif definition.name in agents:
            context.error(
                "label-defined-twice", definition.name_span, f"`{definition.name}` is already an agent", "a region needs a name of its own"
            )
        else:
            defined[definition.name] = definition
    pool = known | set(defined)
    good: list[ast.RegionAlgebra] = []
    for definition in defined.values():
        renames: dict[str, str] = {}
        ok = True
        for used in region_algebra.names(definition.expr):
            if used.name in agents:
                context.error(
                    "region-uses-agent",
                    used.span,
                    f"region `{definition.name}` names the agent `{used.name}`",
                    "an agent moves, a region is a fixed set of cells: name the cells it may be in",
                )
                ok = False
                continue
            found = _resolve_name(used.name, pool)
            if found is None:
                hint = did_you_mean(used.name, pool, known="known labels here")
                context.error("unknown-label", used.span, f"unknown label `{used.name}`", hint)
                ok = False
            elif found != used.name:
                renames[used.name] = found
        if ok:
            good.append(dataclasses.replace(definition, expr=_rename_region(definition.expr, renames)))
    # A region built from a region refused above is refused too (that one's error says why).
    refused = set(defined) - {d.name for d in good}
    while refused:
        kept = [d for d in good if not any(used.name in refused for used in region_algebra.names(d.expr))]
        refused = {d.name for d in good} - {d.name for d in kept}
        good = kept
    ordered, cycle = region_algebra.definition_order(good)
    if cycle is not None:
        context.error(
            "region-cycle",
            cycle[0].name_span,
            "regions defined from each other in a circle: " + " -> ".join(f"`{d.name}`" for d in cycle),
            "define one of them from cells (`rows A..B cols C..D`, `cells ...`) or from other labels",
        )
    return ordered


def _adjacent(a: tuple[int, int], b: tuple[int, int]) -> bool:
    """Next to each other (4-adjacent), or the same cell (the agent waits a step)."""
    return abs(a[0] - b[0]) + abs(a[1] - b[1]) <= 1


def _between(a: tuple[int, int], b: tuple[int, int]) -> list[tuple[int, int]]:
    """The cells a straight walk from `a` to `b` passes (rows first), both ends excluded."""
    cells: list[tuple[int, int]] = []
    r, c = a
    while (r, c) != b:
        if r != b[0]:
            r += 1 if b[0] > r else -1
        else:
            c += 1 if b[1] > c else -1
        cells.append((r, c))
    return cells[:-1]


def _check_agents(
    context: _Context, items: Sequence[ast.AgentDecl], labels: Mapping[str, np.ndarray], obstacles: np.ndarray
) -> tuple[AgentSpec, ...]:
    """`agent` lines: each name its own, start and route inside the grid and off obstacles,
    a walker's route a closed walk through its start, a wanderer's start in its region."""
    rows, cols = obstacles.shape
    agents: list[AgentSpec] = []
    seen: dict[str, Span] = {}
    for item in items:
        if item.name in BUILTIN_LABELS or item.name in labels:
            context.error(
                "agent-name-taken",
                item.name_span,
                f"`{item.name}` is already a label; an agent's name is a label of its own",
                "pick another name, e.g. `person` or `dog`",
            )
            continue
        if item.name in seen:
            context.error(
                "agent-twice", item.name_span, f"a second agent named `{item.name}`", f"the first is at line {seen[item.name].line}"
            )
            continue
        seen[item.name] = item.span
        if not _check_cells(context, [item.start], rows, cols):
            continue
        start = (item.start.row, item.start.col)
        if obstacles[start]:
            context.error(
                "agent-on-obstacle", item.start.span, f"agent `{item.name}` starts on an obstacle at {start}", "start it on a free cell"
            )
            continue
        if item.route is not None:
            route = _check_route(context, item, obstacles)
            if route is not None:
                agents.append(AgentSpec(item.name, start, route=route))
            continue
        assert item.wanders_in is not None
        region_label = _resolve_name(item.wanders_in, labels)
        if region_label is None:
            hint = did_you_mean(item.wanders_in, labels, known="known labels here")
            context.error("unknown-label", item.wanders_span, f"unknown label `{item.wanders_in}`", hint)
            continue
        region = np.asarray(labels[region_label], dtype=bool).copy()
        if not region[start]:
            context.error(
                "agent-start-outside-region",
                item.start.span,
                f"agent `{item.name}` starts at {start}, outside `{region_label}`, where it wanders",
                "start it on a cell of its region",
            )
            continue
        agents.append(AgentSpec(item.name, start, region=region, region_label=region_label))
    return tuple(agents)


def _check_route(context: _Context, item: ast.AgentDecl, obstacles: np.ndarray) -> tuple[tuple[int, int], ...] | None:
    """A walker's route, turned to begin at its start; None after reporting what is wrong."""
    assert item.route is not None
    rows, cols = obstacles.shape
    inside = _check_cells(context, item.route, rows, cols)
    if len(inside) != len(item.route):
        return None
    ok = True
    for cell, ref in zip(inside, item.route, strict=True):
        if obstacles[cell]:
            context.error("agent-on-obstacle", ref.span, f"agent `{item.name}`'s route crosses an obstacle at {cell}", "route it around")
            ok = False
    for index, (cell, ref) in enumerate(zip(inside, item.route, strict=True)):
        following = inside[(index + 1) % len(inside)]
        if _adjacent(cell, following):
            continue
        closing = index + 1 == len(inside)
        gap = ", ".join(f"({r}, {c})" for r, c in _between(cell, following))
        where = "the route's last cell" if closing else "this cell"
        context.error(
            "agent-route-gap",
            ref.span,
            f"agent `{item.name}` cannot step from {cell} to {following}: {where} and the next are not next to each other",
            f"an agent walks one cell a step{' and its route is a closed loop' if closing else ''}: list the cells between, {gap}",
        )
        ok = False
        break
    start = (item.start.row, item.start.col)
    if start not in inside:
        context.error(
            "agent-start-not-on-route",
            item.start.span,
            f"agent `{item.name}` starts at {start}, which is not on its route",
            "list the start among the route's cells",
        )
        ok = False
    if not ok:
        return None
    at = inside.index(start)
    return tuple(inside[at:] + inside[:at])


def _check_motion(context: _Context, world: ast.GridWorld) -> tuple[int, bool, float]:
    """`moves 4|8 [with stay]` and `slip P`, each at most once (defaults: 4, no stay, 0)."""
    moves, stay, slip = 4, False, 0.0
    seen_moves: Span | None = None
    seen_slip: Span | None = None
    for item in world.items:
        if isinstance(item, ast.MovesDecl):
            if seen_moves is not None:
                context.error("moves-twice", item.span, "`moves` is given twice", f"the first is at line {seen_moves.line}")
                continue
            seen_moves = item.span
            if item.count not in (4, 8):
                context.error(
                    "moves-count",
                    item.count_span,
                    f"a grid robot moves 4 or 8 ways, not {item.count}",
                    "`moves 4` (up, right, down, left) or `moves 8` (and the diagonals); add `with stay` to let it stand still",
                )
                continue
            moves, stay = item.count, item.stay
        elif isinstance(item, ast.SlipDecl):
            if seen_slip is not None:
                context.error("slip-twice", item.span, "`slip` is given twice", f"the first is at line {seen_slip.line}")
                continue
            seen_slip = item.span
            if not 0.0 <= item.probability < 1.0:
                context.error(
                    "slip-range",
                    item.probability_span,
                    f"a slip probability is at least 0 and below 1, not {item.probability:g}",
                    "e.g. `slip 0.1`: a move goes sideways with probability 0.1 (0.05 to each side)",
                )
                continue
            slip = item.probability
    return moves, stay, slip


def _decode_map(context: _Context, layout: ast.MapLayout, legend: dict[str, str]) -> tuple[np.ndarray, int, int] | None:
    """The map as a uint8 letter array, checked with numpy (no Python loop per cell)."""
    rows = layout.rows
    if not rows:
        context.error("empty-map", layout.span, "the map is empty", 'give one line per row between the `"""`, e.g. `S . G`')
        return None
    if not _check_row_widths(context, rows, legend):
        return None
    width = len(rows[0].cells)
    text = "".join(row.cells for row in rows)
    if not text.isascii():
        position = next(i for i, ch in enumerate(text) if not ch.isascii())
        row_index, col_index = divmod(position, width)
        context.error(
            "map-not-ascii",
            rows[row_index].cell_span(col_index),
            f"map letter `{text[position]}` is not ASCII",
            "map cells are `.`, `#`, `S`, `G` or a letter declared with `legend`",
        )
        return None
    data = text.encode("ascii")
    letters = np.frombuffer(data, dtype=np.uint8).reshape(len(rows), width)
    known = set(BUILTIN_LETTERS) | set(legend)
    # The letters used that nobody declared, ascending: what is left once the known ones are
    # deleted (bytes.translate, one C pass; a million-cell map has none).
    strangers = data.translate(None, "".join(sorted(ch for ch in known if ch.isascii())).encode("ascii"))
    for code in sorted(set(strangers)):
        letter = chr(int(code))
        row_index, col_index = (int(v) for v in np.argwhere(letters == code)[0])
        context.error(
            "undeclared-letter",
            rows[row_index].cell_span(col_index),
            f"map letter `{letter}` is not declared",
            f"declare it in the world block, e.g. `legend {letter} = NAME`",
        )
    return letters.copy(), len(rows), width


def _check_row_widths(context: _Context, rows: Sequence[ast.MapRow], legend: dict[str, str]) -> bool:
    """Every row as wide as most rows are; the odd rows are the ones blamed (a comment written
    inside a map widens its own row, and that row is the one to fix)."""
    widths = Counter(len(row.cells) for row in rows)
    if len(widths) == 1:
        return True
    usual = max(widths, key=lambda w: (widths[w], -w))
    known = set(BUILTIN_LETTERS) | set(legend) | {" "}
    for index, row in enumerate(rows):
        if len(row.cells) == usual:
            continue
        hint = "every row of the map needs the same number of cells"
        comment = row.raw.find("#")
        if comment >= 0 and any(ch not in known for ch in row.raw[comment:]):
            hint = "`#` inside a map is an obstacle, not a comment: put the comment on a line above the map"
        context.error("ragged-map", row.span, f"map row {index} has {len(row.cells)} cells, but most rows have {usual}", hint)
    return False


# ------------------------------------------------------------------ rules


def _check_direction(context: _Context, direction: ast.Direction, directions: Sequence[ast.Direction] | None, where: Span) -> None:
    """A direction the grid has (None: not a grid, the compiler matches action names)."""
    if directions is None or direction in directions:
        return
    if direction is ast.Direction.STAY:
        message = "`stay` is not a move of this grid"
        hint = "add `with stay` to its `moves` line: `moves 4 with stay`"
    else:
        message = f"`{direction.compass}` is a diagonal move; this grid moves 4 ways"
        hint = "add `moves 8` to the world for the diagonals"
    context.error("direction-not-in-world", where, message, hint)


def _check_bound(context: _Context, value: int, where: Span, what: str) -> None:
    """A count or step bound within `MAX_TEMPORAL_BOUND`: the monitor keeps a state per value."""
    if value > MAX_TEMPORAL_BOUND:
        context.error(
            "temporal-bound-too-large",
            where,
            f"{what} {value:,} is above the limit of {MAX_TEMPORAL_BOUND:,}: the rule's monitor would keep a state "
            f"per count, {value:,} of them",
            f"a rule over time keeps one state per count: use a bound up to {MAX_TEMPORAL_BOUND:,}",
        )


def monitor_states_bound(rule: ast.TemporalRule) -> int:
    """An upper bound on the states of `rule`'s monitor, known before anything is built (the
    compiler's own bound, synthesis/monitors.py `rule_bound`): 3 for `visiting`, 2N + 4 for
    `more than N times` (a counter, and whether the last position was in X), K + 2 for
    `for more than K steps` and `within K steps`, and for `always F` twice the product over F's
    distinct temporal subformulas (2 for `previously`, `once`, `historically`, `since`; K + 2
    for `once within K` and `historically within K`)."""
    if isinstance(rule, ast.NeverEnterVisiting):
        return 3
    if isinstance(rule, ast.NeverEnterMoreThan):
        return 2 * rule.times + 4
    if isinstance(rule, ast.NeverStayFor):
        return rule.steps + 2
    if isinstance(rule, ast.ReachWithin):
        return rule.steps + 2
    return 2 * formula_states_bound(rule.formula)


def formula_states_bound(formula: ast.Formula) -> int:
    """The product of the memory of each distinct temporal subformula of `formula` (a
    subformula written twice is one memory), capped at 2**62."""
    seen: set[ast.Formula] = set()
    stack: list[ast.Formula] = [formula]
    total = 1
    while stack:
        node = stack.pop()
        if isinstance(node, ast.FormulaNot):
            stack.append(node.operand)
        elif isinstance(node, ast.FormulaBinary):
            if node.op == "since" and node not in seen:
                seen.add(node)
                total *= 2
            stack.extend((node.left, node.right))
        elif isinstance(node, ast.FormulaUnary):
            if node not in seen:
                seen.add(node)
                total *= 2 if node.within is None else node.within + 2
            stack.append(node.operand)
        total = min(total, 1 << 62)
    return total


def _check_formula(context: _Context, formula: ast.Formula, labels: _Labels, directions: Sequence[ast.Direction] | None) -> ast.Formula:
    """The formula with its labels resolved; directions and bounds checked."""
    if isinstance(formula, ast.FormulaIn):
        return dataclasses.replace(formula, label=labels.resolve(formula.label, formula.span))
    if isinstance(formula, ast.FormulaDid):
        _check_direction(context, formula.direction, directions, formula.span)
        return formula
    if isinstance(formula, ast.FormulaConst):
        return formula
    if isinstance(formula, ast.FormulaNot):
        return dataclasses.replace(formula, operand=_check_formula(context, formula.operand, labels, directions))
    if isinstance(formula, ast.FormulaBinary):
        left = _check_formula(context, formula.left, labels, directions)
        return dataclasses.replace(formula, left=left, right=_check_formula(context, formula.right, labels, directions))
    if formula.within is not None:
        _check_bound(context, formula.within, formula.span, f"`{formula.op} within`")
    return dataclasses.replace(formula, operand=_check_formula(context, formula.operand, labels, directions))


def _check_temporal(
    context: _Context, rule: ast.TemporalRule, labels: _Labels, directions: Sequence[ast.Direction] | None
) -> ast.TemporalRule:
    if isinstance(rule, ast.NeverEnterVisiting):
        label = labels.resolve(rule.label, rule.label_span)
        return dataclasses.replace(rule, label=label, visited=labels.resolve(rule.visited, rule.visited_span))
    if isinstance(rule, ast.NeverEnterMoreThan):
        _check_bound(context, rule.times, rule.times_span, "`more than`")
        return dataclasses.replace(rule, label=labels.resolve(rule.label, rule.label_span))
    if isinstance(rule, ast.NeverStayFor):
        _check_bound(context, rule.steps, rule.steps_span, "`for more than`")
        return dataclasses.replace(rule, label=labels.resolve(rule.label, rule.label_span))
    if isinstance(rule, ast.ReachWithin):
        _check_bound(context, rule.steps, rule.steps_span, "`within`")
        trigger = labels.resolve(rule.trigger, rule.trigger_span)
        return dataclasses.replace(rule, trigger=trigger, target=labels.resolve(rule.target, rule.target_span))
    depth = formula_depth(rule.formula)
    if depth > MAX_FORMULA_DEPTH:
        context.error(
            "nested-too-deep",
            rule.span,
            f"this formula nests {depth} levels deep, more than the limit of {MAX_FORMULA_DEPTH}",
            "split it into several `always` rules (each rule must hold on its own)",
        )
    return dataclasses.replace(rule, formula=_check_formula(context, rule.formula, labels, directions))


def formula_depth(formula: ast.Formula) -> int:
    """Levels of operators from the top of `formula` to its deepest atom (an atom is 1)."""
    if isinstance(formula, (ast.FormulaNot, ast.FormulaUnary)):
        return 1 + formula_depth(formula.operand)
    if isinstance(formula, ast.FormulaBinary):
        return 1 + max(formula_depth(formula.left), formula_depth(formula.right))
    return 1


def _check_monitors(context: _Context, rules: Sequence[ast.SafetyRule]) -> None:
    """Each rule over time's monitor fits under `MAX_MONITOR_STATES` (its bound, before
    anything is built); how many states the rules need together the compiler counts over the
    combinations a run can reach, which the bounds' product would overstate."""
    from shieldlang.lang.printer import format_safety_rule

    if any(error.code == "temporal-bound-too-large" for error in context.errors):
        return  # that bound is the problem to fix first
    for rule in rules:
        if not isinstance(rule, ast.TemporalRule.__args__):  # type: ignore[attr-defined]
            continue
        if isinstance(rule, ast.Always) and formula_depth(rule.formula) > MAX_FORMULA_DEPTH:
            continue  # reported as too deep
        size = monitor_states_bound(rule)
        if size > MAX_MONITOR_STATES:
            shown = f"{size:,}" if size < 10**12 else f"about 10^{len(str(size)) - 1}"
            context.error(
                "monitor-too-large",
                rule.span,
                f"`{_short(format_safety_rule(rule))}` needs a monitor of up to {shown} states, more than the limit of {MAX_MONITOR_STATES:,}",
                "use smaller bounds (`within K`, `more than N`), or split the formula into several rules",
            )


def _short(text: str, width: int = 60) -> str:
    return text if len(text) <= width else text[: width - 3] + "..."


def _check_safety(
    context: _Context,
    safety: ast.Safety,
    labels: _Labels,
    is_grid: bool,
    directions: Sequence[ast.Direction] | None = None,
    world_kind: str = "gym",
) -> ast.Safety:
    for extra in safety.lookahead_spans[1:]:
        context.error("lookahead-twice", extra, "`lookahead` is given twice", "keep one `lookahead 1` line")
    if safety.lookahead_spans:
        first = safety.lookahead_spans[0]
        if safety.lookahead != 1:
            context.error(
                "lookahead-unsupported",
                safety.lookahead_value_span,
                f"`lookahead {safety.lookahead}` is not supported; only `lookahead 1` (the paper's one-step shield)",
                "remove the line for the full shield (the default)",
            )
        if safety.rules and safety.rules[0].span.line < first.line:
            context.error("lookahead-not-first", first, "`lookahead` must be the first line of the safety block", "move it up")
    rules: list[ast.SafetyRule] = []
    for rule in safety.rules:
        if isinstance(rule, ast.NeverEnter):
            label = labels.resolve(rule.label, rule.label_span)
            if rule.probability is not None and not 0.0 <= rule.probability <= 1.0:
                context.error(
                    "probability-range",
                    rule.probability_span,
                    f"a probability is between 0 and 1, not {rule.probability:g}",
                    "e.g. `never enter hole with probability above 0.1`",
                )
            rules.append(dataclasses.replace(rule, label=label))
        elif isinstance(rule, ast.NeverLeaveGrid):
            if not is_grid:
                context.error(
                    "leave-grid-on-gym", rule.span, "`never leave grid` needs a grid world", f"a {world_kind} world keeps to its own edges"
                )
            rules.append(rule)
        elif isinstance(rule, ast.NeverGo):
            _check_direction(context, rule.direction, directions, rule.span)
            rules.append(dataclasses.replace(rule, label=labels.resolve(rule.label, rule.label_span)))
        elif isinstance(rule, ast.NeverComeWithin):
            rules.append(dataclasses.replace(rule, label=labels.resolve(rule.label, rule.label_span)))
        elif isinstance(rule, ast.NeverTake):
            rules.append(dataclasses.replace(rule, label=labels.resolve_transition(rule.label, rule.label_span)))
        elif isinstance(rule, ast.NeverEnterGoing):
            if rule.direction is ast.Direction.STAY:
                context.error(
                    "enter-going-stay",
                    rule.direction_span,
                    "staying in place enters nothing: `going stay` never applies",
                    "name a move (`going north`, ...); to keep the robot from waiting, see `never stay in X for more than K steps`",
                )
            else:
                _check_direction(context, rule.direction, directions, rule.direction_span)
            rules.append(dataclasses.replace(rule, label=labels.resolve(rule.label, rule.label_span)))
        else:
            rules.append(_check_temporal(context, rule, labels, directions))
    return dataclasses.replace(safety, rules=tuple(rules))


def _check_preferences(
    context: _Context, preferences: ast.Preferences, labels: _Labels, directions: Sequence[ast.Direction] | None = None
) -> ast.Preferences:
    rules: list[ast.PreferenceRule] = []
    for rule in preferences.rules:
        scope = labels.resolve(rule.scope, rule.scope_span) if rule.scope is not None else None
        visit = rule.visit
        if visit is not None:
            visit = dataclasses.replace(visit, label=labels.resolve(visit.label, visit.label_span))
        if isinstance(rule, ast.PreferAwayFrom):
            label = labels.resolve(rule.label, rule.label_span)
            rules.append(dataclasses.replace(rule, label=label, scope=scope, visit=visit))
            continue
        if isinstance(rule, ast.PreferTowards):
            label = labels.resolve(rule.label, rule.label_span)
            if label == "goal":  # `towards goals`: the v1 rule
                rules.append(ast.PreferTowardsGoal(scope, rule.span, rule.scope_span, visit))
            else:
                rules.append(dataclasses.replace(rule, label=label, scope=scope, visit=visit))
            continue
        if isinstance(rule, ast.PreferDirection):
            _check_direction(context, rule.direction, directions, rule.span)
        if isinstance(rule, ast.PreferTowardsGoal) and "goal" not in labels.state:
            context.error(
                "goal-preference-without-goal",
                rule.span,
                "`prefer going towards goal` needs a `goal` label",
                'in a gym world: `label goal = tile "G"`',
            )
        if isinstance(rule, ast.PreferAvoiding) and "obstacle" not in labels.state:
            context.error(
                "avoiding-without-obstacle",
                rule.span,
                "`prefer avoiding obstacles` needs an `obstacle` label",
                'in a gym world: `label obstacle = tile "H"`',
            )
        rules.append(dataclasses.replace(rule, scope=scope, visit=visit))
    return dataclasses.replace(preferences, rules=tuple(rules))


def _raw_offsets(raw: str) -> list[int]:
    """For each character of the decoded string, its offset in the token as written (after the
    opening quote); one more entry for the end. Known escapes decode two characters to one."""
    offsets: list[int] = []
    position = 1
    while position < len(raw) - 1:
        offsets.append(position)
        if raw[position] == "\\" and raw[position + 1 : position + 2] in STRING_ESCAPES:
            position += 2
        else:
            position += 1
    offsets.append(position)
    return offsets


def _check_template(context: _Context, template: ast.Template) -> None:
    """The template through the one template parser (the runtime's too); the problem's position
    is mapped back from the decoded text into the token as written."""
    parsed = parse_template(template.text)
    if not isinstance(parsed, TemplateProblem):
        return
    span = template.span
    if template.raw and span.line == span.end_line:
        offsets = _raw_offsets(template.raw)
        start = offsets[min(parsed.start, len(offsets) - 1)]
        end = offsets[min(parsed.end, len(offsets) - 1)]
        span = Span(span.line, span.column + start, span.line, span.column + max(end, start + 1))
    context.error(parsed.code, span, parsed.message, parsed.hint)


def _check_explanations(context: _Context, explanations: ast.Explanations) -> dict[ast.TemplateKind, str]:
    templates = dict(DEFAULT_TEMPLATES)
    seen: dict[ast.TemplateKind, Span] = {}
    for template in explanations.templates:
        if template.kind in seen:
            context.error(
                "second-template",
                template.span,
                f"a second `{template.kind.value}` template",
                f"the first is at line {seen[template.kind].line}",
            )
            continue
        seen[template.kind] = template.span
        _check_template(context, template)
        templates[template.kind] = template.text
    return templates


# ------------------------------------------------------------------ the file


def check(
    tree: ast.SpecFile,
    source: str,
    filename: str = "<string>",
    *,
    allow_import: bool = False,
    max_states: int = DEFAULT_MAX_STATES,
) -> Spec:
    """Check a parsed file; raise one SpecError holding every problem, sorted by position.

    `max_states` bounds a grid's rows x cols (checked before any array is allocated)."""
    context = _Context(source, filename)
    world: GridLayout | ast.GymWorld | ast.MinigridWorld | ast.PrismWorld | None
    directions: tuple[ast.Direction, ...] | None = None
    resolved_world: ast.World = tree.world
    if isinstance(tree.world, ast.GridWorld):
        world = _check_grid(context, tree.world, max_states)
        agents = [i.name for i in tree.world.items if isinstance(i, ast.AgentDecl)]
        # An agent's name labels where it is, and the moves into its cell (worlds/agents.py).
        labels = _Labels(context, _grid_label_names(tree.world), agents)
        is_grid = True
        if world is not None:
            directions = world.directions
        kind = "grid"
    else:
        state, transition = _check_other_world(context, tree.world, source, filename, allow_import, max_states)
        labels = _Labels(context, state, transition)
        is_grid = False
        kind = "gym" if isinstance(tree.world, ast.GymWorld) else "minigrid" if isinstance(tree.world, ast.MinigridWorld) else "prism"
        resolved_world = _resolve_world_regions(context, tree.world, labels)
        world = resolved_world  # type: ignore[assignment]

    safety = _check_safety(context, tree.safety, labels, is_grid, directions, kind) if tree.safety else None
    if safety is not None:
        _check_monitors(context, safety.rules)
    preferences = _check_preferences(context, tree.preferences, labels, directions) if tree.preferences else None
    templates = _check_explanations(context, tree.explanations) if tree.explanations else dict(DEFAULT_TEMPLATES)
    if context.errors:
        raise SpecError(context.errors)
    assert world is not None
    resolved = dataclasses.replace(tree, world=resolved_world, safety=safety, preferences=preferences)
    name = tree.name or _stem(filename)
    return Spec(resolved, name, filename, source, world, templates, _bidi_warnings(source, filename), max_states=max_states)


def _bidi_warnings(source: str, filename: str) -> tuple[Diagnostic, ...]:
    """A warning at the first bidirectional-text mark: it can make a line read unlike it parses."""
    if source.isascii():
        return ()
    found = _BIDI.search(source)
    if found is None:
        return ()
    line = source.count("\n", 0, found.start()) + 1
    column = found.start() - (source.rfind("\n", 0, found.start()) + 1) + 1
    message = f"this spec holds a bidirectional-text mark (U+{ord(found.group()):04X}): a line may read unlike it parses"
    span = Span(line, column, line, column + 1)
    return (diagnostic_at(source, filename, span, message, "remove the mark", "warning", register("bidi-mark")),)


_BIDI = re.compile("[" + "".join(sorted(BIDI_MARKS)) + "]")


def _check_other_world(
    context: _Context,
    world: ast.GymWorld | ast.MinigridWorld | ast.PrismWorld,
    source: str,
    filename: str,
    allow_import: bool,
    max_states: int = DEFAULT_MAX_STATES,
) -> tuple[list[str], list[str]]:
    """A gym, minigrid or prism world: its state and transition label names, problems reported.
    Minigrid and prism worlds are checked by their own modules, imported only when used."""
    regions = [i.name for i in world.items if isinstance(i, ast.RegionAlgebra)]
    if isinstance(world, ast.GymWorld):
        _check_gym(context, world, allow_import)
        state = [i.name for i in world.items if isinstance(i, ast.TileLabel)]
        transition = [i.name for i in world.items if isinstance(i, ast.RewardBelowLabel)]
        return state + regions, transition
    declared = [i.name for i in world.items if isinstance(i, (ast.ObjectLabel, ast.PrismLabel))]
    try:
        if isinstance(world, ast.MinigridWorld):
            from shieldlang.lang.minigrid_check import check_minigrid_world

            names, diagnostics = check_minigrid_world(world, source, filename, allow_import=allow_import, max_states=max_states)
        else:
            from shieldlang.lang.prism_check import check_prism_world

            names, diagnostics = check_prism_world(world, source, filename, max_states=max_states)
    except ImportError as error:
        kind = "minigrid" if isinstance(world, ast.MinigridWorld) else "prism"
        missing = getattr(error, "name", None) or "?"
        if missing.startswith("shieldlang"):
            message, hint = f"`world {kind}` is not available in this installation", "use a `world grid` or `world gym`"
        else:
            message = f"`world {kind}` needs the package `{missing}`, which is not installed"
            hint = f"install it: `pip install 'shieldlang[{kind}]'`"
        context.error("minigrid-world" if kind == "minigrid" else "prism-no-stormpy", world.span, message, hint)
        return declared + regions, []
    context.errors.extend(diagnostics)
    return sorted(set(names) | set(declared) | set(regions)), []


def _resolve_world_regions(
    context: _Context, world: ast.GymWorld | ast.MinigridWorld | ast.PrismWorld, labels: _Labels
) -> ast.GymWorld | ast.MinigridWorld | ast.PrismWorld:
    """A non-grid world's `region NAME = EXPR` items checked (names, cycles) and resolved; the
    masks are the world model's to compute (`region_algebra.resolve` over its state labels)."""
    definitions = [i for i in world.items if isinstance(i, ast.RegionAlgebra)]
    if not definitions:
        return world
    defined = {d.name for d in definitions}
    others = labels.state - defined
    good = {d.name: d for d in _check_region_algebra(context, definitions, others, set())}
    items = tuple(good.get(i.name, i) if isinstance(i, ast.RegionAlgebra) else i for i in world.items)
    return dataclasses.replace(world, items=items)  # type: ignore[arg-type]


def _check_gym(context: _Context, world: ast.GymWorld, allow_import: bool) -> None:
    seen: dict[str, Span] = {}
    for item in world.items:
        key = ("option " if isinstance(item, ast.GymOption) else "label ") + item.name
        if key in seen:
            context.error("gym-item-twice", item.name_span, f"`{key}` is given twice", f"the first is at line {seen[key].line}")
        seen[key] = item.span
    from shieldlang.worlds.gym import validate_gym_world

    for problem in validate_gym_world(world, allow_import=allow_import):
        span, message, hint = problem[:3]
        code = problem[3] if len(problem) > 3 else "gym-world"  # type: ignore[misc]
        context.error(code, span, message, hint)


def _stem(filename: str) -> str:
    base = re.split(r"[\\/]", filename)[-1]
    return base.rsplit(".", 1)[0] if "." in base else base
