"""MiniGrid environments of a spec: the real MiniGrid env, observing its state index.

`make_env(spec)` of a `world minigrid` spec is `gymnasium.make(ID, **options)` wrapped in
`MinigridStateEnv`: observations are the state index of the spec's world model
(`Discrete(S)`), so a tabular agent learns over MiniGrid's own dynamics; the image observation
MiniGrid returns is in `info["observation"]`. Every reset restores the spec's layout (the
layout of `reset(seed=SEED)`, `option seed SEED`): a tabular agent's states only mean
something on the layout they were numbered on. `info["violation"]` and
`info["violation_rule"]` say whether the step broke a safety rule (`envs/violations.py`, the
detector every world kind shares, computed from the rules, not from the shield).

`MinigridTracker` is what `ShieldWrapper` uses on a live MiniGrid env with any observation
(images for a deep agent): it reads the env's state itself (agent position and direction,
what it carries, doors and objects) and maps it to the state of the shield's world model. Given
a `Spec` instead of a `Shield`, it compiles the shield of every new layout on reset, cached by
the layout (a fresh LavaCrossing per episode gets its own exact shield).
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Any, SupportsFloat

import gymnasium
from gymnasium import spaces

from shieldlang.envs.violations import ViolationTable, report, step_code
from shieldlang.errors import DataError
from shieldlang.lang.spec import Spec
from shieldlang.lang.syntax import MinigridWorld
from shieldlang.runtime.shield import Shield
from shieldlang.worlds.minigrid import (
    MinigridWorldError,
    MinigridWorldModel,
    base_env,
    build_world,
    construct,
    layout_world,
    minigrid_world_model,
    read_layout,
    resolve,
    typed_options,
)

#: Per-layout shields kept by a tracker (least recently used dropped first).
LAYOUT_CACHE = 256


class MinigridStateEnv(gymnasium.Wrapper[Any, Any, Any, Any]):
    """A MiniGrid env whose observation is the state index of `world` (see the module docstring)."""

    def __init__(self, env: gymnasium.Env[Any, Any], world: MinigridWorldModel, table: ViolationTable, seed: int) -> None:
        super().__init__(env)
        self.world = world
        self.layout_seed = int(seed)
        self.observation_space = spaces.Discrete(world.n_states)
        self._targets, self._rewards, self._codes = table.lists()
        self._state: int | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        # Always the spec's layout: MiniGrid's step draws no random numbers, only its layout does.
        observation, info = self.env.reset(seed=self.layout_seed, options=options)
        self._state = self.world.state_of(self.env)
        info = dict(info)
        info["observation"] = observation
        return self._state, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        observation, reward, terminated, truncated, info = self.env.step(action)
        before, a = self._state, int(action)
        state = self.world.state_of(self.env)
        code = -1
        if before is not None and 0 <= a < len(self._codes[before]):
            code = step_code(self._targets[before][a], self._rewards[before][a], self._codes[before][a], state, float(reward))
        info = dict(info)
        info["observation"] = observation
        info.update(report(code))
        self._state = state
        return state, reward, terminated, truncated, info


def make_minigrid_env(
    spec: Spec,
    *,
    max_steps: int | None = None,
    render_mode: str | None = None,
    allow_import: bool = False,
) -> MinigridStateEnv:
    """The spec's MiniGrid env, observing state indices and reporting violations."""
    node = spec.world
    if not isinstance(node, MinigridWorld):
        raise TypeError("make_minigrid_env needs a spec whose world is a `world minigrid` block")
    world = minigrid_world_model(spec, allow_import=allow_import)  # SpecError if the block is wrong
    target = resolve(node, allow_import)
    options, seed, _ = typed_options(node, target)
    if max_steps is not None:
        options = {**options, "max_steps": int(max_steps)}
    runtime: dict[str, Any] = {} if render_mode is None else {"render_mode": render_mode}
    try:
        env = construct(target, options, **runtime)
    except MinigridWorldError as exc:  # pragma: no cover - the same construction succeeded above
        raise DataError(exc.message, exc.hint) from None
    return MinigridStateEnv(env, world, ViolationTable.of(world, spec.safety_rules), seed)


class MinigridTracker:
    """Reads a live MiniGrid env's state index for a shield; with a Spec, compiles one shield
    per layout (on `reset`) and keeps the last `LAYOUT_CACHE` of them."""

    def __init__(self, env: Any, shield: Shield | None = None, spec: Spec | None = None) -> None:
        if (shield is None) == (spec is None):
            raise TypeError("MinigridTracker needs a shield or a spec")
        if spec is not None and not isinstance(spec.world, MinigridWorld):
            raise DataError(
                "ShieldWrapper(env, spec) compiles per layout only for `world minigrid` specs",
                hint="compile other specs once: ShieldWrapper(env, shieldlang.compile(spec))",
            )
        base_env(env)  # refuses what is not MiniGrid
        _refuse_action_wrappers(env)
        self.spec = spec
        self.fixed = shield
        self._cache: OrderedDict[bytes, tuple[MinigridWorldModel, Shield | None]] = OrderedDict()
        self.world: MinigridWorldModel | None = None
        self.shield: Shield | None = shield
        self.compiled = 0  # shields compiled so far (a new layout each)

    def reset(self, env: Any) -> Shield:
        """After `env.reset`: the shield of the env's layout (compiled now if it is new)."""
        try:
            layout = read_layout(env)
        except MinigridWorldError as exc:
            raise DataError(exc.message, exc.hint) from None
        hit = self._cache.get(layout.key)
        if hit is None:
            hit = self._build(layout, env)
            self._cache[layout.key] = hit
            if len(self._cache) > LAYOUT_CACHE:
                self._cache.popitem(last=False)
        else:
            self._cache.move_to_end(layout.key)
        self.world, shield = hit
        if shield is None:
            assert self.fixed is not None
            shield = self.fixed
        self.shield = shield
        return shield

    def _build(self, layout: Any, env: Any) -> tuple[MinigridWorldModel, Shield | None]:
        if self.spec is None:
            assert self.fixed is not None
            world = build_world(layout)
            _check_layout(world, self.fixed)
            return world, None
        from shieldlang.synthesis.compiler import compile_tables

        world = layout_world(self.spec, layout)
        result = compile_tables(self.spec, world=world)
        self.compiled += 1
        return world, Shield(result.tables)

    def state(self, env: Any) -> int:
        """The state index of the env as it stands now."""
        if self.world is None:
            raise gymnasium.error.ResetNeeded("call reset() before step() on a ShieldWrapper")
        try:
            return self.world.state_of(env)
        except MinigridWorldError as exc:
            raise DataError(exc.message, exc.hint) from None


def _refuse_action_wrappers(env: Any) -> None:
    """An action wrapper between the shield and MiniGrid (StochasticActionWrapper) changes the
    action the shield decided: the shield would promise what the env does not do."""
    current = env
    for _ in range(64):
        if isinstance(current, gymnasium.ActionWrapper):
            raise DataError(
                f"`{type(current).__name__}` changes the actions on their way to MiniGrid, so the shield's decisions would not be what the env does",
                hint="put ShieldWrapper under it (ShieldWrapper(env, spec) on the env without the action wrapper), or leave it out",
            )
        current = getattr(current, "env", None)
        if current is None:
            return


def _check_layout(world: MinigridWorldModel, shield: Shield) -> None:
    """Refuse a shield compiled for another layout: its states would mean other places."""
    drawn = shield.meta.extra.get("minigrid") if hasattr(shield.meta, "extra") else None
    mine = world.display["minigrid"]
    same = (
        isinstance(drawn, dict)
        and shield.n_world_states == world.n_states
        and all(drawn.get(k) == mine[k] for k in ("width", "height", "static", "cell", "direction"))
    )
    if not same:
        raise DataError(
            f"the shield was compiled for another MiniGrid layout ({shield.n_world_states} states; this env's layout has {world.n_states})",
            hint="pass the spec instead, ShieldWrapper(env, spec), to compile the shield of each layout on reset",
        )


def observation_is_state(env: Any, shield: Shield) -> bool:
    """Whether `env` already observes the shield's state index (make_env's MinigridStateEnv)."""
    space = getattr(env, "observation_space", None)
    return isinstance(space, spaces.Discrete) and int(space.n) == shield.n_states and _has_state_env(env)


def _has_state_env(env: Any) -> bool:
    current = env
    for _ in range(64):
        if isinstance(current, MinigridStateEnv):
            return True
        current = getattr(current, "env", None)
        if current is None:
            return False
    return False


__all__ = ["MinigridStateEnv", "MinigridTracker", "make_minigrid_env"]
