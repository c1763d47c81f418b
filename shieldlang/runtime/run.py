"""A run of a shield: the product state followed step by step (docs/runtime.md, "Runs").

A shield compiled from a spec with history (rules over time, `once` rewards, `until/after
visiting` preferences) decides over product states: a world state paired with the state of the
rules' monitors. An agent sees the world; the run keeps the monitor:

    run = shield.start(world_state)          # the product state of a run's first position
    decision = run.decide(proposed, q)       # shield.decide(run.state, proposed, q)
    run.step(decision.action, next_world)    # the monitor reads the move; the new product state

A shield without history has one monitor state: then `run.state` is the world state and
`step` returns the next world state, so the same loop serves every shield.

`step` is a few reads of plain Python lists (the product map, converted once per shield and
shared by all its runs): no numpy scalar on the per-step path. A world state the compiled
product does not pair with the monitor's next state means the shield was compiled for another
world: a `DataError`, never a silently wrong product state. The run does not know the world's
moves (only the artifact's tables): give `step` the state the world actually reached.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from shieldlang.errors import DataError
from shieldlang.tables.product_map import ProductMap

if TYPE_CHECKING:
    from shieldlang.runtime.shield import Decision, Shield


class ProductLists:
    """A product map as flat Python lists, for per-step lookups (built once per shield)."""

    __slots__ = ("monitor", "world", "letter", "update", "initial", "index", "n_world", "n_monitors", "n_letters", "n_actions", "names")

    def __init__(self, product: ProductMap) -> None:
        update = np.asarray(product.update)
        self.n_monitors, self.n_letters, self.n_actions = (int(n) for n in update.shape)
        self.n_world = product.n_world_states
        self.monitor: list[int] = np.asarray(product.monitor_state).tolist()
        self.world: list[int] = np.asarray(product.world_state).tolist()
        self.letter: list[int] = np.asarray(product.letter).tolist()
        # update[(m * L + l) * A + a] and index[s * M + m]: one list read each
        self.update: list[int] = update.reshape(-1).tolist()
        self.initial: list[int] = np.asarray(product.initial).tolist()
        self.index: list[int] = np.asarray(product.index).reshape(-1).tolist()
        self.names: tuple[str, ...] = tuple(product.monitor_names)

    def start(self, world_state: int) -> int:
        monitor = self.initial[self.letter[world_state]]
        return self.index[world_state * self.n_monitors + monitor]

    def monitor_name(self, monitor: int) -> str:
        if 0 <= monitor < len(self.names):
            return self.names[monitor]
        return f"monitor state {monitor}"


class Run:
    """One run of `shield`, from `world_state` (see the module docstring).

    state          the product state (the tables' state: what `decide` reads)
    world_state    the world's own state
    monitor_state  the monitors' state (0 for a shield without history)
    steps          moves taken so far
    """

    __slots__ = ("shield", "_state", "_world", "_steps", "_lists", "_n_world", "_n_actions", "_decide")

    def __init__(self, shield: Shield, world_state: int | np.integer[Any]) -> None:
        self.shield = shield
        self._lists: ProductLists | None = shield._product_lists()
        self._n_world = shield.n_world_states
        self._n_actions = shield.n_actions
        self._decide = shield.decide
        world_state = _state_of(world_state, self._n_world, "world state")
        self._world = world_state
        self._steps = 0
        lists = self._lists
        if lists is None:
            self._state = world_state
        else:
            state = lists.start(world_state)
            if state < 0:
                raise DataError(
                    f"the shield's product has no state for a run that starts in {shield.explainer.world_state_name(world_state)}",
                    hint="compile the shield from the spec of this very world",
                )
            self._state = state

    @property
    def state(self) -> int:
        return self._state

    @property
    def world_state(self) -> int:
        return self._world

    @property
    def monitor_state(self) -> int:
        lists = self._lists
        return 0 if lists is None else lists.monitor[self._state]

    @property
    def monitor_name(self) -> str | None:
        """What the monitors remember ("charger visited"), or None without history."""
        lists = self._lists
        return None if lists is None else lists.monitor_name(lists.monitor[self._state])

    @property
    def steps(self) -> int:
        return self._steps

    def decide(self, proposed: int, q_values: Sequence[float] | np.ndarray | None = None) -> Decision:
        """`shield.decide(run.state, proposed, q_values)`: the same Decision, from the same generator."""
        return self._decide(self._state, proposed, q_values)

    def step(self, action: int | np.integer[Any], next_world_state: int | np.integer[Any]) -> int:
        """Advance by one move: `action` was executed and the world is now in
        `next_world_state`. Returns (and keeps) the new product state."""
        lists = self._lists
        if next_world_state.__class__ is not int or action.__class__ is not int:
            action = _state_of(action, self._n_actions, "action")
            next_world_state = _state_of(next_world_state, self._n_world, "world state")
        elif not (0 <= next_world_state < self._n_world and 0 <= action < self._n_actions):
            action = _state_of(action, self._n_actions, "action")
            next_world_state = _state_of(next_world_state, self._n_world, "world state")
        if lists is None:
            self._state = self._world = next_world_state
            self._steps += 1
            return next_world_state
        n_monitors = lists.n_monitors
        monitor = lists.update[(lists.monitor[self._state] * lists.n_letters + lists.letter[next_world_state]) * self._n_actions + action]
        state = lists.index[next_world_state * n_monitors + monitor]
        if state < 0:
            raise self._unknown(action, next_world_state, monitor)
        self._state = state
        self._world = next_world_state
        self._steps += 1
        return state

    def _unknown(self, action: int, next_world_state: int, monitor: int) -> DataError:
        names = self.shield.explainer
        lists = self._lists
        assert lists is not None
        return DataError(
            f"going {names.action_name(action)} from {names.world_state_name(self._world)} cannot reach "
            f"{names.world_state_name(next_world_state)} ({lists.monitor_name(monitor)}) in the world this shield was compiled for",
            hint="step with the state the world actually reached, in the world of the shield's spec",
        )

    def __repr__(self) -> str:
        name = self.monitor_name
        extra = f", monitor={self.monitor_state} ({name!r})" if name is not None else ""
        return f"Run(state={self._state}, world_state={self._world}{extra}, steps={self._steps})"


def _state_of(value: object, n: int, what: str) -> int:
    """An integer index 0..n-1 (Python or numpy, not a bool or float), or a DataError."""
    if isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_)):
        if 0 <= int(value) < n:
            return int(value)
        raise DataError(f"{what} {int(value)} is out of range (0..{n - 1})")
    shown = repr(value)
    if len(shown) > 60:
        shown = shown[:57] + "..."
    raise DataError(f"the {what} must be an integer, got {shown} ({type(value).__name__})")
