"""The world model of a grid.

A grid world is deterministic (`K = 1`): state `row * cols + col`, actions up, right, down,
left (`spec.MOVES`). A move off the grid stays put and is a *bump*; a move into an obstacle
ends in the obstacle cell (a *crash*). Obstacle and goal cells are terminal: their own
transitions are self-loops with reward 0, and they have no bumps (they are not moves anybody
makes). Everything here is whole-array numpy: no Python loop over cells; the geometry itself
(moves, Manhattan distances) is in `shieldlang.worlds.geometry`.
"""

from __future__ import annotations

from collections.abc import Set as AbstractSet
from typing import cast

import numpy as np

from shieldlang.lang.spec import ACTION_NAMES, BUILTIN_LABELS, DEFAULT_REWARDS, MOVES, GridLayout
from shieldlang.worlds.geometry import grid_moves
from shieldlang.worlds.model import LazyReward, WorldModel


def grid_world_model(layout: GridLayout, regions: AbstractSet[str] = frozenset()) -> WorldModel:
    """Build the arrays of `layout`'s world: successors, rewards, terminals, labels, bumps.

    `regions` are the labels the spec declared as regions (areas, for wording and drawing).
    """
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

    def reward_table() -> np.ndarray:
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
        return reward[:, :, None]

    return WorldModel(
        next_state=dest[:, :, None],
        # Every move is certain: a read-only broadcast of 1.0 instead of S * A floats.
        probability=np.broadcast_to(np.float64(1.0), (n, len(MOVES), 1)),
        # Built on first read (environments, exports): compile never reads rewards.
        reward=cast(np.ndarray, LazyReward(reward_table)),
        terminal=terminal,
        start=np.array([layout.state(layout.start)], dtype=np.int64),
        action_names=ACTION_NAMES,
        state_labels=labels,
        transition_labels={},
        bump=bump,
        shape=(rows, cols),
        moves=MOVES,
        crash=obstacles.copy(),
        regions=frozenset(regions),
        description={"kind": "grid", "rows": rows, "cols": cols},
        display={"cells": grid_cells(layout), "labels": labelled_states(layout, regions), "regions": region_states(layout, regions)},
    )


def labelled_states(layout: GridLayout, regions: AbstractSet[str] = frozenset()) -> dict[str, list[int]]:
    """The states of each user label (legend letters, `label` lines; regions left out, they
    are areas rather than things), so `show` can mark where the human or the kitchen is."""
    return {
        name: np.flatnonzero(np.asarray(mask, dtype=bool).reshape(-1)).tolist()
        for name, mask in layout.labels.items()
        if name not in BUILTIN_LABELS and name not in regions and np.asarray(mask).any()
    }


def region_states(layout: GridLayout, regions: AbstractSet[str]) -> dict[str, list[int]]:
    """The states of each named region, so `show` can outline the kitchen."""
    return {
        name: np.flatnonzero(np.asarray(mask, dtype=bool).reshape(-1)).tolist()
        for name, mask in layout.labels.items()
        if name in regions and np.asarray(mask).any()
    }


def grid_cells(layout: GridLayout) -> list[str]:
    """The grid as rows of `.`, `#`, `G`, `S`: enough for `show` to draw an artifact."""
    kinds = np.full((layout.rows, layout.cols), ord("."), dtype=np.uint8)
    kinds[np.asarray(layout.goals, dtype=bool)] = ord("G")
    kinds[np.asarray(layout.obstacles, dtype=bool)] = ord("#")
    kinds[layout.start] = ord("S")
    return [row.tobytes().decode("ascii") for row in kinds]
