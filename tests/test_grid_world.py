"""The grid world model against the reference's own move function, and the grid geometry."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from shieldlang.lang.spec import ACTION_NAMES, GridLayout
from shieldlang.lang.syntax import Direction
from shieldlang.worlds.geometry import action_moves, action_of, grid_moves, manhattan_distance
from shieldlang.worlds.grid import grid_world_model
from tests.reference import grid_from_rows, grid_world, make_spec, strategies

GRIDS, _, _ = strategies()


@given(GRIDS)
def test_transitions_match_reference(grid) -> None:  # type: ignore[no-untyped-def]
    spec = make_spec(grid)
    world = grid_world_model(spec.world)
    ref = grid_world(grid)
    assert world.bump is not None
    assert world.next_state.shape == (ref.n_states, 4, 1)
    assert world.next_state.dtype == np.int32
    assert world.shape == (grid.rows, grid.cols)
    assert world.action_names == ACTION_NAMES
    for s in range(ref.n_states):
        assert bool(world.terminal[s]) == ref.terminal[s]
        for a in range(4):
            ((nxt, p, _),) = ref.succ[s][a]
            assert int(world.next_state[s, a, 0]) == nxt
            assert float(world.probability[s, a, 0]) == p
            assert bool(world.bump[s, a]) == ref.bump[s][a]
    for name, states in ref.state_labels.items():
        assert set(np.flatnonzero(world.state_labels[name]).tolist()) == states
    assert world.start.tolist() == ref.start


def test_rewards_step_goal_obstacle_and_labels() -> None:
    grid = grid_from_rows(["S.K", ".#G"], {"K": "kitchen"})
    spec = make_spec(grid)
    layout = spec.world
    assert isinstance(layout, GridLayout)
    layout = GridLayout(
        layout.rows,
        layout.cols,
        layout.start,
        layout.obstacles,
        layout.goals,
        layout.labels,
        {"step": -1.0, "goal": 10.0, "obstacle": -10.0, "kitchen": -2.0},
    )
    world = grid_world_model(layout)
    r = world.reward[:, :, 0]
    # (0, 1) -> right ends in the kitchen, down crashes into the obstacle, up bumps.
    assert r[1, 1] == -3.0
    assert r[1, 2] == -11.0
    assert r[1, 0] == -1.0
    # (0, 2) kitchen -> down reaches the goal.
    assert r[2, 2] == 9.0
    # Terminal states: self-loops worth nothing, no bumps.
    assert world.bump is not None
    for s in (4, 5):
        assert (world.next_state[s, :, 0] == s).all()
        assert (r[s] == 0).all()
        assert not world.bump[s].any()


def test_default_rewards_when_layout_has_none() -> None:
    grid = grid_from_rows(["SG"])
    spec = make_spec(grid)
    layout = spec.world
    assert isinstance(layout, GridLayout)
    bare = GridLayout(layout.rows, layout.cols, layout.start, layout.obstacles, layout.goals, layout.labels, {})
    world = grid_world_model(bare)
    assert world.reward[0, 1, 0] == -1.0 + 10.0


@given(st.integers(1, 9), st.integers(1, 9), st.data())
def test_manhattan_distance_is_exact(rows: int, cols: int, data: st.DataObject) -> None:
    mask = np.array(data.draw(st.lists(st.booleans(), min_size=rows * cols, max_size=rows * cols))).reshape(rows, cols)
    got = manhattan_distance(mask)
    cells = list(zip(*np.nonzero(mask)))
    for r in range(rows):
        for c in range(cols):
            if cells:
                assert got[r, c] == min(abs(r - a) + abs(c - b) for a, b in cells)
            else:
                assert got[r, c] > rows + cols


def test_grid_moves_handles_actions_that_are_not_moves() -> None:
    dest, bump = grid_moves(2, 2, [(-1, 0), None, (1, 1)])
    assert dest[:, 1].tolist() == [0, 1, 2, 3]
    assert not bump[:, 1].any()
    assert dest[:, 2].tolist() == [3, 1, 2, 3]
    assert bump[:, 2].tolist() == [False, True, True, True]


def test_actions_found_by_name() -> None:
    names = ("left", "down", "right", "up")  # FrozenLake's order
    assert action_of(Direction.UP, names) == 3
    assert action_of(Direction.LEFT, names) == 0
    assert action_of(Direction.UP, ("south", "north", "east", "west", "pickup", "dropoff")) == 1
    assert action_of(Direction.UP, ("a", "b")) is None
    assert action_moves(("south", "north", "east", "west", "pickup")) == [(1, 0), (-1, 0), (0, 1), (0, -1), None]
