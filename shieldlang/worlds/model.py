"""The world model: the one abstraction the compiler works on, whatever the world.

`S` states, `A` actions, and up to `K` successors per pair, all as arrays: successor index,
probability and reward per `(s, a, k)`. Unused successor slots have probability 0 and point
back at `s`. A grid world and a gym world both end here, and the model carries what the
passes ask of a world (its geometry, its distances, its goals, how to name a state and how to
describe it in an artifact), so nothing after this step asks which kind of world it is.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from shieldlang.lang.syntax import Cell, Direction
from shieldlang.worlds.geometry import action_moves, action_of, grid_moves, manhattan_distance, walking_distance
from shieldlang.worlds.graph import PredecessorIndex, backward_levels


@dataclass(frozen=True, eq=False)
class WorldModel:
    """Arrays of one world, and what the passes need to know about it.

    next_state  int32   [S, A, K]  successor of slot k
    probability float64 [S, A, K]  its probability (rows sum to 1 over k)
    reward      float64 [S, A, K]  reward of that transition
    terminal    bool    [S]        episodes end here
    start       int64   [n]        start states
    state_labels       name -> bool [S]        (obstacle, goal, legend labels, regions, tiles)
    transition_labels  name -> bool [S, A, K]  (`reward below N`)
    bump        bool    [S, A]     the move would leave the grid (all False for gym worlds)
    action_names       one name per action, in index order
    shape       (rows, cols) when the states are the cells of a grid (`row * cols + col`), or None
    moves       the (row, col) offset of each action on that grid (None for an action that is not
                a move, e.g. Taxi's pickup); None when the world has no rows and columns. Derived
                from the action names when a shape is given without it.
    crash       bool [S], or None: states whose entry always counts as a violation, whatever the
                rules (a grid's obstacles); the environments report it
    regions     the labels that name areas ("the kitchen") rather than things ("an obstacle")
    description the artifact's `meta["world"]`: `{"kind": "grid", "rows", "cols"}` or
                `{"kind": "gym", "id", "options"}` (plus rows and cols when it has a shape)
    display     further `meta` entries a drawing of the world needs (a grid's `cells` and
                `labels`); empty for worlds `show` draws from the tables alone
    cell_of     int64 [S], or None: the grid cell (`row * cols + col`) the robot stands in, for
                worlds whose states are more than a cell (v2: a world with moving agents, the
                product with monitors). None when the states are the cells themselves (or there
                is no grid). Passes that reason about cells go through `cells()`.
    available   bool [S, A], or None (every action everywhere): whether the state offers the
                action at all (a PRISM model's state where no command of that label is
                enabled). An unavailable pair is a self-loop in the arrays; the safety pass
                never marks it safe and the environments refuse it.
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
    moves: tuple[Cell | None, ...] | None = None
    crash: np.ndarray | None = None
    regions: frozenset[str] = frozenset()
    description: Mapping[str, Any] = field(default_factory=dict)
    display: Mapping[str, Any] = field(default_factory=dict)
    cell_of: np.ndarray | None = None
    available: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.moves is None and self.shape is not None:
            object.__setattr__(self, "moves", tuple(action_moves(self.action_names)))
        if isinstance(self.reward, LazyReward):
            # Built on first read (`__getattr__`): the compiler never reads rewards, and a
            # grid's float64 table is 8 bytes per pair (80 MB at 10 million cells).
            object.__setattr__(self, "_reward_source", self.reward)
            object.__delattr__(self, "reward")

    def __getattr__(self, name: str) -> Any:
        # Only reached for attributes that are not set: a lazy reward not yet built.
        source = self.__dict__.get("_reward_source") if name == "reward" else None
        if source is None:
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        value = source()
        object.__setattr__(self, "reward", value)
        return value

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["reward"] = self.reward  # a pickled world carries its rewards, built
        state.pop("_reward_source", None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)

    @property
    def n_states(self) -> int:
        return int(self.next_state.shape[0])

    @property
    def n_actions(self) -> int:
        return int(self.next_state.shape[1])

    @property
    def n_successors(self) -> int:
        return int(self.next_state.shape[2])

    @property
    def kind(self) -> str:
        """`grid` or `gym` (from the description); `world` for a hand-built model."""
        return str(self.description.get("kind", "world"))

    @property
    def possible(self) -> np.ndarray:
        """bool [S, A, K]: the slots with a positive probability."""
        return np.asarray(self.probability > 0)

    @property
    def goal(self) -> np.ndarray:
        """bool [S]: the goal states (the `goal` label; none when the world has no such label)."""
        label = self.state_labels.get("goal")
        if label is None:
            return np.zeros(self.n_states, dtype=bool)
        return np.asarray(label, dtype=bool)

    @property
    def n_cells(self) -> int | None:
        """rows * cols of the grid the states stand on; None without a shape."""
        return None if self.shape is None else self.shape[0] * self.shape[1]

    def cells(self) -> np.ndarray:
        """int64 [S]: the grid cell of each state (the state itself when states are cells)."""
        if self.cell_of is not None:
            return np.asarray(self.cell_of, dtype=np.int64)
        return np.arange(self.n_states, dtype=np.int64)

    def lift(self, per_cell: np.ndarray) -> np.ndarray:
        """A per-cell array (first axis rows * cols) read at each state's cell: [S, ...]."""
        if self.cell_of is None:
            return per_cell
        return np.asarray(per_cell)[self.cells()]

    @property
    def has_geometry(self) -> bool:
        """Whether the states are cells of a grid and the actions moves on it."""
        return self.shape is not None and self.moves is not None

    def action_of(self, direction: Direction) -> int | None:
        """The action that goes `direction` (by its name: `up`, `north`, `n`...), or None."""
        return action_of(direction, self.action_names)

    def distance_to(self, target: np.ndarray) -> np.ndarray:
        """int64 [S]: how far each state is from the nearest `target` state.

        Manhattan distance on a grid (the metric `never come within K` and `prefer staying
        away` speak of); elsewhere the fewest moves with a positive-probability path to a
        target. `graph.UNREACHED` where there is no target (or no path).
        """
        target = np.asarray(target, dtype=bool)
        if self.shape is not None:
            return manhattan_distance(target.reshape(self.shape)).reshape(-1)
        preds = PredecessorIndex.build(self.next_state, self.possible)
        return backward_levels(preds, target, self.n_states)

    def walking_distance_to(self, target: np.ndarray, limit: int | None = None) -> np.ndarray:
        """int64 [S]: the fewest of the world's own moves from each state to the nearest
        `target` state through cells that are not obstacles (`never come within K moves`);
        `graph.UNREACHED` where none (or farther than `limit`, when given). Worlds without
        geometry count the fewest transitions, as `distance_to` does."""
        target = np.asarray(target, dtype=bool)
        if self.shape is None or self.moves is None:
            return self.distance_to(target)
        obstacle = self.state_labels.get("obstacle")
        passable = np.ones(self.shape, dtype=bool) if obstacle is None else ~np.asarray(obstacle, dtype=bool).reshape(self.shape)
        return walking_distance(target.reshape(self.shape), passable, self.moves, limit).reshape(-1)

    def move_ends(self) -> np.ndarray | None:
        """int64 [S, A]: the cell each action's move ends in on the grid (off the grid and
        non-moves stay put), whatever the transitions do; None without geometry."""
        if self.shape is None or self.moves is None:
            return None
        ends, _ = grid_moves(self.shape[0], self.shape[1], self.moves)
        return ends

    def neighbour(self, mask: np.ndarray, offset: Cell) -> np.ndarray | None:
        """bool [S]: whether the cell at `offset` (row, col) from each state is in `mask`
        (False beyond the edge); None without geometry."""
        if self.shape is None:
            return None
        rows, cols = self.shape
        dr, dc = offset
        padded = np.zeros((rows + 2, cols + 2), dtype=bool)
        padded[1:-1, 1:-1] = np.asarray(mask, dtype=bool).reshape(rows, cols)
        return padded[1 + dr : 1 + dr + rows, 1 + dc : 1 + dc + cols].reshape(-1)

    def state_name(self, state: int) -> str:
        """`(row, col)` in a grid (the robot's cell), `state N` elsewhere: how explanations name a place."""
        if self.cell_of is not None and self.shape is not None:
            return describe_state(int(self.cell_of[int(state)]), self.shape)
        if self.kind == "prism" and self.shape is None and "state_phrases" in self.display:
            return f"({self.display['state_phrases'][int(state)]})"  # a PRISM valuation: (x=1 & y=0)
        return describe_state(int(state), self.shape)


class LazyReward:
    """A world's reward table `[S, A, K]`, built when first read: pass one as `reward` to
    `WorldModel`. `build` is called once; a pickled world carries the built table."""

    def __init__(self, build: Callable[[], np.ndarray]) -> None:
        self._build = build

    def __call__(self) -> np.ndarray:
        return self._build()


def describe_state(state: int, shape: tuple[int, int] | None) -> str:
    """The one way of naming a state: `(row, col)` in a world with a shape, `state N` elsewhere."""
    if shape is None:
        return f"state {state}"
    row, col = divmod(state, shape[1])
    return f"({row}, {col})"
