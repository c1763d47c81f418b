"""Worlds with moving agents (issue 14): the joint game against a brute-force solver, the
three kinds of collision, distances judged after the whole step, and the size limit."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings

from shieldlang.envs.grid_env import make_env
from shieldlang.errors import DataError
from shieldlang.lang.loading import load
from shieldlang.lang.spec import AgentSpec, GridLayout, Spec
from shieldlang.lang.syntax import Direction, NeverComeWithin, NeverEnter, NeverLeaveGrid, SafetyRule
from shieldlang.runtime.build import compile as compile_shield
from shieldlang.runtime.shield import Shield
from shieldlang.synthesis.safety import compile_safety
from shieldlang.worlds.agents import AgentWorldModel, agent_world_model, joint_size, manhattan_layers, walking_layers
from shieldlang.worlds.geometry import manhattan_distance, walking_distance
from shieldlang.worlds.grid import grid_world_model
from tests import agents_reference as ref
from tests.conftest import ROOT, assert_no_traceback, run_shieldlang
from tests.strategies import agent_layouts


def layout_of(text: str, agents: tuple[AgentSpec, ...] = (), **options: object) -> GridLayout:
    """A grid from rows of `.`, `#`, `S`, `G`."""
    rows = [line.split() for line in text.strip().splitlines()]
    grid = np.array(rows)
    obstacles, goals = grid == "#", grid == "G"
    start = tuple(int(v) for v in np.argwhere(grid == "S")[0])
    return GridLayout(
        rows=grid.shape[0],
        cols=grid.shape[1],
        start=start,  # type: ignore[arg-type]
        obstacles=obstacles,
        goals=goals,
        labels={"obstacle": obstacles, "goal": goals},
        rewards={},
        agents=agents,
        **options,  # type: ignore[arg-type]
    )


def joint(layout: GridLayout) -> AgentWorldModel:
    world = grid_world_model(layout)
    assert isinstance(world, AgentWorldModel)
    return world


def shield_rules(rules: list[ref.Rule]) -> list[SafetyRule]:
    out: list[SafetyRule] = []
    for rule in rules:
        if rule.kind == "obstacle":
            out.append(NeverEnter(label="obstacle"))
        elif rule.kind == "enter":
            out.append(NeverEnter(label=rule.agent))
        elif rule.kind == "within":
            out.append(NeverComeWithin(distance=rule.distance, label=rule.agent))
        elif rule.kind == "walking":
            out.append(NeverComeWithin(distance=rule.distance, label=rule.agent, walking=True))
        else:
            out.append(NeverLeaveGrid())
    return out


def reference_key(world: AgentWorldModel, layout: GridLayout, state: int) -> ref.State:
    """The reference's name of a joint state: (robot cell, each agent's own position)."""
    assert world.motion is not None
    n = layout.rows * layout.cols
    q = state // n
    config: list[object] = []
    for index, agent in enumerate(layout.agents):
        position = int(world.motion.positions[index, q])
        config.append(position if agent.route is not None else divmod(position, layout.cols))
    return divmod(state % n, layout.cols), tuple(config)  # type: ignore[return-value]


# ---------------------------------------------------------------- against the reference


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(agent_layouts())
def test_the_joint_game_agrees_with_the_brute_force_solver(case: tuple[GridLayout, list[ref.Rule]]) -> None:
    layout, rules = case
    world = joint(layout)
    game = ref.build_game(layout, rules)
    winning, safe = ref.solve(game)
    keys = [reference_key(world, layout, s) for s in range(world.n_states)]
    # The same states: every reachable agent configuration, once, with the robot anywhere.
    assert sorted(keys, key=repr) == sorted(game.states, key=repr)
    assert len(set(keys)) == world.n_states
    result = compile_safety(world, shield_rules(rules))
    for s, key in enumerate(keys):
        assert bool(result.winning[s]) == winning[key], key
        if game.terminal[key]:
            continue
        for a in range(world.n_actions):
            assert bool(result.safe[s, a]) == safe[(key, a)], (key, layout.directions[a])
    # Successor sets: the robot's outcomes times every agent move, probabilities summing to 1.
    assert np.allclose(world.probability.sum(axis=2), 1.0)
    for s in range(0, world.n_states, max(1, world.n_states // 25)):
        key = keys[s]
        for a in range(world.n_actions):
            got = {keys[int(t)] for t, p in zip(world.next_state[s, a], world.probability[s, a]) if p > 0}
            assert got == set(game.successors[(key, a)])


@settings(max_examples=40, deadline=None)
@given(agent_layouts(max_side=5))
def test_distances_per_configuration_match_the_grid_ones(case: tuple[GridLayout, list[ref.Rule]]) -> None:
    layout, _ = case
    rng = np.random.default_rng(layout.rows * 7 + layout.cols)
    masks = rng.random((3, layout.rows, layout.cols)) < 0.2
    free = ~np.asarray(layout.obstacles)
    moves = [d.offset for d in layout.directions]
    for layer, got_m, got_w in zip(masks, manhattan_layers(masks), walking_layers(masks, free, moves)):
        assert (got_m == manhattan_distance(layer)).all()
        assert (got_w == walking_distance(layer, free, moves)).all()


# ---------------------------------------------------------------- collisions


CORRIDOR = """
S . . . .
"""


def _step(world: AgentWorldModel, state: int, action: int) -> set[int]:
    return {int(t) for t, p in zip(world.next_state[state, action], world.probability[state, action]) if p > 0}


def test_moving_into_the_agent_is_a_collision_even_when_it_moves_on() -> None:
    # The person walks (0, 2) -> (0, 3) -> (0, 2) ...; the robot at (0, 1) goes right into
    # (0, 2) while the person is still there (the robot moves first).
    person = AgentSpec("person", (0, 2), route=((0, 2), (0, 3)))
    layout = layout_of(CORRIDOR, (person,))
    world = joint(layout)
    state = world.joint_state(1)
    right = layout.directions.index(next(d for d in layout.directions if d.word == "right"))
    (after,) = _step(world, state, right)
    assert after % 5 == 2 and world.agent_cells(after)["person"] == (0, 3)
    assert not world.state_labels["person"][after]  # not in the same cell after the step
    assert world.transition_labels["person"][state, right].any()  # but moved into it
    result = compile_safety(world, [NeverEnter(label="person")])
    assert not result.safe[state, right]
    assert result.violation[state, right] == 0


def test_being_walked_into_is_a_collision() -> None:
    # The robot at (0, 3) stays put (a bump left of... no: it goes up, off the grid); the
    # person at (0, 2) walks into (0, 3).
    person = AgentSpec("person", (0, 2), route=((0, 2), (0, 3)))
    layout = layout_of(CORRIDOR, (person,))
    world = joint(layout)
    state = world.joint_state(3)
    up = 0
    (after,) = _step(world, state, up)
    assert after % 5 == 3 and world.agent_cells(after)["person"] == (0, 3)
    assert world.state_labels["person"][after]
    assert not world.transition_labels["person"][state, up].any()
    result = compile_safety(world, [NeverEnter(label="person")])
    assert not result.safe[state, up]


def test_swapping_cells_is_a_collision() -> None:
    person = AgentSpec("person", (0, 2), route=((0, 2), (0, 1)))
    layout = layout_of(CORRIDOR, (person,))
    world = joint(layout)
    state = world.joint_state(1)
    right = 1
    (after,) = _step(world, state, right)
    assert after % 5 == 2 and world.agent_cells(after)["person"] == (0, 1)
    assert not world.state_labels["person"][after]
    assert world.transition_labels["person"][state, right].all()
    result = compile_safety(world, [NeverEnter(label="person")])
    assert not result.safe[state, right]
    # Going left is no collision: the person comes to (0, 1), the robot is at (0, 0).
    assert result.safe[state, 3]


def test_distance_is_judged_after_the_whole_step() -> None:
    # A wanderer in (0, 3)..(0, 4): from (0, 1) going right ends at (0, 2), where the
    # wanderer may step to (0, 3): within 1.
    dog = AgentSpec("dog", (0, 4), region=np.array([[False, False, False, True, True]]), region_label="yard")
    layout = layout_of(CORRIDOR, (dog,))
    world = joint(layout)
    state = world.joint_state(1)
    result = compile_safety(world, [NeverComeWithin(distance=1, label="dog")])
    assert not result.safe[state, 1]
    assert result.safe[state, 3]
    where = int(result.violation_state[state, 1])
    assert where % 5 == 2 and world.agent_cells(where)["dog"] == (0, 3)


def test_walking_distance_to_an_agent_goes_around_walls() -> None:
    text = """
    S . .
    # # .
    . . .
    """
    cat = AgentSpec("cat", (2, 0), route=((2, 0),))
    layout = layout_of(text, (cat,))
    world = joint(layout)
    near = world.walking_distance_to(world.state_labels["cat"])
    assert near[world.joint_state(0)] == 6  # around the wall: 6 moves, though 2 rows away
    assert world.distance_to(world.state_labels["cat"])[world.joint_state(0)] == 2


def test_walkers_share_one_clock() -> None:
    route = tuple((0, c) for c in range(4)) + tuple((1, c) for c in range(3, -1, -1))
    a = AgentSpec("a", (0, 0), route=route)
    b = AgentSpec("b", (1, 0), route=route)
    layout = layout_of("S . . .\n. . . .\n. . . .", (a, b))
    size = joint_size(layout)
    assert size.configs == 8  # not 64: both advance one step per tick
    world = joint(layout)
    assert world.n_states == 12 * 8


def test_a_world_too_big_is_refused_before_it_is_built() -> None:
    region = np.zeros((200, 200), dtype=bool)
    region[:100, :100] = True
    agents = tuple(AgentSpec(f"p{i}", (i, i), region=region, region_label="room") for i in range(3))
    layout = layout_of("S " + ". " * 199 + ("\n" + ". " * 200) * 199, ())
    layout = dataclasses.replace(layout, agents=agents)
    started = time.perf_counter()
    with pytest.raises(DataError) as caught:
        agent_world_model(grid_world_model(dataclasses.replace(layout, agents=())), layout, max_states=4_000_000)
    assert time.perf_counter() - started < 5
    message = str(caught.value)
    assert "40,000 cells x 1,000,000,000,000 agent positions" in message
    assert "--max-states" in (caught.value.hint or "")


# ---------------------------------------------------------------- end to end: env, shield, CLI

HOUSEHOLD = ROOT / "specs" / "household_person.shield"


def _episode(spec: Spec, shield: Shield | None, seed: int, steps: int = 150, env: Any = None) -> tuple[int, list[int]]:
    """Collisions with a moving agent (a `never enter NAME` rule broken) in one seeded run of
    random proposals, and the states visited."""
    env = make_env(spec) if env is None else env
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    agent_rules = {i for i, r in enumerate(spec.safety_rules) if isinstance(r, NeverEnter) and r.label in ("person", "cat")}
    collisions, states = 0, [obs]
    for _ in range(steps):
        action = int(rng.integers(env.action_space.n))  # type: ignore[attr-defined]
        if shield is not None:
            action = shield.decide(obs, action).action
        obs, _, terminated, truncated, info = env.step(action)
        states.append(obs)
        collisions += int(info["violation_rule"] in agent_rules)
        assert set(info["agents"]) == {"person", "cat"}
        if terminated or truncated:
            break
    return collisions, states


def test_the_shielded_robot_never_runs_into_a_moving_person() -> None:
    spec = load(HOUSEHOLD)
    shield = compile_shield(spec)
    env = make_env(spec)
    shielded = [_episode(spec, shield, seed, env=env)[0] for seed in range(50)]
    unshielded = [_episode(spec, None, seed, env=env)[0] for seed in range(50)]
    assert sum(shielded) == 0
    assert sum(unshielded) > 0


def test_make_env_is_reproducible_with_a_seed() -> None:
    spec = load(HOUSEHOLD)
    assert _episode(spec, None, 3)[1] == _episode(spec, None, 3)[1]
    env = make_env(spec, render_mode="ansi")
    obs, info = env.reset(seed=0)
    assert env.observation_space.n == 70 * 224  # type: ignore[attr-defined]  # every joint state
    assert info["cell"] == (0, 0) and info["agents"] == {"person": (5, 2), "cat": (1, 1)}
    text = str(env.render())
    assert text.splitlines()[0].split()[0] == "R" and "P" in text.splitlines()[5] and "C" in text.splitlines()[1]
    picture = make_env(spec, render_mode="rgb_array")
    picture.reset(seed=0)
    image = np.asarray(picture.render())
    assert image.shape == (7 * 32, 10 * 32, 3)
    assert (image[5 * 32 + 16, 2 * 32 + 16] == (40, 90, 200)).all()  # the person, drawn in its cell


def test_explanations_say_where_the_person_may_step() -> None:
    spec = load(HOUSEHOLD)
    shield = compile_shield(spec)
    agents = shield.tables.agents
    assert agents is not None
    start_config = agents.config(int(shield.tables.meta.start[0]))
    state = int(agents.states_of(start_config)[6 * 10 + 2])  # (6, 2), the person at (5, 2)
    texts = {a: shield.decide(state, a).explanation for a in range(shield.tables.n_actions)}
    assert "would run into the person at (5, 2)" in (texts[0] or "")
    after = int(agents.states_of(start_config)[6 * 10 + 4])  # (6, 4): going left ends next to the person's next cell
    text = shield.decide(after, 3).explanation or ""
    assert "come within 1 of the person, who may step to (5, 3)" in text, text


def test_cli_check_compile_show_explain_verify(tmp_path: Path) -> None:
    spec = str(HOUSEHOLD)
    out = tmp_path / "household_person.npz"
    for args in (("check", spec), ("compile", spec, "-o", str(out)), ("show", str(out)), ("verify", spec)):
        result = run_shieldlang(*args, cwd=ROOT)
        assert_no_traceback(result)
        assert result.returncode == 0, (args, result.stdout, result.stderr)
    shown = run_shieldlang("show", str(out), cwd=ROOT).stdout
    assert "7 x 10 grid with 2 moving agents" in shown
    assert "P person at (5, 2), walks (5, 2), (5, 3)" in shown
    assert "would run into the cat at (0, 1)" in shown
    png = tmp_path / "household.png"
    result = run_shieldlang("show", str(out), "--png", str(png), cwd=ROOT)
    assert result.returncode == 0, result.stderr
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_a_size_limit_names_the_joint_states(tmp_path: Path) -> None:
    result = run_shieldlang("compile", "tests/errors/agents_too_large.shield", cwd=ROOT)
    assert_no_traceback(result)
    assert result.returncode != 0
    assert "joint states, more than the limit of 4,000,000" in result.stderr
    assert "--max-states" in result.stderr


def test_explain_at_a_cell_means_the_agents_where_they_start() -> None:
    result = run_shieldlang("explain", "specs/household_person.shield", "--at", "(6, 2)", "--action", "right", cwd=ROOT)
    assert_no_traceback(result)
    assert result.returncode == 0, result.stderr
    assert "right at (6, 2): unsafe (`never come within 1 of person`)" in result.stdout
    assert "who may step to (5, 3)" in result.stdout


def test_agents_choose_uniformly_and_slips_multiply() -> None:
    # The dog in a corner of its 2-cell yard has 2 moves (stay, step): each 1/2; the robot's
    # slip 0.2 going down from (0, 0): 0.8 down, 0.1 right, 0.1 left (a bump): 6 outcomes.
    dog = AgentSpec("dog", (0, 4), region=np.array([[False, False, False, True, True]] * 2), region_label="yard")
    layout = layout_of("S . . . .\n. . . . G", (dog,), slip=0.2)
    world = joint(layout)
    state = world.joint_state(0)
    outcomes: dict[tuple[int, tuple[int, int]], float] = {}
    for t, p in zip(world.next_state[state, 2], world.probability[state, 2]):
        if p > 0:
            key = (int(t) % 10, world.agent_cells(int(t))["dog"])
            outcomes[key] = outcomes.get(key, 0.0) + float(p)
    dog_moves = [(0, 4), (0, 3), (1, 4)]
    assert set(outcomes) == {(cell, d) for cell in (5, 1, 0) for d in dog_moves}
    for (cell, _), p in outcomes.items():
        robot = {5: 0.8, 1: 0.1, 0: 0.1}[cell]
        assert p == pytest.approx(robot / 3)


def test_cell_preferences_read_the_robots_cell_in_every_configuration() -> None:
    from shieldlang.lang.syntax import PreferAvoiding, PreferDirection, PreferenceRule, Rotation
    from shieldlang.synthesis.preferences import compile_preferences

    text = """
    S . . . .
    . # . # .
    . . . . .
    . . # . G
    """
    person = AgentSpec("person", (2, 0), route=((2, 0), (2, 1), (2, 2), (2, 1)))
    layout = layout_of(text, (person,))
    world = joint(layout)
    alone = grid_world_model(dataclasses.replace(layout, agents=()))
    rules: list[PreferenceRule] = [PreferAvoiding(Rotation.CLOCKWISE), PreferDirection(Direction.RIGHT)]
    together = compile_preferences(world, rules, np.ones((world.n_states, world.n_actions), dtype=bool))
    single = compile_preferences(alone, rules, np.ones((alone.n_states, alone.n_actions), dtype=bool))
    cells = world.cells()
    assert (together.preferred == single.preferred[cells]).all()
    assert (together.preference_rule == single.preference_rule[cells]).all()


def test_a_probabilistic_rule_counts_moving_into_the_agent() -> None:
    # Swapping with the person is certain: its risk is 1, though robot and person never share a
    # cell after the step. A wanderer that may step away still counts: the robot moved into it.
    person = AgentSpec("person", (0, 2), route=((0, 2), (0, 1)))
    world = joint(layout_of(CORRIDOR, (person,)))
    state = world.joint_state(1)
    result = compile_safety(world, [NeverEnter(label="person", probability=0.5)])
    assert not result.safe[state, 1]
    assert result.violation[state, 1] == 0
    assert result.pmin[0][state] < 1.0  # going left is no risk at all
    dog = AgentSpec("dog", (0, 2), region=np.array([[False, True, True, True, False]]), region_label="yard")
    world = joint(layout_of(CORRIDOR, (dog,)))
    state = world.joint_state(3)  # the robot at (0, 3), the dog at (0, 2)
    for threshold, safe in ((0.9, True), (0.2, False)):
        result = compile_safety(world, [NeverEnter(label="dog", probability=threshold)])
        # Going left into (0, 2): the dog is there when the robot arrives (risk 1 however it
        # moves next); staying is a risk only when the dog steps in (1/3).
        assert not result.safe[state, 3]
        assert bool(result.safe[state, 0]) is safe  # `up` bumps: the robot stays, the dog may come


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(agent_layouts(max_side=3))
def test_the_risk_of_running_into_an_agent_agrees_with_value_iteration(case: tuple[GridLayout, list[ref.Rule]]) -> None:
    layout, _ = case
    world = joint(layout)
    agent = layout.agents[0].name
    expected = ref.min_collision_probability(layout, agent)
    result = compile_safety(world, [NeverEnter(label=agent, probability=0.5)])
    pmin = result.pmin[0]
    for s in range(world.n_states):
        key = reference_key(world, layout, s)
        assert pmin[s] == pytest.approx(expected[key], abs=1e-6), key


def test_the_export_sends_moves_into_an_agent_to_its_own_sink() -> None:
    from shieldlang.interop.export import export_model

    person = AgentSpec("person", (0, 2), route=((0, 2), (0, 1)))
    world = joint(layout_of(CORRIDOR, (person,)))
    model = export_model(world, [NeverEnter(label="person", probability=0.5)])
    assert "into_person" in model.sinks
    sink = model.sink("into_person")
    state = world.joint_state(1)
    assert (model.next_state[state, 1][model.probability[state, 1] > 0] == sink).all()  # the swap
    assert model.labels[model.label_names["person"]][sink]
    assert not model.labels["bad"][sink]  # the qualitative `bad` stays the qualitative rules'


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(agent_layouts(max_side=3))
def test_storm_agrees_on_random_worlds_with_agents(case: tuple[GridLayout, list[ref.Rule]]) -> None:
    from shieldlang.interop.storm import cross_check, stormpy_available

    if not stormpy_available():
        pytest.skip("STORMPY IS NOT INSTALLED: the Storm cross-check of worlds with agents is NOT tested here")
    layout, rules = case
    world = joint(layout)
    safety_rules = shield_rules(rules)
    if layout.slip:
        safety_rules.append(NeverEnter(label=layout.agents[0].name, probability=0.3))
    result = compile_safety(world, safety_rules)
    report = cross_check(world, safety_rules, None, safe=result.safe, winning=result.winning, pmin=result.pmin)
    assert report.ok, report.format()


def test_a_decision_record_names_where_the_robot_and_the_agents_are() -> None:
    shield = compile_shield(load(HOUSEHOLD))
    record = shield.decide(int(shield.tables.meta.start[0]), 1).to_dict()
    assert record["cell"] == [0, 0]
    assert record["agents"] == {"person": [5, 2], "cat": [1, 1]}
    assert record["consequence"] == "run into the cat at (0, 1)"


def test_show_history_in_a_world_with_moving_agents_points_to_monitor(tmp_path, shieldlang_cli) -> None:  # type: ignore[no-untyped-def]
    spec = tmp_path / "walker.shield"
    spec.write_text(
        'world grid {\n  map """\n  S . . .\n  . . . .\n  . . . G\n  """\n'
        "  agent person starts (1, 1) walks (1, 1), (1, 2)\n  region charger cells (0, 3)\n}\n"
        "safety {\n  never enter person\n  never enter goal before visiting charger\n}\n"
    )
    result = shieldlang_cli("show", str(spec), "--history", "right,right")
    assert result.returncode == 1 and "Traceback" not in result.stderr
    assert "moving agents" in result.stderr and "--monitor N" in result.stderr


def test_a_reward_on_an_agent_is_paid_when_the_robot_runs_into_it() -> None:
    """`reward person -10`: an agent's name is a label, so it can carry a reward, paid on the
    steps `never enter person` would forbid (moving into it, being walked into)."""
    import shieldlang
    from shieldlang.synthesis.compiler import world_model

    text = (
        'world grid {\n  map """\n  S . .\n  . . .\n  . . G\n  """\n'
        "  agent person starts (0, 2) walks (0, 2), (0, 1)\n  reward person -10\n  reward step 0\n}\n"
    )
    spec = shieldlang.loads(text)
    world = world_model(spec)
    start = int(world.start[0])  # robot (0, 0), person at (0, 2) about to step to (0, 1)
    right = world.action_names.index("right")
    down = world.action_names.index("down")
    # Moving right ends in (0, 1), where the person steps: walked into, -10.
    assert world.reward[start, right][world.probability[start, right] > 0].tolist() == [-10.0]
    # Moving down meets nobody.
    assert world.reward[start, down][world.probability[start, down] > 0].tolist() == [0.0]
    env = shieldlang.make_env(spec)
    env.reset(seed=0)
    _, reward, *_ = env.step(right)
    assert reward == -10.0
