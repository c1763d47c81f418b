"""MiniGrid worlds: every transition of the world model against MiniGrid's own `env.step` from
that state restored, on every small supported environment; refusals of what is not modelled."""

from __future__ import annotations

import copy
import warnings
from typing import Any

import gymnasium
import numpy as np
import pytest

pytest.importorskip("minigrid")

from minigrid.core.grid import Grid  # noqa: E402
from minigrid.core.world_object import Ball, Box, Door, Key, Lava, Wall  # noqa: E402
from minigrid.envs.empty import EmptyEnv  # noqa: E402
from minigrid.minigrid_env import MiniGridEnv  # noqa: E402

from shieldlang.worlds.minigrid import (  # noqa: E402
    ACTION_NAMES,
    MinigridWorldError,
    MinigridWorldModel,
    base_env,
    build_world,
    config_of,
    read_layout,
    reset_layout,
)

warnings.filterwarnings("ignore", category=UserWarning)

#: Every small supported environment, with the seeds whose layouts are checked.
SMALL: list[tuple[str, dict[str, Any], tuple[int, ...]]] = [
    ("MiniGrid-LavaGapS5-v0", {}, (0, 1)),
    ("MiniGrid-LavaGapS7-v0", {}, (0, 3)),
    ("MiniGrid-LavaCrossingS9N1-v0", {}, (0, 5)),
    ("MiniGrid-LavaCrossingS9N2-v0", {}, (2,)),
    ("MiniGrid-LavaCrossingS11N5-v0", {}, (0,)),
    ("MiniGrid-SimpleCrossingS9N1-v0", {}, (0,)),
    ("MiniGrid-DistShift1-v0", {}, (0,)),
    ("MiniGrid-DistShift2-v0", {}, (0,)),
    ("MiniGrid-Empty-5x5-v0", {}, (0,)),
    ("MiniGrid-Empty-Random-6x6-v0", {}, (4,)),
    ("MiniGrid-FourRooms-v0", {}, (0,)),
    ("MiniGrid-DoorKey-5x5-v0", {}, (0, 1)),
    ("MiniGrid-DoorKey-6x6-v0", {}, (0,)),
    ("MiniGrid-MultiRoom-N2-S4-v0", {}, (0,)),
]


def _restore(env: Any, template: Any, world: MinigridWorldModel, state: int) -> None:
    """Put the live env into `state` of `world`: the reset grid with the state's doors and loose
    objects, the agent's position, direction and hand."""
    base = base_env(env)
    layout = world.layout
    assert layout is not None and world.enumeration is not None
    carried, bits, things = world.enumeration.configs[int(world.enumeration.state_config[state])]
    # Walls, lava, goals and floor are never changed by a step: share them; doors are fresh.
    grid = Grid(layout.width, layout.height)
    grid.grid = [None if o is not None and o.type in ("key", "ball", "box") else o for o in template.grid]
    for cell, b in zip(layout.doors, bits):
        grid.grid[cell] = Door(template.grid[cell].color, is_open=bool(b & 1), is_locked=bool(b & 2))
    for cell, thing in things:
        obj = _make(thing)
        grid.grid[cell] = obj
        obj.cur_pos = np.array([cell % layout.width, cell // layout.width])
    base.grid = grid
    base.carrying = _make(carried) if carried is not None else None
    slot = int(world.enumeration.state_slot[state])
    cell = slot // 4
    base.agent_pos = (cell % layout.width, cell // layout.width)
    base.agent_dir = slot % 4
    base.step_count = 0


def _make(thing: Any) -> Any:
    kind, color, contents = thing
    if kind == "key":
        return Key(color)
    if kind == "ball":
        return Ball(color)
    return Box(color, _make(contents) if contents is not None else None)


def _check_every_transition(env: Any, world: MinigridWorldModel, sample: int | None = None) -> int:
    """Every `(state, action)` against `env.step`; with `sample`, that many states at random
    and as many of those whose pickup, drop or toggle changes something."""
    base = base_env(env)
    template = copy.deepcopy(base.grid)
    layout, found = world.layout, world.enumeration
    assert layout is not None and found is not None and world.cell_of is not None and world.direction_of is not None
    checked = 0
    states = np.arange(world.n_states)
    if sample is not None and world.n_states > 2 * sample:
        rng = np.random.default_rng(0)
        acting = np.flatnonzero((world.next_state[:, 3:6, 0] != states[:, None]).any(axis=1))
        states = np.union1d(rng.choice(world.n_states, sample, replace=False), rng.choice(acting, min(sample, acting.size), replace=False))
    for state in states.tolist():
        for action in range(world.n_actions):
            _restore(env, template, world, state)
            assert world.state_of(env) == state
            _, reward, terminated, _, _ = base.step(action)
            expected = int(world.next_state[state, action, 0])
            if world.terminal[state]:
                # An episode that has ended is not stepped: the model keeps the state.
                assert expected == state
                continue
            x, y = (int(v) for v in base.agent_pos)
            where = f"{world.state_name(state)} {ACTION_NAMES[action]}"
            assert (x, y) == (world.cell_of[expected] % layout.width, world.cell_of[expected] // layout.width), where
            assert base.agent_dir == world.direction_of[expected], where
            assert config_of(base, layout) == found.configs[int(found.state_config[expected])], where
            assert world.state_of(env) == expected, where
            assert bool(terminated) == bool(world.terminal[expected]), where
            assert np.sign(float(reward)) == np.sign(float(world.reward[state, action, 0])), where
            checked += 1
    return checked


@pytest.mark.parametrize(("env_id", "options", "seeds"), SMALL, ids=[s[0] for s in SMALL])
def test_every_transition_equals_env_step(env_id: str, options: dict[str, Any], seeds: tuple[int, ...]) -> None:
    env = gymnasium.make(env_id, disable_env_checker=True, **options)
    for seed in seeds:
        layout = reset_layout(env, seed)
        world = build_world(layout)
        assert world.start[0] == world.state_of(env)
        assert _check_every_transition(env, world) > 0


def test_boxes_balls_and_locked_doors_of_a_hand_built_layout() -> None:
    """A layout with every movable kind: a box holding a key, a ball, a locked and a closed door."""

    class Yard(EmptyEnv):
        def _gen_grid(self, width: int, height: int) -> None:
            super()._gen_grid(width, height)
            for y in range(1, height - 1):
                self.grid.set(3, y, Wall())
            self.grid.set(3, 1, Door("yellow", is_locked=True))
            self.grid.set(3, 3, Door("blue"))
            self.grid.set(2, 1, Box("red", Key("yellow")))
            self.grid.set(1, 3, Ball("blue"))
            self.grid.set(4, 2, Lava())

    env = Yard(size=6, agent_start_pos=(1, 1))
    world = build_world(reset_layout(env, 0))
    assert len(world.enumeration.configs) > 10  # type: ignore[union-attr]
    assert _check_every_transition(env, world, sample=250) > 1000


def test_ids_layouts_and_objects_not_modelled_are_refused() -> None:
    env = gymnasium.make("MiniGrid-Dynamic-Obstacles-5x5-v0", disable_env_checker=True)
    env.reset(seed=0)
    with pytest.raises(MinigridWorldError, match="overrides MiniGrid's `step`"):
        read_layout(env)

    class Odd(Wall):
        pass

    class Strange(EmptyEnv):
        def _gen_grid(self, width: int, height: int) -> None:
            super()._gen_grid(width, height)
            self.grid.set(2, 2, Odd())

    with pytest.raises(MinigridWorldError, match="does not model"):
        reset_layout(Strange(size=5), 0)
    with pytest.raises(MinigridWorldError, match="not a MiniGrid environment"):
        base_env(gymnasium.make("FrozenLake-v1"))


def test_too_many_states_is_a_clear_error() -> None:
    env = gymnasium.make("MiniGrid-DoorKey-8x8-v0", disable_env_checker=True)
    with pytest.raises(MinigridWorldError, match="more than 1,000 states"):
        build_world(reset_layout(env, 0), max_states=1000)


def test_wrapped_envs_are_read_through_their_wrappers() -> None:
    from minigrid.wrappers import ImgObsWrapper

    env = ImgObsWrapper(gymnasium.make("MiniGrid-LavaGapS5-v0"))
    env.reset(seed=0)
    world = build_world(read_layout(env))
    assert world.state_of(env) == int(world.start[0])
    assert isinstance(base_env(env), MiniGridEnv)
