"""The world model of a grid.

State `row * cols + col`; the actions are `GridLayout.directions`: up, right, down, left
(`moves 4`), then up-right, down-right, down-left, up-left (`moves 8`), then `stay` (`with
stay`), named by their `Direction.word`. A move off the grid stays put and is a *bump*; a move
into an obstacle ends in the obstacle cell (a *crash*). A diagonal move goes wherever its
target cell is, even between two obstacles (no corner-cutting check: only the target counts).
Obstacle and goal cells are terminal: their own transitions are self-loops with reward 0, and
they have no bumps (they are not moves anybody makes).

Without `slip` the world is deterministic (`K = 1`, the arrays of version 1 exactly). With
`slip P` a cardinal move has up to three outcomes (`K = 3`): as meant with 1 - P, to its right
and to its left side with P / 2 each; outcomes that end in the same cell are merged into one
slot (a move along a wall: the slip into the wall and staying put are one outcome), unused
slots have probability 0 and point back at the state. `bump[s, a]` is whether some outcome
of the move leaves the grid (`never leave grid` forbids such a move, as every rule without a
probability forbids a move of which some outcome breaks it).

Everything here is whole-array numpy: no Python loop over cells; the geometry itself
(moves, slips, distances) is in `shieldlang.worlds.geometry`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Set as AbstractSet
from typing import Any, cast

import numpy as np

from shieldlang.errors import DataError
from shieldlang.lang.limits import SLOTS_PER_STATE
from shieldlang.lang.spec import BUILTIN_LABELS, DEFAULT_REWARDS, GridLayout
from shieldlang.lang.syntax import Cell, Direction
from shieldlang.worlds.geometry import grid_moves, slip_outcomes
from shieldlang.worlds.model import LazyReward, WorldModel


def grid_world_model(layout: GridLayout, regions: AbstractSet[str] = frozenset(), *, max_states: int | None = None) -> WorldModel:
    """Build the arrays of `layout`'s world: successors, rewards, terminals, labels, bumps.

    `regions` are the labels the spec declared as regions (areas, for wording and drawing).
    A layout with agents gets the joint game of the robot and them (`worlds.agents`).
    `max_states` (the spec's limit) refuses, before allocating, a slippery grid whose
    transitions are more than `limits.SLOTS_PER_STATE` per state of the limit (`size_problem`).
    """
    if max_states is not None:
        problem = size_problem(layout, max_states)
        if problem is not None:
            message, hint = problem
            raise DataError(message, hint=hint, code="grid-too-large")
    if layout.agents:
        from shieldlang.worlds.agents import agent_world_model

        return agent_world_model(grid_world_model(dataclasses.replace(layout, agents=()), regions), layout)
    rows, cols = layout.rows, layout.cols
    n = rows * cols
    obstacles = np.asarray(layout.obstacles, dtype=bool).reshape(n)
    goals = np.asarray(layout.goals, dtype=bool).reshape(n)
    terminal = obstacles | goals

    directions = layout.directions
    moves: tuple[Cell, ...] = tuple(d.offset for d in directions)
    n_actions = len(directions)
    dtype = np.int32 if n < 2**31 else np.int64
    slip = float(layout.slip)
    if slip > 0:
        next_state, probability, bump = slip_transitions(rows, cols, directions, slip, terminal, dtype)
    else:
        dest, off_grid = grid_moves(rows, cols, moves, dtype=dtype)
        ends = np.flatnonzero(terminal)  # their rows: self-loops, no bumps
        dest[ends] = ends.astype(dest.dtype)[:, None]
        off_grid[ends] = False
        bump = off_grid
        next_state = dest[:, :, None]
        # Every move is certain: a read-only broadcast of 1.0 instead of S * A floats.
        probability = np.broadcast_to(np.float64(1.0), (n, n_actions, 1))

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
        reward = cell_reward[next_state]
        reward += float(rewards.get("step", 0.0))
        reward[terminal] = 0.0
        return reward

    return WorldModel(
        next_state=next_state,
        probability=probability,
        # Built on first read (environments, exports): compile never reads rewards.
        reward=cast(np.ndarray, LazyReward(reward_table)),
        terminal=terminal,
        start=np.array([layout.state(layout.start)], dtype=np.int64),
        action_names=tuple(d.word for d in directions),
        state_labels=labels,
        transition_labels={},
        bump=bump,
        shape=(rows, cols),
        moves=moves,
        crash=obstacles.copy(),
        regions=frozenset(regions),
        description={"kind": "grid", "rows": rows, "cols": cols},
        display={
            "cells": grid_cells(layout),
            "labels": labelled_states(layout, regions),
            "regions": region_states(layout, regions),
            **stay_phrases(directions),
        },
    )


def stay_phrases(directions: tuple[Direction, ...]) -> dict[str, list[str]]:
    """How explanations say the moves of a grid `with stay`: "I stayed put instead of going up",
    "going up would ...", "staying put would ..." (the word `stay` is no verb after "went" or
    "going"). Empty for grids without stay: their sentences are version 1's."""
    if Direction.STAY not in directions:
        return {}
    words = [d.word for d in directions]
    return {
        "action_phrases": ["staying put" if w == "stay" else f"going {w}" for w in words],
        "action_past": ["stayed put" if w == "stay" else f"went {w}" for w in words],
        "action_base": ["stay put" if w == "stay" else f"go {w}" for w in words],
    }


#: Bytes per slot a compile of a slippery grid needs at its peak (successor, probability, their
#: transposed copies, the safety pass's masks), measured at 500 x 500 x 9 x 3: 334 MB.
_BYTES_PER_SLOT = 50


def size_problem(layout: GridLayout, max_states: int) -> tuple[str, str] | None:
    """Why the grid is too big to build under `max_states` (message, hint), or None: more
    transition slots than `limits.SLOTS_PER_STATE` per state of the limit (the checker
    refuses such a spec first; this guards layouts built in code)."""
    slots = layout.transition_slots
    if slots <= max_states * SLOTS_PER_STATE:
        return None
    needed = -(-slots // SLOTS_PER_STATE)
    message = (
        f"this {layout.rows} x {layout.cols} grid has {slots:,} transitions (about "
        f"{slots * _BYTES_PER_SLOT / 1e9:.1f} GB to compile), more than the limit of {max_states:,} states "
        f"allows ({SLOTS_PER_STATE} transitions per state)"
    )
    hint = (
        f"if the machine has the memory, raise the limit (`--max-states {needed}` on the command line, "
        f"`load(..., max_states={needed})` in Python); or make the grid smaller, or drop `stay` and the diagonals"
    )
    return message, hint


def slip_transitions(
    rows: int,
    cols: int,
    directions: tuple[Direction, ...],
    slip: float,
    terminal: np.ndarray,
    dtype: type[np.signedinteger[Any]] = np.int64,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`next_state`, `probability` ([S, A, K], K the most outcomes of an action) and `bump`
    ([S, A]: some outcome leaves the grid) of a slippery grid; equal end cells merged."""
    n = rows * cols
    outcomes = slip_outcomes(directions, slip)
    n_actions, width = len(directions), max(len(o) for o in outcomes)
    offsets = list(dict.fromkeys(offset for per_action in outcomes for offset, _ in per_action))
    ends, off_grid = grid_moves(rows, cols, offsets, dtype=dtype)
    ends, off_grid = np.ascontiguousarray(ends.T), np.ascontiguousarray(off_grid.T)  # one row per offset
    here = np.arange(n, dtype=dtype)
    # Built action by action, slot by slot, as contiguous rows of n cells; transposed once at the end.
    next_state = np.empty((n_actions, width, n), dtype=dtype)
    probability = np.zeros((n_actions, width, n), dtype=np.float64)
    bumps = np.zeros((n_actions, n), dtype=bool)
    for a, per_action in enumerate(outcomes):  # a few rows per action, never a loop over cells
        next_state[a] = here
        for k, (offset, p) in enumerate(per_action):
            column = offsets.index(offset)
            next_state[a, k] = ends[column]
            probability[a, k] = p
            bumps[a] |= off_grid[column]
        # Merge outcomes that end in the same cell into the earlier slot; a merged slot is unused.
        for k in range(1, len(per_action)):
            for j in range(k):
                same = (next_state[a, k] == next_state[a, j]) & (probability[a, j] > 0) & (probability[a, k] > 0)
                probability[a, j] += np.where(same, probability[a, k], 0.0)
                probability[a, k][same] = 0.0
            np.copyto(next_state[a, k], here, where=probability[a, k] == 0)
    next_state[:, :, terminal] = here[terminal]
    probability[:, :, terminal] = 0.0
    probability[:, 0, terminal] = 1.0
    bumps[:, terminal] = False
    return (
        np.ascontiguousarray(next_state.transpose(2, 0, 1)),
        np.ascontiguousarray(probability.transpose(2, 0, 1)),
        np.ascontiguousarray(bumps.T),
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
