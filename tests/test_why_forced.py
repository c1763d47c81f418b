"""`forced_in` and the witness moves against their definition (docs/design.md v2), on random
graphs dense enough in forbidden moves that long forcing chains are common."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings

from shieldlang.worlds.graph import forcing_levels, winning_region
from tests.strategies import games


def chain(n: int) -> tuple[np.ndarray, ...]:
    """A one-way corridor: state i moves to i + 1, the last state's only move is forbidden."""
    next_state = np.minimum(np.arange(n) + 1, n - 1).astype(np.int32)[:, None, None]
    forbidden = np.zeros((n, 1), dtype=bool)
    forbidden[n - 1] = True
    return next_state, np.ones((n, 1, 1), dtype=bool), np.zeros(n, dtype=bool), np.zeros(n, dtype=bool), forbidden


def reference_levels(next_state, possible, terminal, bad, forbidden):  # type: ignore[no-untyped-def]
    """By the definition, with plain loops: 0 on bad states; k + 1 where every action is
    forbidden or can be sent by the world to a state already known to force within k; states
    never decided are the winning region (-1)."""
    n, n_actions, n_succ = next_state.shape
    level = [0 if bad[s] else None for s in range(n)]
    k = 0
    while True:
        known = list(level)
        decided = []
        for s in range(n):
            if known[s] is not None or terminal[s]:
                continue
            if all(
                forbidden[s, a]
                or any(
                    possible[s, a, j] and known[int(next_state[s, a, j])] is not None and known[int(next_state[s, a, j])] <= k
                    for j in range(n_succ)
                )
                for a in range(n_actions)
            ):
                decided.append(s)
        if not decided:
            break
        for s in decided:
            level[s] = k + 1
        k += 1
    return [-1 if v is None else v for v in level]


@settings(max_examples=300)
@given(games())
def test_forced_in_is_the_definition(game) -> None:  # type: ignore[no-untyped-def]
    winning, forced_in = forcing_levels(*game)
    assert forced_in.dtype == np.int32
    assert forced_in.tolist() == reference_levels(*game)
    assert winning.tolist() == (forced_in == -1).tolist()
    assert winning.tolist() == winning_region(*game).tolist()


def test_a_corridor_forces_one_move_per_cell_left() -> None:
    for n in (1, 2, 3, 4, 10, 300):
        _, forced_in = forcing_levels(*chain(n))
        assert forced_in.tolist() == list(range(n, 0, -1))
