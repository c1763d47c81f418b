"""`ShieldWrapper`: any gymnasium environment with Discrete states and actions, shielded.

Example, on the built-in scenario of the paper (start in the south-west corner, state 24):

>>> from importlib.resources import files
>>> import shieldlang
>>> spec = shieldlang.loads(files("shieldlang").joinpath("scenarios/paper.shield").read_text())
>>> env = shieldlang.ShieldWrapper(shieldlang.make_env(spec), shieldlang.compile(spec), seed=0)
>>> state, info = env.reset(seed=0)
>>> state
24
>>> env.action_masks()          # up, right, down, left: down and left would leave the grid
array([1, 1, 0, 0], dtype=int8)
>>> state, reward, terminated, truncated, info = env.step(3)   # the agent proposes "left"
>>> decision = info["shield"]
>>> decision.kind, decision.proposed, decision.action
('unsafe', 3, 1)
>>> print(decision.explanation)
I went right instead of left, because going left would leave the grid.
>>> info["violation"]
False
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, SupportsFloat

import gymnasium
import numpy as np
from gymnasium import spaces

from shieldlang.errors import DataError
from shieldlang.runtime.shield import Decision, Shield

QValues = Callable[[int], Any]


class ShieldWrapper(gymnasium.Wrapper[Any, Any, Any, Any]):
    """Replace the unsafe actions of any agent before they reach `env`.

    env       a gymnasium env with `Discrete` observations and actions (start 0), of the same
              sizes as the shield's tables
    shield    a `Shield`; the wrapper works on its own copy (same tables), so its random safe
              replacements are its own and `reset(seed=N)` makes them reproducible
    q_values  optional `q_values(state) -> array [A]` (e.g. an agent's `q_values` method): with
              it the full algorithm runs, preferred actions included; without it only the
              safety part runs, since there are no Q-values to compare a preferred action with
    seed      seed of the wrapper's replacement generator (default: the shield's own seed)

    Every step's `info["shield"]` is the `Decision`. `action_masks()` is the int8 mask of the
    current state's safe actions, for maskable agents; where a state has no safe action at all
    it is all ones (the shield then executes the proposal anyway, and an all-zero mask would
    make `Discrete.sample(mask=...)` silently return the first action).
    """

    def __init__(
        self,
        env: gymnasium.Env[Any, Any],
        shield: Shield,
        q_values: QValues | None = None,
        seed: int | None = None,
    ) -> None:
        super().__init__(env)
        if not isinstance(shield, Shield):
            raise DataError(f"ShieldWrapper needs a shieldlang Shield, got {type(shield).__name__}")
        _check_space(env.observation_space, "observation", shield.n_states, "states")
        _check_space(env.action_space, "action", shield.n_actions, "actions")
        if q_values is not None and not callable(q_values):
            raise DataError(
                f"q_values must be a callable q_values(state) -> array, got {type(q_values).__name__}",
                hint="pass agent.q_values, not agent.q_values(state)",
            )
        self.shield = shield.with_options() if seed is None else shield.with_options(seed=seed)
        self.q_values = q_values
        self.last_decision: Decision | None = None
        self._state: int | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        observation, info = self.env.reset(seed=seed, options=options)
        if seed is not None:
            self.shield.reseed(seed)
        self._state = int(observation)
        self.last_decision = None
        return observation, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        state = self._state
        if state is None:
            raise gymnasium.error.ResetNeeded("call reset() before step() on a ShieldWrapper")
        q = self.q_values(state) if self.q_values is not None else None
        decision = self.shield.decide(state, int(action), q)
        observation, reward, terminated, truncated, info = self.env.step(decision.action)
        info = dict(info)
        info["shield"] = decision
        self.last_decision = decision
        self._state = int(observation)
        return observation, reward, terminated, truncated, info

    @property
    def state(self) -> int | None:
        """The current state as the wrapper tracks it (None before the first reset)."""
        return self._state

    def action_masks(self) -> np.ndarray:
        """int8 [A]: 1 for the safe actions of the current state (all ones where none is)."""
        if self._state is None:
            raise gymnasium.error.ResetNeeded("call reset() before action_masks()")
        return self.shield.action_mask(self._state)


def _check_space(space: Any, what: str, expected: int, unit: str) -> None:
    if not isinstance(space, spaces.Discrete):
        raise DataError(
            f"ShieldWrapper needs a Discrete {what} space, got {space!r}",
            hint="shields are tables over integer states and actions; wrap a toy-text or grid world",
        )
    if int(space.start) != 0:
        raise DataError(f"ShieldWrapper needs the {what} space to start at 0, got {space!r}")
    if int(space.n) != expected:
        raise DataError(
            f"the env's {what} space has {int(space.n)} {unit} but the shield has {expected}",
            hint="compile the shield from the spec of this very world",
        )
