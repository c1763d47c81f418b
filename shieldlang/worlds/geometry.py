"""Grid geometry: where each action moves on a grid, and Manhattan distances.

Shared by the grid world, the world model's metric and the preference rules. Whole-array
numpy: one slicing pass per action, two running minima per axis, never a loop over cells.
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
    here = np.arange(n, dtype=dtype).reshape(rows, cols)
    dest = np.empty((rows, cols, len(moves)), dtype=dtype)
    bump = np.ones((rows, cols, len(moves)), dtype=bool)
    for a, move in enumerate(moves):  # one slicing pass per action, not per cell
        dest[:, :, a] = here
        if move is None:
            bump[:, :, a] = False
            continue
        dr, dc = move
        # The cells whose move stays inside the grid, and the cells they move to.
        inside = (slice(max(-dr, 0), rows - max(dr, 0)), slice(max(-dc, 0), cols - max(dc, 0)))
        target = (slice(max(dr, 0), rows + min(dr, 0)), slice(max(dc, 0), cols + min(dc, 0)))
        dest[inside[0], inside[1], a] = here[target]
        bump[inside[0], inside[1], a] = False
    return dest.reshape(n, len(moves)), bump.reshape(n, len(moves))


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
