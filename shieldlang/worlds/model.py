"""The world model: the one abstraction the compiler works on, whatever the world.

`S` states, `A` actions, and up to `K` successors per pair, all as arrays: successor index,
probability and reward per `(s, a, k)`. Unused successor slots have probability 0 and point
back at `s`. A grid world and a gym world both end here; nothing after this step knows which.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True, eq=False)
class WorldModel:
    """Arrays of one world.

    next_state  int32   [S, A, K]  successor of slot k
    probability float64 [S, A, K]  its probability (rows sum to 1 over k)
    reward      float64 [S, A, K]  reward of that transition
    terminal    bool    [S]        episodes end here
    start       int64   [n]        start states
    state_labels       name -> bool [S]        (obstacle, goal, legend labels, regions, tiles)
    transition_labels  name -> bool [S, A, K]  (`reward below N`)
    bump        bool    [S, A]     the move would leave the grid (all False for gym worlds)
    action_names       one name per action, in index order
    shape       (rows, cols) of a grid, or None: used only to name states as cells
    """

    next_state: np.ndarray
    probability: np.ndarray
    reward: np.ndarray
    terminal: np.ndarray
    start: np.ndarray
    action_names: tuple[str, ...]
    state_labels: Mapping[str, np.ndarray] = field(default_factory=dict)
    transition_labels: Mapping[str, np.ndarray] = field(default_factory=dict)
    bump: np.ndarray | None = None
    shape: tuple[int, int] | None = None

    @property
    def n_states(self) -> int:
        return int(self.next_state.shape[0])

    @property
    def n_actions(self) -> int:
        return int(self.next_state.shape[1])

    @property
    def n_successors(self) -> int:
        return int(self.next_state.shape[2])

    def state_name(self, state: int) -> str:
        """`(row, col)` in a grid, `state N` elsewhere: how explanations name a place."""
        return describe_state(int(state), self.shape)


def describe_state(state: int, shape: tuple[int, int] | None) -> str:
    if shape is None:
        return f"state {state}"
    row, col = divmod(state, shape[1])
    return f"({row}, {col})"
