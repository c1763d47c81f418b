"""The world model of a grid, and the grid geometry the safety and preference passes share.

A grid world is deterministic (`K = 1`): state `row * cols + col`, actions up, right, down,
left (`spec.MOVES`). A move off the grid stays put and is a *bump*; a move into an obstacle
ends in the obstacle cell. Obstacle and goal cells are terminal: their own transitions are
self-loops with reward 0, and they have no bumps (they are not moves anybody makes).
Everything here is whole-array numpy: no Python loop over cells.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from shieldlang.lang.spec import ACTION_NAMES, DEFAULT_REWARDS, MOVES, GridLayout
from shieldlang.lang.syntax import Direction
from shieldlang.worlds.model import WorldModel

#: Words that name each direction, whatever a world calls its actions.
DIRECTION_WORDS: Mapping[Direction, tuple[str, ...]] = {
    Direction.UP: ("up", "north", "n"),
    Direction.RIGHT: ("right", "east", "e"),
    Direction.DOWN: ("down", "south", "s"),
    Direction.LEFT: ("left", "west", "w"),
}

#: Far enough to be farther than any distance inside a grid; "no such cell".
FAR = np.int64(1 << 40)


def grid_world_model(layout: GridLayout) -> WorldModel:
    """Build the arrays of `layout`'s world: successors, rewards, terminals, labels, bumps."""
    rows, cols = layout.rows, layout.cols
    n = rows * cols
    obstacles = np.asarray(layout.obstacles, dtype=bool).reshape(n)
    goals = np.asarray(layout.goals, dtype=bool).reshape(n)
    terminal = obstacles | goals

    dest, off_grid = grid_moves(rows, cols, MOVES, dtype=np.int32 if n < 2**31 else np.int64)
    dest[terminal] = np.flatnonzero(terminal).astype(dest.dtype)[:, None]
    off_grid[terminal] = False
    bump = off_grid

    labels: dict[str, np.ndarray] = {}
    for name, mask in layout.labels.items():
        labels[name] = np.ascontiguousarray(np.asarray(mask, dtype=bool).reshape(n))
    labels.setdefault("obstacle", obstacles.copy())
    labels.setdefault("goal", goals.copy())

    rewards = {**DEFAULT_REWARDS, **dict(layout.rewards)}
    cell_reward = np.zeros(n, dtype=np.float64)
    for name, value in rewards.items():
        if name == "step":
            continue
        where = labels.get(name)
        if where is not None and value:
            cell_reward += np.where(where, float(value), 0.0)
    reward = cell_reward[dest]
    reward += float(rewards.get("step", 0.0))
    reward[terminal] = 0.0

    return WorldModel(
        next_state=dest[:, :, None],
        # Every move is certain: a read-only broadcast of 1.0 instead of S * A floats.
        probability=np.broadcast_to(np.float64(1.0), (n, len(MOVES), 1)),
        reward=reward[:, :, None],
        terminal=terminal,
        start=np.array([layout.state(layout.start)], dtype=np.int64),
        action_names=ACTION_NAMES,
        state_labels=labels,
        transition_labels={},
        bump=bump,
        shape=(rows, cols),
    )


def grid_moves(
    rows: int,
    cols: int,
    moves: Sequence[tuple[int, int] | None],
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
    """The action whose name is `direction`'s word (or a synonym); None if the world has none."""
    words = DIRECTION_WORDS[direction]
    for index, name in enumerate(action_names):
        if str(name).strip().lower() in words:
            return index
    return None


def action_moves(action_names: Sequence[str]) -> list[tuple[int, int] | None]:
    """The grid offset of each action, by its name; None for actions that are not moves."""
    moves: list[tuple[int, int] | None] = [None] * len(action_names)
    for direction in Direction:
        index = action_of(direction, action_names)
        if index is not None and moves[index] is None:
            moves[index] = MOVES[direction.value]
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
