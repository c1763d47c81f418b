"""A brute-force reference of the compiler, written from docs/design.md with plain Python loops.

It shares no code with `shieldlang.worlds.grid`, `safety`, `preferences` or `compiler`: its own
move function, its own fixed point (repeated sweeps until nothing changes), its own distances
(a minimum over every cell), its own preference rules (the words of docs/design.md turned into
if-statements). Slow and obvious on purpose; the tests compare it with the compiler on small
random worlds.

A world here is plain lists: `succ[s][a]` is a list of `(next_state, probability, labels)`
with only positive probabilities, `labels` the transition labels the slot carries.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Any

from shieldlang.lang import syntax as ast

UP, RIGHT, DOWN, LEFT = 0, 1, 2, 3
ACTIONS = ("up", "right", "down", "left")


@dataclass
class RefGrid:
    """A grid as sets of cells. `labels` maps every label name to its cells (including the
    built-in obstacle, goal, start, free)."""

    rows: int
    cols: int
    start: tuple[int, int]
    obstacles: set[tuple[int, int]]
    goals: set[tuple[int, int]]
    labels: dict[str, set[tuple[int, int]]] = field(default_factory=dict)

    def state(self, cell: tuple[int, int]) -> int:
        return cell[0] * self.cols + cell[1]

    def cell(self, state: int) -> tuple[int, int]:
        return (state // self.cols, state % self.cols)


@dataclass
class RefWorld:
    n_states: int
    n_actions: int
    succ: list[list[list[tuple[int, float, frozenset[str]]]]]
    terminal: list[bool]
    bump: list[list[bool]]
    state_labels: dict[str, set[int]]
    start: list[int]
    grid: RefGrid | None = None
    #: The action names in index order (v2 grids: diagonals, `stay`; tests/grid_reference.py).
    actions: tuple[str, ...] = ACTIONS


def move(grid: RefGrid, row: int, col: int, action: int) -> tuple[int, int, bool]:
    """Where one move goes, in the words of docs/language.md: one cell in its direction; off the
    grid the robot stays where it is (a bump); into an obstacle it ends in that cell."""
    if action == UP:
        new_row, new_col = row - 1, col
    elif action == RIGHT:
        new_row, new_col = row, col + 1
    elif action == DOWN:
        new_row, new_col = row + 1, col
    else:
        new_row, new_col = row, col - 1
    if new_row < 0 or new_row >= grid.rows or new_col < 0 or new_col >= grid.cols:
        return row, col, True
    return new_row, new_col, False


def grid_world(grid: RefGrid) -> RefWorld:
    n = grid.rows * grid.cols
    succ: list[list[list[tuple[int, float, frozenset[str]]]]] = []
    terminal: list[bool] = []
    bump: list[list[bool]] = []
    for s in range(n):
        r, c = grid.cell(s)
        is_terminal = (r, c) in grid.obstacles or (r, c) in grid.goals
        terminal.append(is_terminal)
        row_succ: list[list[tuple[int, float, frozenset[str]]]] = []
        row_bump: list[bool] = []
        for a in range(4):
            if is_terminal:
                row_succ.append([(s, 1.0, frozenset())])
                row_bump.append(False)
            else:
                nr, nc, bumped = move(grid, r, c, a)
                row_succ.append([(grid.state((nr, nc)), 1.0, frozenset())])
                row_bump.append(bumped)
        succ.append(row_succ)
        bump.append(row_bump)
    labels = {name: {grid.state(cell) for cell in cells} for name, cells in grid.labels.items()}
    return RefWorld(n, 4, succ, terminal, bump, labels, [grid.state(grid.start)], grid)


# ---------------------------------------------------------------- safety


def manhattan_to(grid: RefGrid, cell: tuple[int, int], targets: set[tuple[int, int]]) -> int | None:
    best = None
    for target in targets:
        d = abs(cell[0] - target[0]) + abs(cell[1] - target[1])
        if best is None or d < best:
            best = d
    return best


def moves_to(world: RefWorld, s: int, targets: set[int]) -> int | None:
    """Fewest moves from s to a target along positive-probability slots (plain BFS)."""
    if s in targets:
        return 0
    seen = {s}
    queue = deque([(s, 0)])
    while queue:
        here, d = queue.popleft()
        for a in range(world.n_actions):
            for nxt, _, _ in world.succ[here][a]:
                if nxt in targets:
                    return d + 1
                if nxt not in seen:
                    seen.add(nxt)
                    queue.append((nxt, d + 1))
    return None


def rule_bad_states(world: RefWorld, rule: ast.SafetyRule) -> set[int]:
    if isinstance(rule, ast.NeverEnter):
        return set(world.state_labels[rule.label])
    if isinstance(rule, ast.NeverComeWithin) and rule.walking:
        from tests.grid_reference import walking_to

        return {s for s in range(world.n_states) if (d := walking_to(world, s, rule.label)) is not None and d <= rule.distance}
    if isinstance(rule, ast.NeverComeWithin):
        bad = set()
        for s in range(world.n_states):
            if world.grid is not None:
                cells = {world.grid.cell(t) for t in world.state_labels[rule.label]}
                d = manhattan_to(world.grid, world.grid.cell(s), cells)
            else:
                d = moves_to(world, s, world.state_labels[rule.label])
            if d is not None and d <= rule.distance:
                bad.add(s)
        return bad
    return set()


def rule_forbidden(world: RefWorld, rule: ast.SafetyRule, s: int, a: int) -> bool:
    if isinstance(rule, ast.NeverLeaveGrid):
        return world.bump[s][a]
    if isinstance(rule, ast.NeverGo):
        return world.actions[a] in rule.direction.words and s in world.state_labels[rule.label]
    if isinstance(rule, ast.NeverEnterGoing):
        return bool(entering(world, rule, s, a))
    if isinstance(rule, ast.NeverTake):
        return any(rule.label in labels for _, _, labels in world.succ[s][a])
    return False


def entering(world: RefWorld, rule: ast.NeverEnterGoing, s: int, a: int) -> list[int]:
    """The successors of (s, a) by which `never enter X [except] going D` is broken: the
    action is D (or, with `except`, not D), s is outside X and the successor inside it."""
    zone = world.state_labels[rule.label]
    going = world.actions[a] in rule.direction.words
    if going == rule.exception or s in zone:
        return []
    return [nxt for nxt, _, _ in world.succ[s][a] if nxt in zone]


def is_state_rule(rule: ast.SafetyRule) -> bool:
    return isinstance(rule, (ast.NeverEnter, ast.NeverComeWithin))


@dataclass
class RefSafety:
    safe: list[list[bool]]
    winning: list[bool]
    violation: list[list[int]]
    violation_state: list[list[int]]
    bad: set[int]
    forced_in: list[int]


def forced_levels(world: RefWorld, winning: list[bool], bad: set[int], forbidden: Any) -> list[int]:
    """docs/design.md's `forced_in`, by its definition: 0 on bad states, -1 winning, and k + 1
    where every action is forbidden or has a successor already known to force within k."""
    level = [0 if s in bad else -1 for s in range(world.n_states)]
    unknown = [s for s in range(world.n_states) if not winning[s] and s not in bad]
    k = 0
    while unknown:
        known = list(level)
        decided = [
            s
            for s in unknown
            if all(
                forbidden(s, a) or any(0 <= known[nxt] <= k and not winning[nxt] for nxt, _, _ in world.succ[s][a])
                for a in range(world.n_actions)
            )
        ]
        for s in decided:
            level[s] = k + 1
        unknown = [s for s in unknown if s not in decided]
        k += 1
        if k > world.n_states + 1:
            raise AssertionError(f"states {unknown} are outside W but no violation can be forced from them")
    return level


def safety(world: RefWorld, rules: tuple[ast.SafetyRule, ...], lookahead: int | None) -> RefSafety:
    """docs/design.md's safety, by definition: B, F, one-step unsafe, W by sweeps to a fixed point."""
    bad_per_rule = [rule_bad_states(world, r) if is_state_rule(r) else set() for r in rules]
    bad: set[int] = set()
    for states in bad_per_rule:
        bad |= states

    def forbidden(s: int, a: int) -> bool:
        return any(rule_forbidden(world, r, s, a) for r in rules if not is_state_rule(r))

    def one_step_unsafe(s: int, a: int) -> bool:
        return forbidden(s, a) or any(nxt in bad for nxt, _, _ in world.succ[s][a])

    if lookahead == 1:
        winning = [s not in bad for s in range(world.n_states)]
    else:
        winning = [s not in bad for s in range(world.n_states)]
        changed = True
        while changed:  # repeated sweeps: remove states without a staying action, until stable
            changed = False
            for s in range(world.n_states):
                if not winning[s] or world.terminal[s]:
                    continue
                keeps = False
                for a in range(world.n_actions):
                    if not forbidden(s, a) and all(winning[nxt] for nxt, _, _ in world.succ[s][a]):
                        keeps = True
                if not keeps:
                    winning[s] = False
                    changed = True

    safe = []
    for s in range(world.n_states):
        row = []
        for a in range(world.n_actions):
            if lookahead == 1 or not winning[s]:
                row.append(not one_step_unsafe(s, a))
            else:
                row.append(not forbidden(s, a) and all(winning[nxt] for nxt, _, _ in world.succ[s][a]))
        safe.append(row)

    if lookahead == 1:
        forced_in = [0 if s in bad else -1 for s in range(world.n_states)]
    else:
        forced_in = forced_levels(world, winning, bad, forbidden)

    violation = []
    violation_state = []
    for s in range(world.n_states):
        vrow, wrow = [], []
        for a in range(world.n_actions):
            found, where = -1, -1
            if not safe[s][a]:
                for i, rule in enumerate(rules):
                    if is_state_rule(rule):
                        hits = [nxt for nxt, _, _ in world.succ[s][a] if nxt in bad_per_rule[i]]
                        if hits:
                            found, where = i, hits[0]
                            break
                    elif isinstance(rule, ast.NeverEnterGoing) and entering(world, rule, s, a):
                        found, where = i, entering(world, rule, s, a)[0]
                        break
                    elif rule_forbidden(world, rule, s, a):
                        found, where = i, s
                        break
                if found == -1:
                    # the world's worst choice for the robot: the least forced_in
                    outside = [nxt for nxt, _, _ in world.succ[s][a] if not winning[nxt]]
                    found, where = -2, min(outside, key=lambda t: forced_in[t])
            vrow.append(found)
            wrow.append(where)
        violation.append(vrow)
        violation_state.append(wrow)
    return RefSafety(safe, winning, violation, violation_state, bad, forced_in)


# ---------------------------------------------------------------- preferences

#: Where the robot is relative to the obstacle, -> the move (docs/design.md's two lists).
CLOCKWISE = {
    "west": UP,
    "north": RIGHT,
    "east": DOWN,
    "south": LEFT,
    "north-west": RIGHT,
    "north-east": DOWN,
    "south-east": LEFT,
    "south-west": UP,
}
ANTICLOCKWISE = {
    "west": DOWN,
    "north": LEFT,
    "east": UP,
    "south": RIGHT,
    "north-west": DOWN,
    "north-east": LEFT,
    "south-east": UP,
    "south-west": RIGHT,
}


def relative_position(s_cell: tuple[int, int], o_cell: tuple[int, int]) -> str:
    """Where s lies relative to o: "north", "south-west", ..."""
    vertical = "north" if s_cell[0] < o_cell[0] else ("south" if s_cell[0] > o_cell[0] else "")
    horizontal = "west" if s_cell[1] < o_cell[1] else ("east" if s_cell[1] > o_cell[1] else "")
    if vertical and horizontal:
        return f"{vertical}-{horizontal}"
    return vertical or horizontal


def neighbours_in_order(cell: tuple[int, int]) -> list[tuple[int, int]]:
    r, c = cell
    return [
        (r - 1, c),  # N
        (r, c + 1),  # E
        (r + 1, c),  # S
        (r, c - 1),  # W
        (r - 1, c + 1),  # NE
        (r + 1, c + 1),  # SE
        (r + 1, c - 1),  # SW
        (r - 1, c - 1),  # NW
    ]


def goal_distances(world: RefWorld, safe: list[list[bool]]) -> list[int | None]:
    """d(s): moves on a shortest path to a goal using only safe actions (Bellman-Ford style
    relaxation until stable, not a BFS)."""
    goals = world.state_labels.get("goal", set())
    d: list[int | None] = [0 if s in goals else None for s in range(world.n_states)]
    changed = True
    while changed:
        changed = False
        for s in range(world.n_states):
            if world.terminal[s]:
                continue
            for a in range(world.n_actions):
                if not safe[s][a]:
                    continue
                for nxt, _, _ in world.succ[s][a]:
                    dn = d[nxt]
                    if dn is not None and (d[s] is None or dn + 1 < d[s]):  # type: ignore[operator]
                        d[s] = dn + 1
                        changed = True
    return d


def rule_action(world: RefWorld, rule: ast.PreferenceRule, s: int, safe: list[list[bool]], dist: list[int | None]) -> int:
    grid = world.grid
    assert grid is not None
    cell = grid.cell(s)
    if isinstance(rule, ast.PreferDirection):
        return rule.direction.value
    if isinstance(rule, ast.PreferAvoiding):
        for o in neighbours_in_order(cell):
            if o in grid.obstacles:
                table = CLOCKWISE if rule.rotation == ast.Rotation.CLOCKWISE else ANTICLOCKWISE
                return table[relative_position(cell, o)]
        return -1
    if isinstance(rule, ast.PreferTowardsGoal):
        best, best_d = -1, None
        for a in range(world.n_actions):
            if not safe[s][a]:
                continue
            nxt = world.succ[s][a][0][0]
            dn = dist[nxt]
            if dn is not None and (best_d is None or dn < best_d):
                best, best_d = a, dn
        return best
    if isinstance(rule, ast.PreferAwayFrom):
        targets = grid.labels[rule.label]
        here = manhattan_to(grid, cell, targets)
        if here is None:
            return -1
        best, best_d = -1, -1
        for a in range(4):
            r, c, _ = move(grid, cell[0], cell[1], a)
            d = manhattan_to(grid, (r, c), targets)
            assert d is not None
            if d > best_d:
                best, best_d = a, d
        return best if best_d > here else -1
    raise TypeError(rule)


def preferences(world: RefWorld, rules: tuple[ast.PreferenceRule, ...], safe: list[list[bool]]) -> tuple[list[int], list[int]]:
    grid = world.grid
    assert grid is not None
    dist = goal_distances(world, safe)
    preferred, chosen_by = [], []
    for s in range(world.n_states):
        cell = grid.cell(s)
        action, rule_index = -1, -1
        if not (world.terminal[s] or cell in grid.obstacles or cell in grid.goals):
            for i, rule in enumerate(rules):
                if rule.scope is not None and cell not in grid.labels[rule.scope]:
                    continue
                a = rule_action(world, rule, s, safe, dist)
                if a >= 0:
                    action, rule_index = a, i
                    break
        preferred.append(action)
        chosen_by.append(rule_index)
    return preferred, chosen_by


# ---------------------------------------------------------------- test worlds and specs
# Hypothesis strategies and a spec builder shared by the compiler's tests. The spec is built
# from syntax nodes and a GridLayout directly (no parser), so these tests exercise only the
# compiler.

LABEL_NAMES = ("human", "kitchen")
REGION_NAMES = ("zone",)


def make_spec(
    grid: RefGrid,
    safety_rules: tuple[ast.SafetyRule, ...] = (),
    lookahead: int | None = None,
    preference_rules: tuple[ast.PreferenceRule, ...] = (),
    regions: tuple[str, ...] = REGION_NAMES,
    name: str = "test",
):  # type: ignore[no-untyped-def]
    """A checked `Spec` of `grid` with these rules, as the checker would build it."""
    import numpy as np

    from shieldlang.lang.spec import DEFAULT_REWARDS, DEFAULT_TEMPLATES, GridLayout, Spec

    def mask(cells: set[tuple[int, int]]) -> np.ndarray:
        m = np.zeros((grid.rows, grid.cols), dtype=bool)
        for r, c in cells:
            m[r, c] = True
        return m

    labels = {name: mask(cells) for name, cells in grid.labels.items()}
    layout = GridLayout(
        rows=grid.rows,
        cols=grid.cols,
        start=grid.start,
        obstacles=mask(grid.obstacles),
        goals=mask(grid.goals),
        labels=labels,
        rewards=dict(DEFAULT_REWARDS),
    )
    items = tuple(ast.RegionRect(r, (0, 0), (0, 0)) for r in regions if r in grid.labels)
    tree = ast.SpecFile(
        name=name,
        world=ast.GridWorld(size=(grid.rows, grid.cols), items=items),
        safety=ast.Safety(tuple(safety_rules), lookahead) if safety_rules or lookahead else None,
        preferences=ast.Preferences(tuple(preference_rules)) if preference_rules else None,
    )
    return Spec(tree=tree, name=name, filename="<test>", source="", world=layout, templates=dict(DEFAULT_TEMPLATES))


def grid_from_rows(rows: list[str], labels: dict[str, str] | None = None) -> RefGrid:
    """A RefGrid from map rows ('.', '#', 'S', 'G', or a letter of `labels`: letter -> name)."""
    labels = labels or {}
    obstacles, goals, start = set(), set(), (0, 0)
    named: dict[str, set[tuple[int, int]]] = {name: set() for name in labels.values()}
    for r, line in enumerate(rows):
        for c, ch in enumerate(line):
            if ch == "#":
                obstacles.add((r, c))
            elif ch == "G":
                goals.add((r, c))
            elif ch == "S":
                start = (r, c)
            elif ch in labels:
                named[labels[ch]].add((r, c))
    grid = RefGrid(len(rows), len(rows[0]), start, obstacles, goals)
    grid.labels = builtin_labels(grid) | named
    return grid


def builtin_labels(grid: RefGrid) -> dict[str, set[tuple[int, int]]]:
    cells = {(r, c) for r in range(grid.rows) for c in range(grid.cols)}
    return {
        "obstacle": set(grid.obstacles),
        "goal": set(grid.goals),
        "start": {grid.start},
        "free": cells - grid.obstacles,
    }


def strategies():  # type: ignore[no-untyped-def]
    """(grids, safety rule lists, preference rule lists): hypothesis strategies (imported
    lazily so the reference itself needs no hypothesis)."""
    from hypothesis import strategies as st

    @st.composite
    def grids(draw, max_side: int = 7):  # type: ignore[no-untyped-def]
        rows = draw(st.integers(1, max_side))
        cols = draw(st.integers(1, max_side))
        cells = [(r, c) for r in range(rows) for c in range(cols)]
        kinds = draw(st.lists(st.sampled_from(".......##G"), min_size=len(cells), max_size=len(cells)))
        start = cells[draw(st.integers(0, len(cells) - 1))]
        obstacles = {cell for cell, k in zip(cells, kinds) if k == "#" and cell != start}
        goals = {cell for cell, k in zip(cells, kinds) if k == "G" and cell != start}
        grid = RefGrid(rows, cols, start, obstacles, goals)
        free = [cell for cell in cells if cell not in obstacles]
        labels = builtin_labels(grid)
        for name in LABEL_NAMES:
            chosen = draw(st.lists(st.sampled_from(free), max_size=4)) if free else []
            labels[name] = set(chosen) - goals
        r0, r1 = sorted(draw(st.tuples(st.integers(0, rows - 1), st.integers(0, rows - 1))))
        c0, c1 = sorted(draw(st.tuples(st.integers(0, cols - 1), st.integers(0, cols - 1))))
        labels["zone"] = {(r, c) for r in range(r0, r1 + 1) for c in range(c0, c1 + 1)}
        grid.labels = labels
        return grid

    state_labels = st.sampled_from(("obstacle", "human", "kitchen", "zone", "goal"))
    free_labels = st.sampled_from(("human", "kitchen", "zone", "free", "start"))
    directions = st.sampled_from(ast.Direction.cardinal())
    safety_rule = st.one_of(
        st.builds(ast.NeverEnter, state_labels),
        st.just(ast.NeverLeaveGrid()),
        st.builds(ast.NeverGo, directions, free_labels),
        st.builds(ast.NeverComeWithin, st.integers(0, 2), st.sampled_from(("human", "kitchen", "obstacle"))),
    )
    scopes = st.one_of(st.none(), free_labels)
    preference_rule = st.one_of(
        st.builds(ast.PreferDirection, directions, scopes),
        st.builds(ast.PreferAvoiding, st.sampled_from(list(ast.Rotation)), scopes),
        st.builds(ast.PreferTowardsGoal, scopes),
        st.builds(ast.PreferAwayFrom, st.sampled_from(("human", "kitchen", "obstacle", "zone")), scopes),
    )
    safety_rules = st.lists(safety_rule, max_size=4).map(tuple)
    preference_rules = st.lists(preference_rule, max_size=4).map(tuple)
    return grids(), safety_rules, preference_rules
