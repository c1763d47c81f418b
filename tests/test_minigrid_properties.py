"""Properties of MiniGrid world models on random layouts (walls, floor, lava, goals, doors of
every state, keys, balls, boxes with or without a key inside): every transition sampled equals
MiniGrid's own `env.step`, the live env always maps to the state the model predicts along a
random run, and the shield of `never enter lava` never lets a run enter lava."""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

pytest.importorskip("minigrid")

from minigrid.core.grid import Grid  # noqa: E402
from minigrid.core.mission import MissionSpace  # noqa: E402
from minigrid.core.world_object import Ball, Box, Door, Floor, Goal, Key, Lava, Wall  # noqa: E402
from minigrid.minigrid_env import MiniGridEnv  # noqa: E402

from shieldlang.worlds.minigrid import MinigridWorldError, build_world, reset_layout  # noqa: E402
from tests.test_minigrid import _check_every_transition  # noqa: E402

warnings.filterwarnings("ignore", category=UserWarning)

COLORS = ("red", "yellow", "blue")
KINDS = ("empty", "empty", "empty", "wall", "lava", "goal", "floor", "door", "key", "ball", "box")


class Drawn(MiniGridEnv):
    """A MiniGrid env whose layout is given: {(x, y): object spec}, the agent's cell and heading."""

    def __init__(self, size: int, cells: dict[tuple[int, int], tuple[str, str, int]], agent: tuple[int, int], heading: int) -> None:
        self.cells, self.agent, self.heading = cells, agent, heading
        super().__init__(mission_space=MissionSpace(mission_func=lambda: "drawn"), grid_size=size, max_steps=1000)

    def _gen_grid(self, width: int, height: int) -> None:
        self.grid = Grid(width, height)
        self.grid.wall_rect(0, 0, width, height)
        for (x, y), (kind, color, extra) in self.cells.items():
            self.grid.set(x, y, _object(kind, color, extra))
        self.agent_pos, self.agent_dir = self.agent, self.heading


def _object(kind: str, color: str, extra: int) -> Any:
    if kind == "wall":
        return Wall()
    if kind == "lava":
        return Lava()
    if kind == "goal":
        return Goal()
    if kind == "floor":
        return Floor(color)
    if kind == "door":
        return Door(color, is_open=extra == 0, is_locked=extra == 2)
    if kind == "key":
        return Key(color)
    if kind == "ball":
        return Ball(color)
    return Box(color, Key(color) if extra else None)


@st.composite
def layouts(draw: st.DrawFn) -> Drawn:
    size = draw(st.integers(5, 6))
    inside = [(x, y) for y in range(1, size - 1) for x in range(1, size - 1)]
    agent = draw(st.sampled_from(inside))
    cells: dict[tuple[int, int], tuple[str, str, int]] = {}
    movable = 0
    for cell in inside:
        if cell == agent:
            continue
        kind = draw(st.sampled_from(KINDS))
        if kind in ("key", "ball", "box"):
            movable += 1
            if movable > 2:  # two loose objects keep the states few
                kind = "empty"
        if kind != "empty":
            cells[cell] = (kind, draw(st.sampled_from(COLORS)), draw(st.integers(0, 2)))
    return Drawn(size, cells, agent, draw(st.integers(0, 3)))


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(layouts())
def test_random_layouts_step_as_minigrid_does(env: Drawn) -> None:
    try:
        world = build_world(reset_layout(env, 0), max_states=200_000)
    except MinigridWorldError:
        return  # too many states for a quick example: refused, which is the promise
    assert _check_every_transition(env, world, sample=40) > 0


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(layouts(), st.integers(0, 2**16))
def test_a_live_run_stays_on_the_models_states(env: Drawn, seed: int) -> None:
    try:
        world = build_world(reset_layout(env, 0), max_states=200_000)
    except MinigridWorldError:
        return
    rng = np.random.default_rng(seed)
    state = int(world.start[0])
    assert world.state_of(env) == state
    for _ in range(60):
        action = int(rng.integers(7))
        _, _, terminated, _, _ = env.step(action)
        state = int(world.next_state[state, action, 0])
        assert world.state_of(env) == state
        assert bool(terminated) == bool(world.terminal[state])
        if terminated:
            break


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(layouts(), st.integers(0, 2**16))
def test_the_lava_shield_keeps_every_run_out_of_lava(env: Drawn, seed: int) -> None:
    from shieldlang.lang.syntax import NeverEnter
    from shieldlang.synthesis.safety import compile_safety

    try:
        world = build_world(reset_layout(env, 0), max_states=200_000)
    except MinigridWorldError:
        return
    safety = compile_safety(world, (NeverEnter("lava"),), None)
    rng = np.random.default_rng(seed)
    state = int(world.start[0])
    if not safety.winning[state]:
        return  # the start itself is lost (lava all around): nothing to keep
    for _ in range(60):
        allowed = np.flatnonzero(safety.safe[state])
        action = int(rng.choice(allowed))
        env.step(action)
        state = world.state_of(env)
        assert not world.state_labels["lava"][state]
        if world.terminal[state]:
            break
