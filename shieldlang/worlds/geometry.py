"""Grid geometry: where each action moves on a grid, slips, Manhattan and walking distances.

Shared by the grid world, the world model's metric and the preference rules. Whole-array
numpy: one slicing pass per action, two running minima per axis, one shifted-mask pass per
move and distance level, never a loop over cells.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from shieldlang.lang.syntax import Cell, Direction
from shieldlang.worlds.graph import UNREACHED

#: Farther than any distance inside a grid: "no such cell" (the same value as `UNREACHED`).
FAR = UNREACHED


def grid_moves(
    rows: int,
    cols: int,
    moves: Sequence[Cell | None],
    dtype: type[np.signedinteger[Any]] = np.int64,
) -> tuple[np.ndarray, np.ndarray]:
    """End cell (state index, `[S, A]` of `dtype`) of each geometric move, and whether it bumps.

    `moves[a]` is the (row, col) offset of action `a`, or None for an action that is not a
    move (it stays put, and is no bump).
    """
    n = rows * cols
    here = np.arange(n, dtype=dtype)
    dest = np.empty((n, len(moves)), dtype=dtype)
    bump = np.zeros((n, len(moves)), dtype=bool)
    here2, dest3, bump3 = here.reshape(rows, cols), dest.reshape(rows, cols, -1), bump.reshape(rows, cols, -1)
    for a, move in enumerate(moves):  # one pass per action, not per cell
        if move is None:
            dest[:, a] = here
            continue
        dr, dc = move
        # Every cell moves by one index offset; the cells whose move would leave the grid (the
        # rows and columns at the edges it heads for) stay put and bump instead.
        np.add(here, dr * cols + dc, out=dest[:, a])
        edge_rows, edge_cols = _edge(dr, rows), _edge(dc, cols)
        dest3[edge_rows, :, a] = here2[edge_rows, :]
        bump3[edge_rows, :, a] = True
        dest3[:, edge_cols, a] = here2[:, edge_cols]
        bump3[:, edge_cols, a] = True
    return dest, bump


def _edge(step: int, size: int) -> slice:
    """The rows (or columns) from which a move of `step` along that axis leaves the grid."""
    if step < 0:
        return slice(0, min(-step, size))
    return slice(max(size - step, 0), size)


def slip_outcomes(directions: Sequence[Direction], slip: float) -> list[list[tuple[Cell, float]]]:
    """Per action, its outcomes as (offset, probability): a cardinal move goes as meant with
    1 - slip and to each perpendicular side with slip / 2 (meant, then its right side, then its
    left side); diagonal moves and `stay` do not slip. Outcomes with probability 0 are left out; equal offsets are not merged here (on the
    grid two offsets can still end in the same cell: the grid merges end cells)."""
    outcomes: list[list[tuple[Cell, float]]] = []
    for direction in directions:
        if slip <= 0 or not direction.is_cardinal:
            outcomes.append([(direction.offset, 1.0)])
            continue
        dr, dc = direction.offset
        # The two perpendicular sides, the clockwise one (right of the heading) first.
        sides = [((dc, -dr), slip / 2), ((-dc, dr), slip / 2)]
        meant = [(direction.offset, 1.0 - slip)] if slip < 1 else []
        outcomes.append(meant + sides)
    return outcomes


def shift(mask: np.ndarray, offset: Cell) -> np.ndarray:
    """bool [rows, cols]: whether the cell at `offset` (row, col) from each cell is in `mask`
    (False beyond the edge)."""
    rows, cols = mask.shape
    dr, dc = offset
    padded = np.zeros((rows + 2 * abs(dr), cols + 2 * abs(dc)), dtype=bool)
    padded[abs(dr) : abs(dr) + rows, abs(dc) : abs(dc) + cols] = mask
    return padded[abs(dr) + dr : abs(dr) + dr + rows, abs(dc) + dc : abs(dc) + dc + cols]


#: A frontier with more than cells / this many candidates is stepped as whole-grid masks.
_SPARSE_FACTOR = 16


def walking_distance(
    target: np.ndarray,
    passable: np.ndarray,
    moves: Sequence[Cell | None],
    limit: int | None = None,
) -> np.ndarray:
    """int64 [rows, cols]: the fewest `moves` from each cell to the nearest `target` cell,
    every cell on the way (the start included) `passable`; the target cell itself need not
    be (an obstacle may be the target). `FAR` where no such walk exists, or it is longer
    than `limit`.

    A breadth-first search backwards from the targets, one numpy step per level. A small
    frontier is stepped as a list of cells (the cells one move back from each, deduplicated),
    so a search from a few people costs what it reaches, however large the grid; a larger
    frontier is stepped as whole-grid masks (one shift per move: a bool array shifts about 16
    times faster per cell than a list of cells is gathered). Either way the levels up to `limit` only. Moves that stay put (`None`, `stay`) are
    ignored.
    """
    target = np.asarray(target, dtype=bool)
    rows, cols = target.shape
    n = rows * cols
    passable_grid = np.asarray(passable, dtype=bool)
    passable = passable_grid.reshape(-1)
    distance = np.where(target.reshape(-1), np.int64(0), FAR)
    offsets = list(dict.fromkeys(m for m in moves if m is not None and m != (0, 0)))
    frontier = np.flatnonzero(target)
    level = 0
    while frontier.size and offsets and (limit is None or level < limit):
        level += 1
        if frontier.size * len(offsets) * _SPARSE_FACTOR > n:
            # Whole-grid step: the cells whose move (dr, dc) ends in the frontier.
            mask = np.zeros(n, dtype=bool)
            mask[frontier] = True
            grid = mask.reshape(rows, cols)
            reached = np.zeros((rows, cols), dtype=bool)
            for offset in offsets:
                reached |= shift(grid, offset)
            fresh = reached.reshape(-1) & passable & (distance == FAR)
            frontier = np.flatnonzero(fresh)
        else:
            r, c = np.divmod(frontier, cols)
            found = []
            for dr, dc in offsets:
                # The cells whose move (dr, dc) ends in the frontier: one step back from it.
                fr, fc = r - dr, c - dc
                inside = (fr >= 0) & (fr < rows) & (fc >= 0) & (fc < cols)
                found.append(fr[inside] * cols + fc[inside])
            candidates = np.concatenate(found)
            frontier = np.unique(candidates[passable[candidates] & (distance[candidates] == FAR)])
        distance[frontier] = level
    return distance.reshape(rows, cols)


def action_of(direction: Direction, action_names: Sequence[str]) -> int | None:
    """The action whose name is one of `direction`'s words; None if the world has none."""
    for index, name in enumerate(action_names):
        if Direction.from_word(str(name)) is direction:
            return index
    return None


def action_moves(action_names: Sequence[str]) -> list[Cell | None]:
    """The grid offset of each action, by its name; None for actions that are not moves."""
    moves: list[Cell | None] = [None] * len(action_names)
    for direction in Direction:
        index = action_of(direction, action_names)
        if index is not None and moves[index] is None:
            moves[index] = direction.offset
    return moves


def manhattan_distance(mask: np.ndarray) -> np.ndarray:
    """Manhattan distance (int64, same shape) from every cell to the nearest True cell of `mask`.

    Exact and linear: the L1 distance transform is separable, and each 1-D pass is a running
    minimum (`min_j g[j] + |i - j|` = two `minimum.accumulate` sweeps). `FAR` where the mask
    is empty.
    """
    grid = np.asarray(mask, dtype=bool)
    if not grid.any():
        return np.full(grid.shape, FAR, dtype=np.int64)
    g = np.where(grid, np.int64(0), FAR)
    g = _line_transform(g, axis=1)
    return _line_transform(g, axis=0)


def _line_transform(g: np.ndarray, axis: int) -> np.ndarray:
    length = g.shape[axis]
    shape = [1, 1]
    shape[axis] = length
    idx = np.arange(length, dtype=np.int64).reshape(shape)
    forward = np.minimum.accumulate(g - idx, axis=axis) + idx
    backward = np.flip(np.minimum.accumulate(np.flip(g + idx, axis=axis), axis=axis), axis=axis) - idx
    return np.minimum(np.minimum(forward, backward), FAR)
