"""The graph searches every pass shares (`shieldlang.worlds.graph`) and the world model's metric,
against independent references: networkx's shortest paths and plain fixed-point loops."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest
from hypothesis import given, settings

from shieldlang.errors import DataError
from shieldlang.lang.syntax import Direction
from shieldlang.worlds.graph import UNREACHED, PredecessorIndex, backward_levels, backward_reachable, witness_path
from shieldlang.worlds.model import WorldModel
from tests.strategies import worlds


def _reachable_by_loops(nxt: np.ndarray, step: np.ndarray, targets: np.ndarray) -> list[bool]:
    """Plain fixed point: a state reaches the targets if it is one or steps to one that does."""
    n = nxt.shape[0]
    reach = [bool(t) for t in targets]
    changed = True
    while changed:
        changed = False
        for s in range(n):
            if reach[s]:
                continue
            if any(step[s, a, k] and reach[int(nxt[s, a, k])] for a in range(nxt.shape[1]) for k in range(nxt.shape[2])):
                reach[s] = changed = True
    return reach


@settings(max_examples=150, deadline=None)
@given(worlds())
def test_backward_levels_are_networkx_shortest_path_lengths(case: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
    nxt, step, targets = case
    n = nxt.shape[0]
    distance = backward_levels(PredecessorIndex.build(nxt, step), targets, n)
    graph = nx.DiGraph()
    graph.add_nodes_from(range(n))
    s_idx, _, _ = np.nonzero(step)
    graph.add_edges_from(zip(s_idx.tolist(), nxt[step].tolist()))
    for source in range(n):
        lengths = [nx.shortest_path_length(graph, source, int(t)) for t in np.flatnonzero(targets) if nx.has_path(graph, source, int(t))]
        expected = min(lengths) if lengths else None
        assert (None if distance[source] == UNREACHED else int(distance[source])) == expected
        path = witness_path(nxt, step, source, targets)
        if expected is None:
            assert path is None
        else:
            assert path is not None and len(path) == expected + 1
            assert path[0] == source and targets[path[-1]]
            for here, there in zip(path, path[1:]):  # every move is a slot the mask allows
                assert (step[here] & (nxt[here] == there)).any()


@settings(max_examples=150, deadline=None)
@given(worlds())
def test_backward_reachable_is_the_plain_fixed_point(case: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
    nxt, step, targets = case
    assert backward_reachable(nxt, step, targets).tolist() == _reachable_by_loops(nxt, step, targets)


def test_witness_path_refuses_a_large_world() -> None:
    n = 100_001
    nxt = np.arange(n, dtype=np.int32).reshape(n, 1, 1)
    with pytest.raises(DataError, match="small worlds"):
        witness_path(nxt, np.ones((n, 1, 1), bool), 0, np.ones(n, bool))


def _chain(n: int, shape: tuple[int, int] | None = None) -> WorldModel:
    """States 0..n-1 in a row; action 0 steps right (the last stays), action 1 stays."""
    nxt = np.stack([np.minimum(np.arange(n) + 1, n - 1), np.arange(n)], axis=1)[:, :, None].astype(np.int32)
    return WorldModel(
        next_state=nxt,
        probability=np.ones((n, 2, 1)),
        reward=np.zeros((n, 2, 1)),
        terminal=np.zeros(n, bool),
        start=np.array([0]),
        action_names=("right", "stay"),
        shape=shape,
    )


def test_distance_is_manhattan_on_a_grid_and_moves_elsewhere() -> None:
    target = np.zeros(6, bool)
    target[0] = True  # the first state: the others can never move left to it
    line = _chain(6)
    assert line.distance_to(target).tolist() == [0] + [int(UNREACHED)] * 5
    ahead = np.zeros(6, bool)
    ahead[5] = True
    assert line.distance_to(ahead).tolist() == [5, 4, 3, 2, 1, 0]
    grid = _chain(6, shape=(2, 3))  # the same states as a 2 x 3 grid: distance ignores the moves
    assert grid.distance_to(target).tolist() == [0, 1, 2, 1, 2, 3]
    assert grid.moves == ((0, 1), (0, 0)) and grid.has_geometry  # `stay` is the move (0, 0)
    assert not line.has_geometry and line.move_ends() is None
    assert grid.action_of(Direction.RIGHT) == 0 and grid.action_of(Direction.UP) is None


def test_a_hand_built_world_has_no_goal_and_a_plain_kind() -> None:
    world = _chain(3)
    assert world.kind == "world" and not world.goal.any()
    assert world.state_name(2) == "state 2"
