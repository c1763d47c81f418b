"""A brute-force reference of version 2's grid: 8 moves, `stay`, slips, walking distances,
the 8-move avoiding rule, written from the language reference with plain loops.

It shares no code with `shieldlang.worlds.grid` or `geometry`: its own move table, its own
slip outcomes (if-statements over the heading), its own breadth-first walk (a deque per
cell), its own preference rule. The world it builds is `tests.reference.RefWorld`, so
`tests.reference.safety` (which knows the v2 rules) computes its shield.
"""

from __future__ import annotations

from collections import deque

from shieldlang.lang import syntax as ast
from tests.reference import ANTICLOCKWISE, CLOCKWISE, RefGrid, RefWorld, neighbours_in_order, relative_position

#: (name, row offset, col offset) of every move, in a `moves 8 with stay` world's order.
MOVE_TABLE = (
    ("up", -1, 0),
    ("right", 0, 1),
    ("down", 1, 0),
    ("left", 0, -1),
    ("up-right", -1, 1),
    ("down-right", 1, 1),
    ("down-left", 1, -1),
    ("up-left", -1, -1),
)


def action_table(moves: int, stay: bool) -> list[tuple[str, int, int]]:
    """The actions of `moves 4|8 [with stay]` as (name, row offset, col offset)."""
    table = list(MOVE_TABLE[:moves])
    if stay:
        table.append(("stay", 0, 0))
    return table


def right_of(dr: int, dc: int) -> tuple[int, int]:
    """The heading a quarter turn clockwise of (dr, dc) on a north-up map."""
    if (dr, dc) == (-1, 0):
        return (0, 1)  # north -> east
    if (dr, dc) == (0, 1):
        return (1, 0)  # east -> south
    if (dr, dc) == (1, 0):
        return (0, -1)  # south -> west
    return (-1, 0)  # west -> north


def left_of(dr: int, dc: int) -> tuple[int, int]:
    """The heading a quarter turn anticlockwise of (dr, dc)."""
    r = right_of(dr, dc)
    return (-r[0], -r[1])


def outcomes(name: str, dr: int, dc: int, slip: float) -> list[tuple[int, int, float]]:
    """(row offset, col offset, probability) of one action: as meant, then its right side,
    then its left side for a cardinal move on a slippery floor; nothing else slips."""
    cardinal = name in ("up", "right", "down", "left")
    if slip == 0 or not cardinal:
        return [(dr, dc, 1.0)]
    result = []
    if slip < 1:
        result.append((dr, dc, 1.0 - slip))
    rr, rc = right_of(dr, dc)
    lr, lc = left_of(dr, dc)
    result.append((rr, rc, slip / 2))
    result.append((lr, lc, slip / 2))
    return result


def grid_world_v2(grid: RefGrid, moves: int = 4, stay: bool = False, slip: float = 0.0) -> RefWorld:
    """The RefWorld of a v2 grid: every outcome's end cell (off the grid: stays, a bump; into
    an obstacle: ends there), outcomes ending in the same cell added up, first one first."""
    table = action_table(moves, stay)
    n = grid.rows * grid.cols
    succ = []
    terminal = []
    bump = []
    for s in range(n):
        r, c = grid.cell(s)
        is_terminal = (r, c) in grid.obstacles or (r, c) in grid.goals
        terminal.append(is_terminal)
        row_succ = []
        row_bump = []
        for name, dr, dc in table:
            if is_terminal:
                row_succ.append([(s, 1.0, frozenset[str]())])
                row_bump.append(False)
                continue
            merged: dict[int, float] = {}
            bumped = False
            for odr, odc, p in outcomes(name, dr, dc, slip):
                nr, nc = r + odr, c + odc
                if not (0 <= nr < grid.rows and 0 <= nc < grid.cols):
                    nr, nc = r, c
                    bumped = True
                t = grid.state((nr, nc))
                merged[t] = merged.get(t, 0.0) + p
            row_succ.append([(t, p, frozenset[str]()) for t, p in merged.items() if p > 0])
            row_bump.append(bumped)
        succ.append(row_succ)
        bump.append(row_bump)
    labels = {name: {grid.state(cell) for cell in cells} for name, cells in grid.labels.items()}
    return RefWorld(n, len(table), succ, terminal, bump, labels, [grid.state(grid.start)], grid, tuple(t[0] for t in table))


def walking_to(world: RefWorld, s: int, label: str) -> int | None:
    """The fewest of the world's moves from s to a `label` cell, every cell before the last
    one free of obstacles (a plain BFS over cells); None when there is no such walk."""
    grid = world.grid
    assert grid is not None
    targets = {grid.cell(t) for t in world.state_labels[label]}
    start = grid.cell(s)
    if start in targets:
        return 0
    if start in grid.obstacles:
        return None
    offsets = [offset for name, *offset in MOVE_TABLE if name in world.actions]
    seen = {start}
    queue = deque([(start, 0)])
    while queue:
        (r, c), d = queue.popleft()
        for dr, dc in offsets:
            nxt = (r + dr, c + dc)
            if not (0 <= nxt[0] < grid.rows and 0 <= nxt[1] < grid.cols):
                continue
            if nxt in targets:
                return d + 1
            if nxt not in seen and nxt not in grid.obstacles:
                seen.add(nxt)
                queue.append((nxt, d + 1))
    return None


def around_action(world: RefWorld, s: int, rotation: ast.Rotation) -> int:
    """`prefer avoiding obstacles clockwise|anticlockwise` at s, 8 moves included: the v1
    rule's move, or, when the first obstacle is N, E, S or W and the world has diagonals, the
    diagonal that turns the obstacle's corner if its end cell is a free cell of the grid."""
    grid = world.grid
    assert grid is not None
    cell = grid.cell(s)
    table = CLOCKWISE if rotation == ast.Rotation.CLOCKWISE else ANTICLOCKWISE
    names = {0: "up", 1: "right", 2: "down", 3: "left"}
    for k, o in enumerate(neighbours_in_order(cell)):
        if o not in grid.obstacles:
            continue
        move = names[table[relative_position(cell, o)]]
        if k < 4 and "up-right" in world.actions:
            _, mr, mc = next(t for t in MOVE_TABLE if t[0] == move)
            end = (o[0] + mr, o[1] + mc)
            inside = 0 <= end[0] < grid.rows and 0 <= end[1] < grid.cols
            if inside and end not in grid.obstacles:
                offset = (end[0] - cell[0], end[1] - cell[1])
                return next(i for i, name in enumerate(world.actions) if name != "stay" and MOVE_TABLE[i][1:] == offset)
        return world.actions.index(move)
    return -1
