"""The environment of a gym spec: the registered env itself, reporting safety violations.

`make_gym_env(spec)` is `gymnasium.make(id, **options)` wrapped so that every step's `info`
says whether the step broke a safety rule of the spec (docs/design.md, "The public API"):

    info["violation"]       True when the step broke some rule
    info["violation_rule"]  index of the first rule it broke (spec order), -1 for none

A step is judged on the transition actually taken, `(state, action, next state, reward)`, by
the detector every world kind shares (`shieldlang.envs.violations`): the outcome of the world
model's table with that next state and reward. So `never take L`, L = `reward below N`, is
broken by a step whose reward is below N (CliffWalking's fall, which returns the agent to the
start with -100, so the next state alone would not show it); `never enter L` by ending in an
L state (a hole); `never go D in L` by taking D in an L state; `never come within K of L` by
ending within distance K of an L state (Manhattan when the world has a map, fewest moves
otherwise). `never leave grid` has nothing to break in a gym world: its table has no bumps.
"""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium

from shieldlang.envs.violations import ViolationTable, report, step_code
from shieldlang.lang.syntax import GymWorld
from shieldlang.worlds.gym import GymWorldError, construct_env, gym_world_model, load_table, resolve_id, resolved_options


class ViolationWrapper(gymnasium.Wrapper[Any, Any, Any, Any]):
    """Reports `info["violation"]` and `info["violation_rule"]` on every step.

    >>> import gymnasium, shieldlang
    >>> from shieldlang.envs.gym_env import ViolationWrapper
    >>> from shieldlang.envs.violations import ViolationTable
    >>> from shieldlang.worlds.gym import gym_world_model
    >>> spec = shieldlang.loads('''shield "cliff"
    ... world gym "CliffWalking-v1" {
    ...   label cliff = reward below -50
    ... }
    ... safety {
    ...   never take cliff
    ... }
    ... ''')
    >>> table = ViolationTable.of(gym_world_model(spec), spec.safety_rules)
    >>> env = ViolationWrapper(gymnasium.make("CliffWalking-v1"), table)
    >>> _ = env.reset(seed=0)
    >>> env.step(1)[4]["violation"]   # right from the start: off the cliff
    True
    """

    def __init__(self, env: gymnasium.Env[Any, Any], table: ViolationTable) -> None:
        super().__init__(env)
        if not isinstance(env.observation_space, gymnasium.spaces.Discrete):
            raise TypeError(f"ViolationWrapper needs a Discrete observation space, not {env.observation_space}")
        self.table = table
        self._targets, self._rewards, self._codes = table.lists()
        self._state: int | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        self._state = int(obs)
        return obs, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        state, a, following = self._state, int(action), int(obs)
        code = -1
        if state is not None and 0 <= state < len(self._codes) and 0 <= a < len(self._codes[state]):
            code = step_code(self._targets[state][a], self._rewards[state][a], self._codes[state][a], following, float(reward))
        info = dict(info)
        info.update(report(code))
        self._state = following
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
    return ViolationWrapper(env, ViolationTable.of(world, spec.safety_rules))
