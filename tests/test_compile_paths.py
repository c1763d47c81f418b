"""The compiler's fast paths (issue 17) against the plain numpy (or Python) they replace: the
blocked gathers, the forward search with stamps, the peeling of a functional graph with its
mask and index frontiers, the worklist's own pair table, the one-offset grid moves, and the
block-by-block violation tables (blocks made tiny here, so every array spans many)."""

from __future__ import annotations

from collections import deque
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shieldlang.lang.syntax import NeverEnter, NeverTake, SafetyRule
from shieldlang.synthesis import safety
from shieldlang.synthesis.compiler import _on_cycles
from shieldlang.synthesis.safety import compile_safety
from shieldlang.worlds import graph
from shieldlang.worlds.geometry import grid_moves
from shieldlang.worlds.graph import forward_reachable, gather, possible_slots, row_any, safety_game, slots_all, slots_any
from shieldlang.worlds.model import WorldModel


@st.composite
def mdps(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(next_state int32 [S, A, K], probability [S, A, K], a random bool [S] of flags)."""
    n = draw(st.integers(1, 60))
    a = draw(st.integers(1, 4))
    k = draw(st.integers(1, 3))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    next_state = rng.integers(0, n, size=(n, a, k)).astype(np.int32)
    weights = rng.choice([0.0, 1.0, 2.0], size=(n, a, k))
    weights[..., 0] = np.where(weights.sum(-1) == 0, 1.0, weights[..., 0])
    return next_state, weights / weights.sum(-1, keepdims=True), rng.random(n) < 0.3


@contextmanager
def tiny_blocks(size: int) -> Iterator[None]:
    """Blocks of `size` states in the gathers and the violation tables, inside the `with`."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(graph, "BLOCK", size)
        patch.setattr(safety, "BLOCK", size)
        yield


@settings(max_examples=150, deadline=None)
@given(mdps())
def test_blocked_gathers_are_the_plain_expressions(case: Any) -> None:
    with tiny_blocks(3):
        _check_gathers(*case)


def _check_gathers(next_state: np.ndarray, probability: np.ndarray, flags: np.ndarray) -> None:
    possible = probability > 0
    assert np.array_equal(gather(flags, next_state), flags[next_state])
    assert np.array_equal(slots_any(flags, next_state, possible), (possible & flags[next_state]).any(axis=2))
    assert np.array_equal(slots_all(flags, next_state, possible), (~possible | flags[next_state]).all(axis=2))
    certain = possible_slots(np.broadcast_to(np.float64(1.0), next_state.shape))
    assert certain.all() and not any(certain.strides)
    assert np.array_equal(slots_any(flags, next_state, certain), flags[next_state].any(axis=2))
    assert np.array_equal(slots_all(flags, next_state, certain), flags[next_state].all(axis=2))
    assert np.array_equal(possible_slots(probability), possible)
    pairs: np.ndarray = np.asarray(possible.any(axis=2))
    assert np.array_equal(row_any(pairs), np.asarray(pairs).any(axis=1))


def _bfs(next_state: np.ndarray, step: np.ndarray, start: list[int]) -> np.ndarray:
    seen = np.zeros(next_state.shape[0], dtype=bool)
    queue = deque(start)
    seen[start] = True
    while queue:
        s = queue.popleft()
        for t in next_state[s][step[s]].tolist():
            if not seen[t]:
                seen[t] = True
                queue.append(t)
    return seen


@settings(max_examples=150, deadline=None)
@given(mdps(), st.lists(st.integers(0, 59), min_size=1, max_size=4))
def test_forward_search_is_a_plain_bfs(case: Any, starts: list[int]) -> None:
    next_state, probability, flags = case
    n = next_state.shape[0]
    start = [s % n for s in starts]
    step = (probability > 0) & ~flags[:, None, None]
    assert np.array_equal(forward_reachable(next_state, step, np.array(start)), _bfs(next_state, step, start))


def _cycle_nodes(successor: np.ndarray) -> np.ndarray:
    jump = successor.copy()
    for _ in range(int(successor.size).bit_length() + 1):
        jump = jump[jump]
    expected = np.zeros(successor.size, dtype=bool)
    expected[jump] = True  # after n steps every walk is on its cycle
    return expected


@settings(max_examples=100, deadline=None)
@given(st.integers(64, 3000), st.integers(0, 2**32 - 1), st.sampled_from(["random", "chains", "sink"]))
def test_peeling_large_functional_graphs(n: int, seed: int, shape: str) -> None:
    """Large enough that both kinds of frontier occur (a mask above n / 64 nodes, indices below)."""
    rng = np.random.default_rng(seed)
    if shape == "random":
        successor = rng.integers(0, n, n)
    elif shape == "chains":  # long tails into a few small loops: many small frontiers
        successor = np.arange(1, n + 1) % n
        cuts = rng.choice(n, size=max(1, n // 200), replace=False)
        successor[cuts] = rng.integers(0, n, cuts.size)
    else:  # most nodes lead to one sink, as states without a preferred move do
        successor = np.where(rng.random(n) < 0.7, n - 1, rng.integers(0, n, n))
    successor = successor.astype(np.int32 if seed % 2 else np.int64)
    assert np.array_equal(_on_cycles(successor), _cycle_nodes(successor))


@settings(max_examples=150, deadline=None)
@given(mdps())
def test_the_worklists_pair_table_is_the_definition(case: Any) -> None:
    next_state, probability, bad = case
    n, a, _ = next_state.shape
    rng = np.random.default_rng(int(bad.sum()) * 7919 + n)
    possible = probability > 0
    terminal = rng.random(n) < 0.2
    forbidden = rng.random((n, a)) < 0.2
    one_step = ~forbidden & ~(possible & bad[next_state]).any(axis=2)
    winning, forced_in, good = safety_game(next_state, possible, terminal, bad, forbidden, one_step)
    reference, levels = graph.forcing_levels(next_state, possible, terminal, bad, forbidden)
    assert np.array_equal(winning, reference) and np.array_equal(forced_in, levels)
    if good is not None:
        stays = ~forbidden & (~possible | winning[next_state]).all(axis=2)
        assert np.array_equal(good[winning], stays[winning])


@settings(max_examples=100, deadline=None)
@given(mdps(), st.integers(0, 2**32 - 1))
def test_violation_tables_do_not_depend_on_the_blocks(case: Any, seed: int) -> None:
    next_state, probability, hole = case
    n, a, k = next_state.shape
    rng = np.random.default_rng(seed)
    world = WorldModel(
        next_state=next_state,
        probability=probability,
        reward=np.zeros_like(probability),
        terminal=rng.random(n) < 0.2,
        start=np.array([0]),
        action_names=tuple(f"a{i}" for i in range(a)),
        state_labels={"hole": hole, "lava": rng.random(n) < 0.2},
        transition_labels={"slip": rng.random((n, a, k)) < 0.25},
    )
    pool: list[SafetyRule] = [NeverEnter("lava"), NeverTake("slip"), NeverEnter("hole")]
    rules = pool[: int(rng.integers(1, 4))]
    whole = compile_safety(world, rules)
    with tiny_blocks(2):
        blocked = compile_safety(world, rules)
    for name in ("safe", "winning", "violation", "violation_state", "forced_in", "witness_action", "witness_next"):
        assert np.array_equal(getattr(whole, name), getattr(blocked, name)), name


@pytest.mark.parametrize("rows, cols", [(1, 1), (1, 5), (4, 1), (3, 7), (6, 6)])
def test_grid_moves_cell_by_cell(rows: int, cols: int) -> None:
    moves = [(-1, 0), (0, 1), (1, 0), (0, -1), (-1, 1), (1, 1), (1, -1), (-1, -1), None, (0, 0)]
    dest, bump = grid_moves(rows, cols, moves, dtype=np.int32)
    assert dest.dtype == np.int32 and dest.shape == (rows * cols, len(moves))
    for r in range(rows):
        for c in range(cols):
            for a, move in enumerate(moves):
                dr, dc = move or (0, 0)
                inside = 0 <= r + dr < rows and 0 <= c + dc < cols
                assert bump[r * cols + c, a] == (move is not None and not inside)
                assert dest[r * cols + c, a] == ((r + dr) * cols + c + dc if inside else r * cols + c)
