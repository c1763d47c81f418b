"""The environment of a gym spec: the registered env itself, reporting safety violations.

`make_gym_env(spec)` is `gymnasium.make(id, **options)` wrapped so that every step's `info`
says whether the step broke a safety rule of the spec (docs/design.md, "The public API"):

    info["violation"]       True when the step broke some rule
    info["violation_rule"]  index of the first rule it broke (spec order), -1 for none

A step is judged on the transition actually taken, `(state, action, next state, reward)`:
`never enter L` (with or without a probability) is broken by ending in an L state (a hole);
`never take L`, L = `reward below N`, by a step whose reward is below N (CliffWalking's fall,
which returns the agent to the start with -100, so the next state alone would not show it);
`never go D in L` by taking D in an L state; `never come within K of L` (grid-shaped worlds)
by ending within Manhattan distance K of an L state. `never leave grid` has nothing to break
in a gym world: its table has no bumps.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, SupportsFloat

import gymnasium
import numpy as np

from shieldlang.lang.syntax import GymWorld, NeverComeWithin, NeverEnter, NeverGo, NeverTake, RewardBelowLabel
from shieldlang.worlds.gym import GymWorldError, construct_env, gym_world_model, load_table, resolve_id, resolved_options
from shieldlang.worlds.model import WorldModel


@dataclass(frozen=True, eq=False)
class ViolationRules:
    """What each safety rule forbids, as arrays over the world's states and actions.

    enter   rule index -> bool [S]     ending a step here breaks the rule
    go      rule index -> bool [S, A]  taking this action here breaks it
    below   rule index -> float        a step with a reward below this breaks it
    """

    enter: dict[int, np.ndarray]
    go: dict[int, np.ndarray]
    below: dict[int, float]
    n_states: int

    @staticmethod
    def of(spec: Any, world: WorldModel) -> ViolationRules:
        from shieldlang.worlds.grid import action_of, manhattan_distance

        node = spec.world
        thresholds = {item.name: float(item.threshold) for item in node.items if isinstance(item, RewardBelowLabel)}
        enter: dict[int, np.ndarray] = {}
        go: dict[int, np.ndarray] = {}
        below: dict[int, float] = {}
        for index, rule in enumerate(spec.safety_rules):
            if isinstance(rule, NeverEnter) and rule.label in world.state_labels:
                enter[index] = np.asarray(world.state_labels[rule.label], dtype=bool)
            elif isinstance(rule, NeverTake) and rule.label in thresholds:
                below[index] = thresholds[rule.label]
            elif isinstance(rule, NeverGo) and rule.label in world.state_labels:
                action = action_of(rule.direction, world.action_names)
                if action is not None:
                    mask = np.zeros((world.n_states, world.n_actions), dtype=bool)
                    mask[:, action] = world.state_labels[rule.label]
                    go[index] = mask
            elif isinstance(rule, NeverComeWithin) and rule.label in world.state_labels and world.shape is not None:
                cells = np.asarray(world.state_labels[rule.label], dtype=bool).reshape(world.shape)
                enter[index] = (manhattan_distance(cells) <= rule.distance).reshape(-1)
        return ViolationRules(enter, go, below, world.n_states)

    def first_broken(self, state: int | None, action: int, next_state: int, reward: float) -> int:
        """Index of the first rule the step breaks, -1 for none (cheap: a few lookups)."""
        broken = []
        for index, mask in self.enter.items():
            if 0 <= next_state < self.n_states and mask[next_state]:
                broken.append(index)
                break
        for index, table in self.go.items():
            if state is not None and table[state, action]:
                broken.append(index)
                break
        for index, threshold in self.below.items():
            if reward < threshold:
                broken.append(index)
                break
        return min(broken) if broken else -1


class ViolationWrapper(gymnasium.Wrapper[Any, Any, Any, Any]):
    """Reports `info["violation"]` and `info["violation_rule"]` on every step.

    >>> from shieldlang.envs.gym_env import ViolationWrapper, ViolationRules
    >>> import gymnasium, numpy as np
    >>> rules = ViolationRules(enter={}, go={}, below={0: -50.0}, n_states=48)
    >>> env = ViolationWrapper(gymnasium.make("CliffWalking-v1"), rules)
    >>> _ = env.reset(seed=0)
    >>> env.step(1)[4]["violation"]   # right from the start: off the cliff
    True
    """

    def __init__(self, env: gymnasium.Env[Any, Any], rules: ViolationRules, world: WorldModel | None = None) -> None:
        super().__init__(env)
        if not isinstance(env.observation_space, gymnasium.spaces.Discrete):
            raise TypeError(f"ViolationWrapper needs a Discrete observation space, not {env.observation_space}")
        self.rules = rules
        self.world = world
        self._state: int | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        self._state = int(obs)
        return obs, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        rule = self.rules.first_broken(self._state, int(action), int(obs), float(reward))
        info = dict(info)
        info["violation"] = rule >= 0
        info["violation_rule"] = rule
        self._state = int(obs)
        return obs, reward, terminated, truncated, info


def make_gym_env(
    spec: Any,
    *,
    max_steps: int | None = None,
    render_mode: str | None = None,
    allow_import: bool = False,
) -> gymnasium.Env[Any, Any]:
    """The spec's gym environment, built with the spec's options, reporting violations.

    `max_steps` overrides the registered episode limit. Raises SpecError when the `world gym`
    block does not check.
    """
    node = spec.world
    if not isinstance(node, GymWorld):
        raise TypeError("make_gym_env needs a spec whose world is a `world gym` block")
    load_table(spec, allow_import=allow_import)  # checks the block; raises SpecError
    world = gym_world_model(spec, allow_import=allow_import)
    options = resolved_options(node, allow_import)
    runtime: dict[str, Any] = {}
    if render_mode is not None:
        runtime["render_mode"] = render_mode
    if max_steps is not None:
        runtime["max_episode_steps"] = int(max_steps)
    try:
        env = construct_env(resolve_id(node.env_id, allow_import, node), options, **runtime)
    except GymWorldError as exc:  # pragma: no cover - the same construction succeeded above
        from shieldlang.worlds.gym import problems_to_error

        raise problems_to_error(spec, [(node.span, exc.message, exc.hint)]) from None
    return ViolationWrapper(env, ViolationRules.of(spec, world), world)
