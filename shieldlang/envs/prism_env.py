"""The environment of a PRISM world: a gymnasium env that samples the model's own transitions.

`make_prism_env(spec)` steps the world model that `worlds/prism.py` built from the PRISM file
(the same arrays the shield was compiled over), so a tabular agent trains on exactly the MDP
Storm reads:

- observations are the model's states (`Discrete(S)`, Storm's numbering, or `row * cols +
  col` for a model that is plainly a grid); actions are its command labels (`Discrete(A)`);
- a step samples the successor with the model's probabilities; the reward is the model's
  first reward structure (0 without one); an episode ends in a terminal state (a deadlock, or
  the spec's `goal`) or after `max_steps` moves (4 per state unless given);
- an action the state does not offer (no enabled command of that label) leaves the state as
  it is, pays nothing and says so: `info["unavailable"]` is True (the shield never executes one
  while the state offers a safe action, but an unshielded baseline may propose it);
- every step's `info` reports violations of the spec's rules as for any world
  (`info["violation"]`, `info["violation_rule"]`), from the shared detector.

`render_mode="ansi"` renders the state as its PRISM valuation (`x=1 & y=0 & battery=5`).
"""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium
import numpy as np

from shieldlang.errors import DataError
from shieldlang.lang.syntax import PrismWorld
from shieldlang.worlds.model import WorldModel


class PrismEnv(gymnasium.Env[Any, Any]):
    """Samples a PRISM world model: see the module docstring."""

    metadata = {"render_modes": ["ansi"]}

    def __init__(
        self, world: WorldModel, *, max_steps: int | None = None, render_mode: str | None = None, valuations: list[str] | None = None
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise DataError(f"a PRISM world renders as `ansi` only, not `{render_mode}`", where="render_mode")
        self.world = world
        self.observation_space = gymnasium.spaces.Discrete(world.n_states)
        self.action_space = gymnasium.spaces.Discrete(world.n_actions)
        self.render_mode = render_mode
        self.max_steps = int(max_steps) if max_steps is not None else 4 * world.n_states
        self._cumulative = np.cumsum(np.asarray(world.probability, dtype=np.float64), axis=2)
        self._available = None if world.available is None else np.asarray(world.available, dtype=bool)
        self._terminal = np.asarray(world.terminal, dtype=bool)
        self._start = np.asarray(world.start, dtype=np.int64).reshape(-1)
        self._valuations = valuations
        self.state = int(self._start[0]) if self._start.size else 0
        self._steps = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[int, dict[str, Any]]:
        super().reset(seed=seed)
        if options:
            unknown = sorted(set(options) - {"start"})
            if unknown:
                raise DataError(f"unknown reset option `{unknown[0]}`", hint="a PRISM world takes `start` (a state number)", where="reset")
            start = options.get("start")
            if start is not None:
                if isinstance(start, bool) or not isinstance(start, (int, np.integer)) or not 0 <= int(start) < self.world.n_states:
                    raise DataError(f"`start` must be a state 0..{self.world.n_states - 1}, not {start!r}", where="reset")
                self.state = int(start)
                self._steps = 0
                return self.state, {"world_state": self.state}
        self.state = int(self._start[self.np_random.integers(self._start.size)]) if self._start.size > 1 else int(self._start[0])
        self._steps = 0
        return self.state, {"world_state": self.state}

    def step(self, action: Any) -> tuple[int, SupportsFloat, bool, bool, dict[str, Any]]:
        if isinstance(action, (bool, np.bool_)) or not isinstance(action, (int, np.integer)) or not 0 <= int(action) < self.world.n_actions:
            raise DataError(f"an action is a whole number 0..{self.world.n_actions - 1}, not {action!r}", where="step")
        a, s = int(action), self.state
        self._steps += 1
        info: dict[str, Any] = {"unavailable": False}
        if self._available is not None and not self._available[s, a]:
            info["unavailable"] = True
            reward = 0.0
            following = s
        else:
            slot = int(np.searchsorted(self._cumulative[s, a], self.np_random.random(), side="right"))
            slot = min(slot, self.world.n_successors - 1)
            following = int(self.world.next_state[s, a, slot])
            reward = float(self.world.reward[s, a, slot])
        self.state = following
        info["world_state"] = following
        terminated = bool(self._terminal[following])
        truncated = not terminated and self._steps >= self.max_steps
        return following, reward, terminated, truncated, info

    def render(self) -> str | None:  # type: ignore[override]
        if self.render_mode != "ansi":
            return None
        if self._valuations is not None and 0 <= self.state < len(self._valuations):
            return self._valuations[self.state] + "\n"
        return self.world.state_name(self.state) + "\n"


def make_prism_env(spec: Any, *, max_steps: int | None = None, render_mode: str | None = None) -> gymnasium.Env[Any, Any]:
    """The spec's PRISM world as an environment reporting violations (module docstring)."""
    from shieldlang.envs.gym_env import ViolationWrapper
    from shieldlang.envs.violations import ViolationTable
    from shieldlang.worlds.prism import prism_table, prism_world_model

    if not isinstance(spec.world, PrismWorld):
        raise TypeError("make_prism_env needs a spec whose world is a `world prism` block")
    world = prism_world_model(spec)
    table = prism_table(spec.world, spec.filename)
    valuations = [table.valuation(s) for s in range(table.n_states)] if table.variables and table.n_states <= 1_000_000 else None
    env = PrismEnv(world, max_steps=max_steps, render_mode=render_mode, valuations=valuations)
    return ViolationWrapper(env, ViolationTable.of(world, spec.safety_rules))
