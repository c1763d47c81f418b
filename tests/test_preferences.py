"""Preferred actions against the brute-force reference, and docs/design.md's move tables by hand."""

from __future__ import annotations

import numpy as np
from hypothesis import given

from shieldlang.lang import syntax as ast
from shieldlang.synthesis.preferences import compile_preferences
from shieldlang.synthesis.safety import compile_safety
from shieldlang.worlds.grid import grid_world_model
from shieldlang.worlds.model import WorldModel
from tests import reference as ref
from tests.reference import grid_from_rows, make_spec, strategies

GRIDS, SAFETY_RULES, PREFERENCE_RULES = strategies()
U, R, D, L = 0, 1, 2, 3
CW = ast.PreferAvoiding(ast.Rotation.CLOCKWISE)
ACW = ast.PreferAvoiding(ast.Rotation.ANTICLOCKWISE)


def preferred(rows, rules, safety=(), labels=None):  # type: ignore[no-untyped-def]
    grid = grid_from_rows(rows, labels)
    world = grid_world_model(make_spec(grid).world)
    safe = compile_safety(world, safety).safe
    result = compile_preferences(world, rules, safe)
    return grid, result


@given(GRIDS, SAFETY_RULES, PREFERENCE_RULES)
def test_matches_reference(grid, safety, rules) -> None:  # type: ignore[no-untyped-def]
    world = grid_world_model(make_spec(grid).world)
    want_safety = ref.safety(ref.grid_world(grid), safety, None)
    got = compile_preferences(world, rules, np.array(want_safety.safe, dtype=bool).reshape(world.n_states, 4))
    want_preferred, want_rule = ref.preferences(ref.grid_world(grid), rules, want_safety.safe)
    assert got.preferred.tolist() == want_preferred
    assert got.preference_rule.tolist() == want_rule
    assert got.preferred.dtype == np.int16 and got.preference_rule.dtype == np.int16
    # the rule that decided a state is the first that yields there
    for i, yields in enumerate(got.yields):
        decided = got.preference_rule == i
        assert (decided <= yields).all()
        earlier = np.zeros_like(yields)
        for j in range(i):
            earlier |= got.yields[j]
        assert (decided == (yields & ~earlier)).all()


def test_clockwise_and_anticlockwise_around_one_obstacle() -> None:
    rows = [".....", ".....", "..#..", ".....", "....G"]
    grid, cw = preferred(rows, (CW,))
    _, acw = preferred(rows, (ACW,))
    around = {
        (2, 1): (U, D),  # west of o
        (1, 2): (R, L),  # north
        (2, 3): (D, U),  # east
        (3, 2): (L, R),  # south
        (1, 1): (R, D),  # north-west
        (1, 3): (D, L),  # north-east
        (3, 3): (L, U),  # south-east
        (3, 1): (U, R),  # south-west
    }
    for cell, (clockwise, anticlockwise) in around.items():
        s = grid.state(cell)
        assert cw.preferred[s] == clockwise, cell
        assert acw.preferred[s] == anticlockwise, cell
    # Not next to the obstacle: nothing; on the obstacle and the goal: -1.
    assert cw.preferred[grid.state((0, 0))] == -1
    assert cw.preferred[grid.state((2, 2))] == -1 and cw.preferred[grid.state((4, 4))] == -1


def test_first_obstacle_in_neighbour_order_wins() -> None:
    # (1, 1) has obstacles to the N and to the E; N comes first: south of it -> left.
    grid, cw = preferred([".#.", "..#", "..G"], (CW,))
    assert cw.preferred[grid.state((1, 1))] == L
    # Only the E one: west of it -> up. Only the diagonal SE one: north-west of it -> right.
    grid, cw = preferred(["...", "..#", "..G"], (CW,))
    assert cw.preferred[grid.state((1, 1))] == U
    grid, cw = preferred(["...", "...", "..#", "G.."], (CW,))
    assert cw.preferred[grid.state((1, 1))] == R


def test_direction_scope_and_order() -> None:
    rows = ["S.K", "..K", "..G"]
    rules = (ast.PreferDirection(ast.Direction.UP, "kitchen"), ast.PreferDirection(ast.Direction.DOWN))
    grid, got = preferred(rows, rules, labels={"K": "kitchen"})
    assert got.preferred[grid.state((0, 2))] == U and got.preference_rule[grid.state((0, 2))] == 0
    assert got.preferred[grid.state((0, 0))] == D and got.preference_rule[grid.state((0, 0))] == 1
    assert got.preferred[grid.state((2, 2))] == -1 and got.preference_rule[grid.state((2, 2))] == -1


def test_towards_goal_uses_only_safe_moves() -> None:
    rows = ["S.#G", "...."]
    safety = (ast.NeverEnter("obstacle"), ast.NeverLeaveGrid())
    grid, got = preferred(rows, (ast.PreferTowardsGoal(),), safety)
    assert got.preferred[grid.state((0, 1))] == D  # right would crash; the safe way goes below
    assert got.preferred[grid.state((1, 3))] == U
    assert got.preferred[grid.state((0, 0))] == R  # tie (right / down both 4 away): lower index
    walled = ["S#G"]
    grid, got = preferred(walled, (ast.PreferTowardsGoal(),), safety)
    assert got.preferred[0] == -1


def test_staying_away_needs_a_strictly_farther_move() -> None:
    rows = ["H....", ".....", "....."]
    grid, got = preferred(rows, (ast.PreferAwayFrom("human"),), labels={"H": "human"})
    assert got.preferred[grid.state((0, 1))] == R  # right and down both reach 2: lower index
    assert got.preferred[grid.state((2, 4))] == -1  # the far corner: every move is nearer or bumps
    assert got.preferred[grid.state((1, 4))] == D


def test_named_actions_of_another_world() -> None:
    # FrozenLake's action order: left, down, right, up. `prefer going north` is action 3.
    grid = grid_from_rows(["S.", ".G"])
    base = grid_world_model(make_spec(grid).world)
    order = [3, 2, 1, 0]  # new index -> old index: left, down, right, up
    world = WorldModel(
        next_state=base.next_state[:, order],
        probability=np.ones((4, 4, 1)),
        reward=base.reward[:, order],
        terminal=base.terminal,
        start=base.start,
        action_names=("left", "down", "right", "up"),
        state_labels=base.state_labels,
        bump=np.asarray(base.bump)[:, order],
        shape=base.shape,
    )
    safe = np.ones((4, 4), dtype=bool)
    got = compile_preferences(world, (ast.PreferDirection(ast.Direction.UP),), safe)
    assert got.preferred[0] == 3
    away = compile_preferences(world, (CW, ast.PreferAwayFrom("goal")), safe)
    assert away.preferred[1] == 0  # (0, 1): left ends farther from the goal at (1, 1)
    assert away.preferred[0] == -1  # (0, 0): no move ends farther


def test_towards_a_label_never_prefers_a_move_that_only_stays_put() -> None:
    """With `stay`, diagonals bumping the edge and slips, the first move of a path to the
    charger is one that can get nearer: never `stay`, never a bump (found on a slippery
    8-move corner, where the stay-put `up-right` won on the average distance)."""
    import shieldlang
    from shieldlang.synthesis.compiler import compile_tables

    text = (
        'world grid {\n  map """\n  S . . . .\n  . # # . .\n  . . . . G\n  """\n  moves 8 with stay\n  slip 0.1\n'
        "  region charger cells (0, 4)\n}\nsafety {\n  never enter obstacle\n}\n"
        "preferences {\n  prefer going towards charger\n}\n"
    )
    result = compile_tables(shieldlang.loads(text))
    world, preferred = result.world, result.tables.preferred
    for state in range(world.n_states):
        action = int(preferred[state])
        if action < 0:
            continue
        outcomes = world.next_state[state, action][world.probability[state, action] > 0]
        assert set(outcomes.tolist()) != {state}, (world.state_name(state), world.action_names[action])
