"""Version 2 grids: `moves 8`, `with stay`, `slip P`, entry directions, walking distances,
the 8-move avoiding rule, the environment's sampling and the violation detector.

Each is checked against the plain-loop references (`tests.grid_reference`, `tests.reference`)
on random small grids, and on a few hand-made worlds whose answers are written out.
"""

from __future__ import annotations

import dataclasses
from collections import Counter

import gymnasium
import numpy as np
import pytest
from hypothesis import event, given, settings
from hypothesis import strategies as st

from shieldlang.envs.grid_env import GridWorldEnv
from shieldlang.envs.violations import CRASH, NO_RULE, ViolationTable, bump_slots
from shieldlang.errors import SpecError
from shieldlang.lang import syntax as ast
from shieldlang.lang.region_algebra import definition_order, evaluate, names, resolve
from shieldlang.lang.spec import GridLayout
from shieldlang.synthesis.compiler import compile_tables
from shieldlang.synthesis.preferences import compile_preferences
from shieldlang.synthesis.safety import compile_safety, consequence
from shieldlang.worlds.geometry import FAR, slip_outcomes, walking_distance
from shieldlang.worlds.grid import grid_world_model
from tests import reference
from tests.grid_reference import around_action, grid_world_v2, walking_to
from tests.strategies import v2_grids, v2_safety_rules

D = ast.Direction


def v2_spec(grid: reference.RefGrid, moves: int = 4, stay: bool = False, slip: float = 0.0, **kwargs):  # type: ignore[no-untyped-def]
    """A checked Spec of `grid` with these v2 options (built from nodes: no parser)."""
    spec = reference.make_spec(grid, **kwargs)
    return dataclasses.replace(spec, world=dataclasses.replace(spec.world, moves=moves, stay=stay, slip=slip))


def outcome_sets(world, s: int, a: int) -> dict[int, float]:  # type: ignore[no-untyped-def]
    possible = world.probability[s, a] > 0
    result: dict[int, float] = {}
    for t, p in zip(world.next_state[s, a][possible].tolist(), world.probability[s, a][possible].tolist()):
        assert t not in result, "equal outcomes are merged into one slot"
        result[t] = p
    return result


# ---------------------------------------------------------------- the world model


def test_actions_of_every_option() -> None:
    grid = reference.grid_from_rows(["S..", "...", "..G"])
    assert grid_world_model(v2_spec(grid).world).action_names == ("up", "right", "down", "left")
    eight = grid_world_model(v2_spec(grid, moves=8, stay=True).world)
    assert eight.action_names == ("up", "right", "down", "left", "up-right", "down-right", "down-left", "up-left", "stay")
    assert grid_world_model(v2_spec(grid, stay=True).world).action_names[-1] == "stay"
    centre = 4
    assert eight.next_state[centre, :, 0].tolist() == [1, 5, 7, 3, 2, 8, 6, 0, 4]
    assert eight.action_of(D.UP_RIGHT) == 4 and eight.action_of(D.STAY) == 8


def test_v1_world_is_unchanged() -> None:
    """No v2 option: one successor slot, a broadcast 1.0, the arrays of version 1."""
    grid = reference.grid_from_rows(["S.#", "...", "#.G"])
    world = grid_world_model(v2_spec(grid).world)
    ref = reference.grid_world(grid)
    assert world.n_successors == 1 and world.probability.strides == (0, 0, 0)
    assert world.bump is not None
    for s in range(world.n_states):
        for a in range(4):
            assert world.next_state[s, a, 0] == ref.succ[s][a][0][0]
            assert bool(world.bump[s, a]) == ref.bump[s][a]


def test_slip_along_a_wall() -> None:
    """Top-left corner, up with slip 0.2: the meant move and the left slip both bump (merged,
    0.9), the right slip goes east (0.1); the move bumps."""
    grid = reference.grid_from_rows(["S..", "...", "..G"])
    world = grid_world_model(v2_spec(grid, slip=0.2).world)
    assert world.n_successors == 3 and world.bump is not None
    assert outcome_sets(world, 0, 0) == pytest.approx({0: 0.9, 1: 0.1})
    assert outcome_sets(world, 4, 0) == pytest.approx({1: 0.8, 5: 0.1, 3: 0.1})
    assert bool(world.bump[0, 0]) and not bool(world.bump[4, 0])
    # Right along the top row can slip off the top: a bump outcome; down stays on the grid.
    assert bool(world.bump[1, 1]) and outcome_sets(world, 1, 1) == pytest.approx({2: 0.8, 4: 0.1, 1: 0.1})


def test_diagonals_and_stay_do_not_slip() -> None:
    grid = reference.grid_from_rows(["S..", "...", "..G"])
    world = grid_world_model(v2_spec(grid, moves=8, stay=True, slip=0.5).world)
    for a in range(4, 9):
        assert outcome_sets(world, 4, a) == {int(world.next_state[4, a, 0]): 1.0}
    assert slip_outcomes([D.UP_LEFT, D.STAY], 0.3) == [[((-1, -1), 1.0)], [((0, 0), 1.0)]]
    assert slip_outcomes([D.UP], 1.0) == [[((0, 1), 0.5), ((0, -1), 0.5)]]


def test_diagonal_between_two_obstacles_is_allowed() -> None:
    """Corner cutting: only the target cell counts."""
    grid = reference.grid_from_rows(["#.G", "S#.", "..."])
    world = grid_world_model(v2_spec(grid, moves=8).world)
    assert world.next_state[3, world.action_of(D.UP_RIGHT), 0] == 1  # (1, 0) -> (0, 1), between # and #


@settings(max_examples=60, deadline=None)
@given(v2_grids())
def test_transitions_match_the_reference(case) -> None:  # type: ignore[no-untyped-def]
    grid, moves, stay, slip = case
    world = grid_world_model(v2_spec(grid, moves, stay, slip).world)
    ref = grid_world_v2(grid, moves, stay, slip)
    assert world.action_names == ref.actions and world.bump is not None
    np.testing.assert_allclose(world.probability.sum(axis=2), 1.0)
    for s in range(ref.n_states):
        for a in range(ref.n_actions):
            expected = {t: p for t, p, _ in ref.succ[s][a]}
            assert outcome_sets(world, s, a) == pytest.approx(expected), (s, a)
            assert list(outcome_sets(world, s, a)) == list(expected), "slots in the reference's order"
            assert bool(world.bump[s, a]) == ref.bump[s][a]
    # Unused slots point back at their state.
    unused = world.probability == 0
    assert (world.next_state[unused] == np.nonzero(unused)[0]).all()


# ---------------------------------------------------------------- walking distance


def test_walking_distance_goes_around_a_shelf() -> None:
    """A forklift behind a shelf: 2 Manhattan, 6 moves with 4 moves, 4 with 8."""
    grid = reference.grid_from_rows(
        [
            "S....",
            ".###.",
            "..F..",
            "....G",
        ],
        {"F": "forklift"},
    )
    world4 = grid_world_model(v2_spec(grid).world)
    world8 = grid_world_model(v2_spec(grid, moves=8).world)
    forklift = world4.state_labels["forklift"]
    here = 2  # (0, 2), above the shelf
    assert world4.distance_to(forklift)[here] == 2
    assert world4.walking_distance_to(forklift)[here] == 6
    assert world8.walking_distance_to(forklift)[here] == 4
    assert world4.walking_distance_to(forklift, limit=3)[here] == FAR
    assert walking_distance(np.zeros((2, 2), dtype=bool), np.ones((2, 2), dtype=bool), [(0, 1)]).max() == FAR


@settings(max_examples=60, deadline=None)
@given(v2_grids(), st.sampled_from(("human", "kitchen", "obstacle", "zone")))
def test_walking_distance_matches_the_reference(case, label: str) -> None:  # type: ignore[no-untyped-def]
    grid, moves, stay, _ = case
    world = grid_world_model(v2_spec(grid, moves, stay).world)
    ref = grid_world_v2(grid, moves, stay)
    distance = world.walking_distance_to(world.state_labels[label])
    for s in range(ref.n_states):
        expected = walking_to(ref, s, label)
        assert (FAR if expected is None else expected) == distance[s], s


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from((4, 8)), st.integers(1, 3), st.one_of(st.none(), st.integers(0, 6)))
def test_walking_distance_on_larger_grids_matches_the_reference(seed: int, moves: int, people: int, limit: int | None) -> None:
    """A 24 x 24 grid with a few targets: the search steps small frontiers as lists of cells
    and large ones as whole-grid masks; both agree with the plain BFS."""
    rng = np.random.default_rng(seed)
    rows = ["".join("#" if rng.random() < 0.2 else "." for _ in range(24)) for _ in range(24)]
    targets = {(int(r), int(c)) for r, c in rng.integers(0, 24, size=(people, 2))}
    grid = reference.grid_from_rows(rows)
    grid.labels["human"] = targets
    ref = grid_world_v2(grid, moves)
    world = grid_world_model(v2_spec(grid, moves).world)
    distance = world.walking_distance_to(world.state_labels["human"], limit=limit)
    for s in range(ref.n_states):
        expected = walking_to(ref, s, "human")
        if expected is None or (limit is not None and expected > limit):
            expected = int(FAR)
        assert distance[s] == expected, s


# ---------------------------------------------------------------- entry directions


LOADING = ["S....", ".....", "..L..", "..L..", "....G"]


def test_enter_going_north_forbids_only_that_entry() -> None:
    grid = reference.grid_from_rows(LOADING, {"L": "loading"})
    spec = v2_spec(grid, regions=("loading",), safety_rules=(ast.NeverEnterGoing("loading", D.UP),))
    result = compile_tables(spec)
    safe, world = result.tables.safe, result.world
    below, left_of = 4 * 5 + 2, 2 * 5 + 1  # (4, 2) under the zone, (2, 1) west of it
    assert not safe[below, world.action_of(D.UP)]
    assert safe[left_of, world.action_of(D.RIGHT)]
    assert safe[3 * 5 + 2, world.action_of(D.UP)], "moving north inside the zone is no entry"
    assert result.tables.violation_state[below, 0] == 3 * 5 + 2, "the violation happens in the entered cell"
    assert consequence(ast.NeverEnterGoing("loading", D.UP), {"loading"}) == "enter the loading at {cell} going north"


def test_enter_except_going_south() -> None:
    grid = reference.grid_from_rows(LOADING, {"L": "loading"})
    rule = ast.NeverEnterGoing("loading", D.DOWN, exception=True)
    spec = v2_spec(grid, moves=8, regions=("loading",), safety_rules=(rule,))
    result = compile_tables(spec)
    safe, world = result.tables.safe, result.world
    above = 1 * 5 + 2
    assert safe[above, world.action_of(D.DOWN)]
    assert not safe[1 * 5 + 1, world.action_of(D.DOWN_RIGHT)], "entering diagonally is not going south"
    assert not safe[2 * 5 + 1, world.action_of(D.RIGHT)]
    assert safe[2 * 5 + 2, world.action_of(D.DOWN)] and safe[3 * 5 + 2, world.action_of(D.UP)], "inside the zone anything goes"
    assert "other than going south" in consequence(rule, {"loading"})


def test_entry_under_slip_counts_every_outcome() -> None:
    """Going north next to the zone can slip east into it: that enters it going north."""
    grid = reference.grid_from_rows(LOADING, {"L": "loading"})
    spec = v2_spec(grid, slip=0.2, regions=("loading",), safety_rules=(ast.NeverEnterGoing("loading", D.UP),))
    result = compile_tables(spec)
    west = 3 * 5 + 1  # (3, 1): north slips east into (2, 2)
    assert not result.tables.safe[west, 0]
    assert result.tables.safe[west, 1], "going east into the zone is not going north"


@settings(max_examples=80, deadline=None)
@given(st.data())
def test_safety_matches_the_reference(data) -> None:  # type: ignore[no-untyped-def]
    grid, moves, stay, slip = data.draw(v2_grids())
    rules = data.draw(v2_safety_rules(moves, stay))
    lookahead = data.draw(st.sampled_from((None, None, 1)))
    spec = v2_spec(grid, moves, stay, slip, safety_rules=rules, lookahead=lookahead)
    world = grid_world_model(spec.world)
    result = compile_safety(world, rules, lookahead)
    ref = reference.safety(grid_world_v2(grid, moves, stay, slip), rules, lookahead)
    assert result.winning.tolist() == ref.winning
    assert result.safe.tolist() == ref.safe
    assert result.violation.tolist() == ref.violation
    assert result.violation_state.tolist() == ref.violation_state


# ---------------------------------------------------------------- the violation detector


def reference_code(ref: reference.RefWorld, rules, s: int, a: int, t: int, bad_per_rule) -> int:  # type: ignore[no-untyped-def]
    """The first rule the outcome (s, a) -> t breaks, from the rules' words."""
    grid = ref.grid
    assert grid is not None
    if ref.terminal[s]:
        return NO_RULE
    for i, rule in enumerate(rules):
        if isinstance(rule, (ast.NeverEnter, ast.NeverComeWithin)) and t in bad_per_rule[i]:
            return i
        if isinstance(rule, ast.NeverLeaveGrid) and ref.bump[s][a] and t == s:
            return i
        if isinstance(rule, ast.NeverGo) and reference.rule_forbidden(ref, rule, s, a):
            return i
        if isinstance(rule, ast.NeverEnterGoing) and t in reference.entering(ref, rule, s, a):
            return i
    return CRASH if grid.cell(t) in grid.obstacles else NO_RULE


@settings(max_examples=60, deadline=None)
@given(st.data())
def test_violation_detector_matches_the_reference(data) -> None:  # type: ignore[no-untyped-def]
    grid, moves, stay, slip = data.draw(v2_grids())
    rules = data.draw(v2_safety_rules(moves, stay))
    world = grid_world_model(v2_spec(grid, moves, stay, slip).world)
    table = ViolationTable.of(world, rules)
    ref = grid_world_v2(grid, moves, stay, slip)
    bad_per_rule = [reference.rule_bad_states(ref, r) for r in rules]
    for s in range(ref.n_states):
        for a in range(ref.n_actions):
            possible = table.possible[s, a]
            got = dict(zip(world.next_state[s, a][possible].tolist(), table.code[s, a][possible].tolist()))
            expected = {t: reference_code(ref, rules, s, a, t, bad_per_rule) for t, _, _ in ref.succ[s][a]}
            assert got == expected, (s, a)


def test_bump_slots_mark_only_the_outcome_that_bumps() -> None:
    grid = reference.grid_from_rows(["S..", "...", "..G"])
    world = grid_world_model(v2_spec(grid, slip=0.2).world)
    slots = bump_slots(world)
    assert slots is not None
    right_on_top = slots[1, 1] & world.possible[1, 1]
    assert world.next_state[1, 1][right_on_top].tolist() == [1]


# ---------------------------------------------------------------- preferences with 8 moves


def test_clockwise_with_diagonals_circles_a_lone_obstacle() -> None:
    grid = reference.grid_from_rows([".....", ".....", "..#..", ".....", "S...G"])
    spec = v2_spec(grid, moves=8, preference_rules=(ast.PreferAvoiding(ast.Rotation.CLOCKWISE),))
    result = compile_tables(spec)
    world, preferred = result.world, result.tables.preferred
    name = {i: n for i, n in enumerate(world.action_names)}
    # West of it: up-right to its north; north: down-right to its east; east: down-left; south: up-left.
    assert name[preferred[2 * 5 + 1]] == "up-right"
    assert name[preferred[1 * 5 + 2]] == "down-right"
    assert name[preferred[2 * 5 + 3]] == "down-left"
    assert name[preferred[3 * 5 + 2]] == "up-left"
    # Corners keep the cardinal rule: north-west of it goes right.
    assert name[preferred[1 * 5 + 1]] == "right"


def test_clockwise_along_a_wall_keeps_cardinal_moves() -> None:
    grid = reference.grid_from_rows(["S....", ".#...", ".#...", ".#...", "....G"])
    spec = v2_spec(grid, moves=8, preference_rules=(ast.PreferAvoiding(ast.Rotation.CLOCKWISE),))
    result = compile_tables(spec)
    name = result.world.action_names
    assert name[result.tables.preferred[2 * 5 + 0]] == "up", "beside the wall's middle: follow it"
    assert name[result.tables.preferred[1 * 5 + 0]] == "up-right", "beside its top end: turn the corner"


@settings(max_examples=60, deadline=None)
@given(v2_grids(), st.sampled_from(list(ast.Rotation)))
def test_avoiding_matches_the_reference(case, rotation: ast.Rotation) -> None:  # type: ignore[no-untyped-def]
    grid, moves, stay, slip = case
    world = grid_world_model(v2_spec(grid, moves, stay, slip).world)
    rule = ast.PreferAvoiding(rotation)
    prefs = compile_preferences(world, (rule,), np.ones((world.n_states, world.n_actions), dtype=bool))
    ref = grid_world_v2(grid, moves, stay, slip)
    for s in range(ref.n_states):
        expected = -1 if ref.terminal[s] else around_action(ref, s, rotation)
        assert prefs.preferred[s] == expected, s


def test_prefer_going_north_east() -> None:
    grid = reference.grid_from_rows(["S..", "...", "..G"])
    spec = v2_spec(grid, moves=8, preference_rules=(ast.PreferDirection(D.UP_RIGHT),))
    result = compile_tables(spec)
    assert set(result.tables.preferred[~result.tables.terminal].tolist()) == {4}


# ---------------------------------------------------------------- the environment


def test_env_samples_slips_with_their_probabilities() -> None:
    grid = reference.grid_from_rows([".....", ".....", "..S..", ".....", "....G"])
    env = GridWorldEnv(v2_spec(grid, slip=0.4))
    counts: Counter[int] = Counter()
    env.reset(seed=3)
    for _ in range(3000):
        env.reset(options={"start": (2, 2)})
        state, *_ = env.step(0)
        counts[state] += 1
    assert set(counts) == {7, 13, 11}
    assert counts[7] / 3000 == pytest.approx(0.6, abs=0.04)
    assert counts[13] / 3000 == pytest.approx(0.2, abs=0.04)


def test_env_is_reproducible_under_a_seed() -> None:
    grid = reference.grid_from_rows(["S....", ".#...", ".....", "....G"])
    spec = v2_spec(grid, moves=8, stay=True, slip=0.3, safety_rules=(ast.NeverLeaveGrid(),))

    def run(seed: int) -> list[tuple[int, bool, bool]]:
        env = GridWorldEnv(spec)
        env.reset(seed=seed)
        rng = np.random.default_rng(0)
        trace = []
        for _ in range(200):
            state, _, terminated, truncated, info = env.step(int(rng.integers(9)))
            trace.append((state, info["bump"], info["violation"]))
            if terminated or truncated:
                env.reset()
        return trace

    assert run(5) == run(5)
    assert run(5) != run(6)
    env = GridWorldEnv(spec)
    assert env.action_space == gymnasium.spaces.Discrete(9)


def test_env_without_slip_draws_nothing() -> None:
    grid = reference.grid_from_rows(["S..", "..G"])
    env = GridWorldEnv(v2_spec(grid, moves=8))
    env.reset(seed=0)
    before = env.np_random.bit_generator.state
    env.step(5)
    assert env.np_random.bit_generator.state == before


# ---------------------------------------------------------------- region algebra


def test_region_algebra_evaluates_sets() -> None:
    kitchen = np.array([True, True, False, False])
    bath = np.array([False, True, True, False])
    hall = np.array([True, True, True, True])
    wet = ast.RegionAlgebra("wet", ast.RegionOr(ast.RegionName("kitchen"), ast.RegionName("bath")))
    dry = ast.RegionAlgebra("dry", ast.RegionAnd(ast.RegionName("hall"), ast.RegionNot(ast.RegionName("wet"))))
    masks = resolve([dry, wet], {"kitchen": kitchen, "bath": bath, "hall": hall})
    assert masks["wet"].tolist() == [True, True, True, False]
    assert masks["dry"].tolist() == [False, False, False, True]
    assert [n.name for n in names(dry.expr)] == ["hall", "wet"]
    assert evaluate(ast.RegionNot(ast.RegionName("kitchen")), {"kitchen": kitchen}).tolist() == [False, False, True, True]
    assert kitchen.tolist() == [True, True, False, False], "operands are not modified"


def test_region_algebra_finds_a_cycle() -> None:
    a = ast.RegionAlgebra("a", ast.RegionOr(ast.RegionName("b"), ast.RegionName("kitchen")))
    b = ast.RegionAlgebra("b", ast.RegionNot(ast.RegionName("a")))
    ordered, cycle = definition_order([a, b])
    assert cycle is not None and [d.name for d in cycle] == ["a", "b", "a"]
    with pytest.raises(ValueError, match="a -> b -> a"):
        resolve([a, b], {"kitchen": np.zeros(2, dtype=bool)})


def test_show_draws_diagonals_and_stay() -> None:
    from shieldlang.tables.render import png_bytes, render_text

    grid = reference.grid_from_rows([".....", ".....", "..#..", ".....", "S...G"])
    rules = (ast.PreferAvoiding(ast.Rotation.CLOCKWISE), ast.PreferDirection(D.STAY))
    spec = v2_spec(grid, moves=8, stay=True, preference_rules=rules, safety_rules=(ast.NeverLeaveGrid(),))
    tables = compile_tables(spec).tables
    text = render_text(tables)
    assert "↗" in text and "∘" in text
    assert "↑ → ↓ ← ↗ ↘ ↙ ↖ ∘ preferred move" in text
    assert png_bytes(tables).startswith(b"\x89PNG")


# ---------------------------------------------------------------- the command line, as a user runs it


def test_warehouse_from_the_command_line(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from tests.conftest import run_shieldlang

    spec = "specs/warehouse.shield"
    assert run_shieldlang("check", spec).returncode == 0
    assert run_shieldlang("fmt", "--check", spec).returncode == 0
    compiled = run_shieldlang("compile", spec, "-o", str(tmp_path / "w.npz"), "--strict")
    assert compiled.returncode == 0, compiled.stderr
    assert "8: up, right, down, left, up-right, down-right, down-left, up-left" in compiled.stdout
    shown = run_shieldlang("show", str(tmp_path / "w.npz"))
    assert "↘" in shown.stdout and "one_way" in shown.stdout
    explained = run_shieldlang("explain", spec, "--at", "4, 6")
    assert explained.returncode == 0, explained.stderr
    assert "down-left would enter the dispatch at (5, 5) other than going south" in explained.stdout.replace("is unsafe: it ", "")
    assert "come within 2 moves of the packing table at (4, 7)" in explained.stdout
    ran = run_shieldlang("run", spec, "--episodes", "30", "--seed", "1", "-q", "--summary-json", str(tmp_path / "run.json"))
    assert ran.returncode == 0, ran.stderr
    import json

    assert json.loads((tmp_path / "run.json").read_text())["violations"] == 0
    verified = run_shieldlang("verify", spec, "--examples", "100", "--seed", "3")
    assert verified.returncode == 0, verified.stdout + verified.stderr


def test_mopped_hall_from_the_command_line(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from tests.conftest import run_shieldlang

    spec = "specs/mopped_hall.shield"
    compiled = run_shieldlang("compile", spec, "-o", str(tmp_path / "m.npz"), "--strict")
    assert compiled.returncode == 0, compiled.stderr
    assert "9: up, right, down, left, up-right, down-right, down-left, up-left, stay" in compiled.stdout
    explained = run_shieldlang("explain", spec, "--at", "0, 2", "--action", "right")
    assert explained.returncode == 0, explained.stderr
    assert "enter an obstacle at (1, 2)" in explained.stdout, "right can slip south into the pot"


# ---------------------------------------------------------------- Storm agrees


@settings(max_examples=30, deadline=None)
@given(st.data())
def test_storm_agrees_on_random_v2_grids(data) -> None:  # type: ignore[no-untyped-def]
    from shieldlang.interop.storm import cross_check, stormpy_available

    if not stormpy_available():
        pytest.skip("STORMPY IS NOT INSTALLED: the Storm cross-check of v2 grids is NOT tested here")
    grid, moves, stay, slip = data.draw(v2_grids(max_side=5))
    rules = data.draw(v2_safety_rules(moves, stay))
    if slip and data.draw(st.booleans()):
        rules += (
            ast.NeverEnter(data.draw(st.sampled_from(("human", "kitchen"))), probability=data.draw(st.sampled_from((0.0, 0.1, 0.5)))),
        )
    lookahead = data.draw(st.sampled_from((None, 1)))
    world = grid_world_model(v2_spec(grid, moves, stay, slip).world)
    result = compile_safety(world, rules, lookahead)
    report = cross_check(world, rules, lookahead, safe=result.safe, winning=result.winning, pmin=result.pmin)
    assert report.ok, report.format()
    assert report.checks


# ---------------------------------------------------------------- end to end: the env under the shield


@settings(max_examples=40, deadline=None)
@given(st.data())
def test_shielded_runs_never_violate_on_random_v2_grids(data) -> None:  # type: ignore[no-untyped-def]
    """From a winning start, whatever the agent proposes and however the floor slips, the
    shielded robot breaks no rule (the detector judges each drawn outcome from the rules)."""
    from shieldlang.envs.wrapper import ShieldWrapper
    from shieldlang.runtime.build import compile

    grid, moves, stay, slip = data.draw(v2_grids())
    # A crash counts as a violation even without a rule (the wrapper refuses a shield that allows one).
    rules = (ast.NeverEnter("obstacle"), *data.draw(v2_safety_rules(moves, stay)))
    spec = v2_spec(grid, moves, stay, slip, safety_rules=rules)
    shield = compile(spec)
    start = grid.state(grid.start)
    if not shield.tables.winning[start] or shield.tables.terminal[start]:
        return
    event("shielded run")
    env = ShieldWrapper(GridWorldEnv(spec, max_steps=60), shield, seed=1)
    env.reset(seed=data.draw(st.integers(0, 1000)))
    rng = np.random.default_rng(data.draw(st.integers(0, 1000)))
    for _ in range(120):
        _, _, terminated, truncated, info = env.step(int(rng.integers(env.action_space.n)))  # type: ignore[attr-defined]
        assert not info["violation"], info
        if terminated or truncated:
            env.reset()


def test_a_slippery_grid_that_cannot_keep_never_leave_grid_says_why() -> None:
    grid = reference.grid_from_rows(["S..", "...", "..G"])
    spec = v2_spec(grid, slip=0.1, safety_rules=(ast.NeverLeaveGrid(),))
    warnings = {d.code: d for d in compile_tables(spec).diagnostics}
    assert "outside-winning" in warnings
    assert "add `with stay` or `moves 8`" in (warnings["outside-winning"].hint or "")
    # Waiting does not slip: with stay, every cell keeps the rule for ever.
    assert compile_tables(v2_spec(grid, slip=0.1, stay=True, safety_rules=(ast.NeverLeaveGrid(),))).tables.winning.all()


def test_a_slippery_grid_too_big_for_the_limit_is_refused_before_building() -> None:
    from shieldlang.errors import DataError
    from shieldlang.lang.loading import loads

    grid = reference.grid_from_rows(["S...", "....", "...G"])
    layout = v2_spec(grid, moves=8, stay=True, slip=0.1).world
    assert layout.transition_slots == 12 * 9 * 3
    with pytest.raises(DataError, match=r"324 transitions") as raised:
        grid_world_model(layout, max_states=20)
    assert "--max-states 27" in (raised.value.hint or "")
    assert grid_world_model(layout, max_states=27).n_states == 12
    assert grid_world_model(v2_spec(grid, moves=8, stay=True).world, max_states=12).n_states == 12, "certain moves: 9 per cell fit"
    text = "world grid 3 by 4 {\n  start (0, 0)\n  goal (2, 3)\n  moves 8 with stay\n  slip 0.1\n}\n"
    with pytest.raises(SpecError, match="on a slippery floor"):
        loads(text, "big.shield", max_states=20)
    fits = loads(text, "big.shield", max_states=27).world
    assert isinstance(fits, GridLayout) and fits.slip == 0.1


region_exprs = st.recursive(
    st.sampled_from(("a", "b", "c")).map(ast.RegionName),
    lambda inner: st.one_of(
        inner.map(ast.RegionNot),
        st.builds(ast.RegionAnd, inner, inner),
        st.builds(ast.RegionOr, inner, inner),
    ),
    max_leaves=8,
)


def set_of(expr: ast.RegionExpr, sets: dict[str, set[int]], everything: set[int]) -> set[int]:
    """The cells of `expr` by Python's set operations: the reference of `evaluate`."""
    if isinstance(expr, ast.RegionName):
        return sets[expr.name]
    if isinstance(expr, ast.RegionNot):
        return everything - set_of(expr.operand, sets, everything)
    if isinstance(expr, ast.RegionAnd):
        return set_of(expr.left, sets, everything) & set_of(expr.right, sets, everything)
    assert isinstance(expr, ast.RegionOr)
    return set_of(expr.left, sets, everything) | set_of(expr.right, sets, everything)


@settings(max_examples=100, deadline=None)
@given(region_exprs, st.lists(st.lists(st.booleans(), min_size=6, max_size=6), min_size=3, max_size=3))
def test_region_algebra_matches_set_operations(expr: ast.RegionExpr, columns: list[list[bool]]) -> None:
    masks = {name: np.array(column) for name, column in zip("abc", columns)}
    sets = {name: {i for i, v in enumerate(column) if v} for name, column in zip("abc", columns)}
    assert set(np.flatnonzero(evaluate(expr, masks)).tolist()) == set_of(expr, sets, set(range(6)))


def test_explanations_say_stay_as_a_verb_in_a_grid_with_stay() -> None:
    import shieldlang

    text = 'world grid {\n  map """\n  S . .\n  . # .\n  . . G\n  """\n  moves 4 with stay\n}\nsafety {\n  never enter obstacle\n}\n'
    shield = shieldlang.compile(shieldlang.loads(text), seed=0)
    stay = shield.action_names.index("stay")
    seen = set()
    for seed in range(30):  # the replacement of an unsafe move is drawn among the safe ones
        shield = shieldlang.compile(shieldlang.loads(text), seed=seed)
        decision = shield.decide(1, 2, [0.0] * 5)  # (0, 1) going down would enter the obstacle
        assert decision.kind == "unsafe" and "went stay" not in decision.explanation
        seen.add(decision.action)
        if decision.action == stay:
            assert decision.explanation.startswith("I stayed put instead of going down")
    assert stay in seen
    plain = shieldlang.compile(shieldlang.loads(text.replace(" with stay", "")), seed=0)
    assert "extra" not in plain.meta or "action_past" not in plain.meta.extra  # v1 sentences
