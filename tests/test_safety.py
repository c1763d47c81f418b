"""Safety tables against the brute-force reference, and the invariants docs/design.md promises."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from shieldlang.errors import SpecError
from shieldlang.lang import syntax as ast
from shieldlang.synthesis.safety import compile_safety, consequence, winning_consequence
from shieldlang.worlds.graph import PredecessorIndex, winning_region
from shieldlang.worlds.grid import grid_world_model
from shieldlang.worlds.model import WorldModel
from tests import reference as ref
from tests.reference import grid_from_rows, make_spec, strategies
from tests.strategies import safety_mdps

GRIDS, SAFETY_RULES, _ = strategies()
LOOKAHEAD = st.sampled_from([None, 1])


def compiled(grid, rules, lookahead=None):  # type: ignore[no-untyped-def]
    spec = make_spec(grid, rules, lookahead)
    world = grid_world_model(spec.world)
    return world, compile_safety(world, rules, lookahead, regions=frozenset({"zone"}))


@given(GRIDS, SAFETY_RULES, LOOKAHEAD)
def test_matches_reference(grid, rules, lookahead) -> None:  # type: ignore[no-untyped-def]
    world, got = compiled(grid, rules, lookahead)
    want = ref.safety(ref.grid_world(grid), rules, lookahead)
    assert got.safe.tolist() == want.safe
    assert got.winning.tolist() == want.winning
    assert got.violation.tolist() == want.violation
    assert got.violation_state.tolist() == want.violation_state
    assert got.forced_in is not None and got.forced_in.tolist() == want.forced_in
    assert set(np.flatnonzero(got.bad).tolist()) == want.bad
    assert got.safe.dtype == bool and got.violation.dtype == np.int16 and got.violation_state.dtype == np.int32


@given(GRIDS, SAFETY_RULES)
def test_winning_region_invariants(grid, rules) -> None:  # type: ignore[no-untyped-def]
    world, got = compiled(grid, rules)
    succ = world.next_state[:, :, 0]
    for s in np.flatnonzero(got.winning):
        # every safe action of a winning state stays in W ...
        assert got.winning[succ[s, got.safe[s]]].all()
        # ... and every action that stays in W and is not forbidden is safe (maximal permissiveness)
        stays = got.winning[succ[s]] & ~got.forbidden[s]
        assert (got.safe[s] == stays).all()
        # a non-terminal winning state always has a way to stay
        assert world.terminal[s] or got.safe[s].any()
    assert not (got.winning & got.bad).any()
    # safe pairs explain nothing; unsafe pairs always name a rule or -2
    assert (got.violation[got.safe] == -1).all()
    assert (got.violation[~got.safe] != -1).all()
    assert ((got.violation == -2) <= got.winning[:, None]).all()


@given(GRIDS, SAFETY_RULES)
def test_lookahead_one_forbids_no_more_than_the_full_shield(grid, rules) -> None:  # type: ignore[no-untyped-def]
    _, full = compiled(grid, rules)
    _, one = compiled(grid, rules, 1)
    assert (full.safe <= one.safe).all()
    assert (one.safe == full.one_step_safe).all()
    assert (one.winning == ~full.bad).all()
    assert (full.winning <= one.winning).all()


@given(GRIDS, SAFETY_RULES, SAFETY_RULES)
def test_adding_rules_never_adds_a_safe_action(grid, rules, more) -> None:  # type: ignore[no-untyped-def]
    _, before = compiled(grid, rules)
    _, after = compiled(grid, rules + more)
    assert (after.winning <= before.winning).all()
    assert (after.one_step_safe <= before.one_step_safe).all()
    # Where the stricter shield still guarantees safety, it allows a subset. (A state that drops
    # out of the winning region falls back to its one-step safe actions, docs/design.md, which may
    # include moves the full shield forbade before.)
    assert (after.safe[after.winning] <= before.safe[after.winning]).all()


def test_paper_map() -> None:
    grid = grid_from_rows([".....G", "..##..", "..#...", "....#.", "S....."])
    rules = (ast.NeverEnter("obstacle"), ast.NeverLeaveGrid())
    world, got = compiled(grid, rules)
    s = grid.state((2, 1))
    assert got.safe[s].tolist() == [True, False, True, True]  # right would enter (2, 2)
    assert got.violation[s, 1] == 0 and got.violation_state[s, 1] == grid.state((2, 2))
    corner = grid.state((4, 0))
    assert got.violation[corner, 2] == 1 and got.violation_state[corner, 2] == corner
    assert got.consequences == ("enter an obstacle at {cell}", "leave the grid")


def test_trap_leaves_the_winning_region() -> None:
    rules = (ast.NeverEnter("obstacle"), ast.NeverLeaveGrid(), ast.NeverGo(ast.Direction.RIGHT, "kitchen"))
    # The kitchen (0, 0) has no allowed move at all, so it is lost; (0, 1) keeps its way right.
    grid = grid_from_rows(["K.S..", "###.."], {"K": "kitchen"})
    _, got = compiled(grid, rules)
    assert not got.winning[grid.state((0, 0))]
    s = grid.state((0, 1))
    assert got.winning[s]
    assert got.safe[s].tolist() == [False, True, False, False]
    assert got.violation[s, 3] == -2 and got.violation_state[s, 3] == grid.state((0, 0))
    assert got.winning_consequence == "lead to a place where an obstacle can no longer be avoided"
    # Only rightwards moves are allowed in a dead-end row: all of it is lost, and outside W
    # the one-step safe moves stay allowed (no -2 there).
    end = grid_from_rows(["S..", "###"])
    _, got = compiled(end, (*rules[:2], ast.NeverGo(ast.Direction.LEFT, "free")))
    assert not got.winning[:3].any()
    assert got.safe[0].tolist() == [False, True, False, False]
    assert (got.violation != -2).all()


def test_deep_corridor_cascade() -> None:
    n = 2000
    grid = grid_from_rows(["S" + "." * (n - 1), "#" * n])
    rules = (ast.NeverEnter("obstacle"), ast.NeverLeaveGrid(), ast.NeverGo(ast.Direction.LEFT, "free"))
    _, got = compiled(grid, rules)
    assert not got.winning[:n].any()
    assert got.safe[: n - 1, 1].all()  # outside W: the one-step safe move right stays allowed
    assert (got.violation[: n - 1, 1] == -1).all()


# ---------------------------------------------------------------- any world (random MDPs)


def plain(world: WorldModel) -> ref.RefWorld:
    n, n_actions, k = world.next_state.shape
    succ = []
    for s in range(n):
        row = []
        for a in range(n_actions):
            outs = []
            for j in range(k):
                if world.probability[s, a, j] > 0:
                    tags = frozenset(name for name, m in world.transition_labels.items() if m[s, a, j])
                    outs.append((int(world.next_state[s, a, j]), float(world.probability[s, a, j]), tags))
            row.append(outs)
        succ.append(row)
    labels = {name: set(np.flatnonzero(m).tolist()) for name, m in world.state_labels.items()}
    bump = np.zeros((n, n_actions), dtype=bool) if world.bump is None else np.asarray(world.bump)
    return ref.RefWorld(n, n_actions, succ, world.terminal.tolist(), bump.tolist(), labels, [0])


MDP_RULES = st.lists(
    st.one_of(
        st.builds(ast.NeverEnter, st.sampled_from(("hole", "zone"))),
        st.builds(ast.NeverTake, st.just("cliff")),
        st.builds(ast.NeverGo, st.just(ast.Direction.UP), st.sampled_from(("hole", "zone"))),
        st.builds(ast.NeverComeWithin, st.integers(0, 2), st.just("hole")),
    ),
    max_size=4,
).map(tuple)


@given(safety_mdps(), MDP_RULES, LOOKAHEAD)
def test_any_world_matches_reference(world, rules, lookahead) -> None:  # type: ignore[no-untyped-def]
    got = compile_safety(world, rules, lookahead)
    want = ref.safety(plain(world), rules, lookahead)
    assert got.safe.tolist() == want.safe
    assert got.winning.tolist() == want.winning
    assert got.violation.tolist() == want.violation
    assert got.violation_state.tolist() == want.violation_state
    assert got.forced_in is not None and got.forced_in.tolist() == want.forced_in


@given(safety_mdps())
def test_predecessor_index_lists_every_slot(world) -> None:  # type: ignore[no-untyped-def]
    mask = world.probability > 0
    index = PredecessorIndex.build(world.next_state, mask)
    n, n_actions, k = world.next_state.shape
    for t in range(n):
        want = sorted(
            s * n_actions + a
            for s in range(n)
            for a in range(n_actions)
            for j in range(k)
            if mask[s, a, j] and world.next_state[s, a, j] == t and s != t
        )
        assert sorted(index.pairs_into(np.array([t])).tolist()) == want


def test_winning_region_of_a_long_chain_is_linear_and_exact() -> None:
    # A chain s -> s + 1 whose end is bad: every state falls, one frontier at a time.
    n = 5000
    next_state = np.minimum(np.arange(n) + 1, n - 1).astype(np.int32)[:, None, None]
    bad = np.zeros(n, dtype=bool)
    bad[-1] = True
    w = winning_region(next_state, np.ones((n, 1, 1), bool), np.zeros(n, bool), bad, np.zeros((n, 1), bool))
    assert not w.any()


def test_consequence_phrases() -> None:
    regions = frozenset({"kitchen"})
    assert consequence(ast.NeverEnter("obstacle"), regions) == "enter an obstacle at {cell}"
    assert consequence(ast.NeverLeaveGrid(), regions) == "leave the grid"
    assert consequence(ast.NeverComeWithin(1, "human"), regions) == "come within 1 of a human at {cell}"
    assert consequence(ast.NeverGo(ast.Direction.UP, "kitchen"), regions) == "go up in the kitchen"
    assert consequence(ast.NeverEnter("hole", 0.1)) == "risk entering a hole with probability above 0.1"
    assert consequence(ast.NeverTake("cliff")) == "risk a cliff transition at {cell}"
    assert consequence(ast.NeverTake("illegal")) == "risk an illegal transition at {cell}"
    rules = (ast.NeverEnter("obstacle"), ast.NeverComeWithin(1, "human"), ast.NeverLeaveGrid())
    assert winning_consequence(rules) == "lead to a place where an obstacle or a human can no longer be avoided"
    assert "breaking a safety rule" in winning_consequence((ast.NeverLeaveGrid(),))


def test_unknown_label_and_direction_are_spec_errors() -> None:
    grid = grid_from_rows(["S.G"])
    world = grid_world_model(make_spec(grid).world)
    with pytest.raises(SpecError, match="not a label"):
        compile_safety(world, (ast.NeverEnter("lava"),))
    with pytest.raises(SpecError, match="not a transition label"):
        compile_safety(world, (ast.NeverTake("cliff"),))


# ---------------------------------------------------------------- probabilistic rules


def test_probabilistic_rule_on_a_deterministic_grid_is_the_qualitative_one() -> None:
    grid = grid_from_rows(["S..", ".#.", "..G"])
    world = grid_world_model(make_spec(grid).world)
    qualitative = compile_safety(world, (ast.NeverEnter("obstacle"), ast.NeverLeaveGrid()))
    probabilistic = compile_safety(world, (ast.NeverEnter("obstacle", 0.5), ast.NeverLeaveGrid()))
    assert (probabilistic.safe == qualitative.safe).all()
    assert (probabilistic.winning == qualitative.winning).all()
    assert probabilistic.violation[grid.state((0, 1)), 2] == 0
    assert 0 in probabilistic.pmin


@given(safety_mdps(), st.sampled_from([0.0, 0.2, 0.5, 1.0]))
def test_probabilistic_rules_only_narrow_the_qualitative_shield(world, threshold) -> None:  # type: ignore[no-untyped-def]
    base = (ast.NeverTake("cliff"),)
    qualitative = compile_safety(world, base)
    got = compile_safety(world, (*base, ast.NeverEnter("hole", threshold)))
    had = qualitative.safe.any(axis=1) & ~(world.terminal & world.state_labels["hole"])
    # Never a pair the qualitative shield forbids; never an emptied state that had a safe action
    # (except a terminal hole: entered already, nothing is safe there, as under `never enter`).
    assert (got.safe <= qualitative.safe).all()
    assert (got.safe.any(axis=1) == had).all()
    assert (got.winning <= qualitative.winning).all()
    assert (got.violation[got.safe] == -1).all()
    assert (got.violation[~got.safe] != -1).all()
