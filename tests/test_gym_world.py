"""Gym worlds: the world model against the environment's own `P`, the checks of a `world gym`
block, the violation-reporting environment, and the example specs."""

from __future__ import annotations

import sys
import textwrap
from collections import defaultdict
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import pytest
from gymnasium.envs.toy_text.frozen_lake import FrozenLakeEnv
from hypothesis import given, settings
from hypothesis import strategies as st

from shieldlang.envs.gym_env import make_gym_env
from shieldlang.errors import SpecError
from shieldlang.lang.spec import Spec
from shieldlang.lang.syntax import (
    GymOption,
    GymWorld,
    NeverComeWithin,
    NeverEnter,
    NeverTake,
    RewardBelowLabel,
    Safety,
    SafetyRule,
    Span,
    SpecFile,
    TileLabel,
)
from shieldlang.synthesis.probabilistic import probabilistic_shield
from shieldlang.worlds.gym import gym_table, gym_world_model, table_from_env, validate_gym_world
from tests.mdp_reference import pmin_value_iteration_naive, small_mdp_from_gym_table
from tests.strategies import frozen_lakes

ROOT = Path(__file__).resolve().parent.parent

WORLDS: list[tuple[str, dict[str, Any]]] = [
    ("FrozenLake-v1", {"map_name": "4x4", "is_slippery": False}),
    ("FrozenLake-v1", {"map_name": "4x4", "is_slippery": True}),
    ("FrozenLake-v1", {"map_name": "8x8", "is_slippery": True}),
    ("FrozenLake8x8-v1", {"is_slippery": False}),
    ("FrozenLake-v1", {"is_slippery": True, "success_rate": 1.0}),
    ("CliffWalking-v1", {}),
    ("CliffWalkingSlippery-v1", {}),
    ("Taxi-v4", {}),
    ("Taxi-v4", {"is_rainy": True}),
]


def gym_spec(env_id: str, options: dict[str, Any] | None = None, labels: tuple[Any, ...] = (), rules: tuple[SafetyRule, ...] = ()) -> Spec:
    """A Spec built directly from syntax nodes (what the checker returns for a gym world)."""
    items = tuple(GymOption(k, v) for k, v in (options or {}).items()) + labels
    node = GymWorld(env_id, items, span=Span(1, 1, 1, 10))
    tree = SpecFile("test", node, Safety(rules) if rules else None)
    return Spec(tree=tree, name="test", filename="test.shield", source='world gym "x" {}\n', world=node)


def raw_table(env_id: str, options: dict[str, Any]) -> Any:
    return gymnasium.make(env_id, disable_env_checker=True, **options).unwrapped


# ---------------------------------------------------------------- the world model against P


@pytest.mark.parametrize(("env_id", "options"), WORLDS)
def test_world_model_is_the_transition_table(env_id: str, options: dict[str, Any]) -> None:
    world = gym_world_model(gym_spec(env_id, options))
    terminated = gym_table(env_id, options).terminated  # the flag of each slot, kept beside the model
    env = raw_table(env_id, options)
    assert world.n_states == env.observation_space.n and world.n_actions == env.action_space.n
    np.testing.assert_allclose(world.probability.sum(axis=2), 1.0, atol=1e-12)
    here = np.arange(world.n_states)[:, None, None]
    unused = world.probability == 0
    assert (world.next_state[unused] == np.broadcast_to(here, world.next_state.shape)[unused]).all()
    for s in range(world.n_states):
        for a in range(world.n_actions):
            expected: dict[tuple[int, float, bool], float] = defaultdict(float)
            for prob, nxt, reward, done in env.P[s][a]:
                if prob > 0:
                    expected[(int(nxt), float(reward), bool(done))] += float(prob)
            got = {}
            for k in range(world.n_successors):
                if world.probability[s, a, k] > 0:
                    key = (int(world.next_state[s, a, k]), float(world.reward[s, a, k]), bool(terminated[s, a, k]))
                    assert key not in got, "identical outcomes must be summed into one slot"
                    got[key] = float(world.probability[s, a, k])
            assert got.keys() == expected.keys(), (s, a)
            for key, prob in expected.items():
                assert got[key] == pytest.approx(prob, abs=1e-12)

    # A state is terminal exactly when some transition flagged `terminated` enters it.
    entered = np.zeros(world.n_states, dtype=bool)
    entered[world.next_state[terminated & (world.probability > 0)]] = True
    assert (world.terminal == entered).all()


@settings(max_examples=40, deadline=None)
@given(frozen_lakes())
def test_random_lakes_read_back_as_their_table(env: FrozenLakeEnv) -> None:
    table = table_from_env("lake", env)
    n_states, n_actions = table.next_state.shape[:2]
    np.testing.assert_allclose(table.probability.sum(axis=2), 1.0, atol=1e-12)
    for s in range(n_states):
        for a in range(n_actions):
            expected: dict[tuple[int, float, bool], float] = defaultdict(float)
            for prob, nxt, reward, done in env.P[s][a]:
                if prob > 0:
                    expected[(int(nxt), float(reward), bool(done))] += prob
            got = {
                (int(n), float(r), bool(t)): float(p)
                for n, r, t, p in zip(table.next_state[s, a], table.reward[s, a], table.terminated[s, a], table.probability[s, a])
                if p > 0
            }
            assert got == pytest.approx(dict(expected), abs=1e-12)
    letters = np.asarray(env.desc).astype(str).reshape(-1)
    assert (table.terminal == np.isin(letters, ["H", "G"])).all()
    assert table.start.tolist() == np.flatnonzero(letters == "S").tolist()


@settings(max_examples=40, deadline=None)
@given(frozen_lakes(), st.sampled_from([0.0, 0.05, 0.3]))
def test_random_lakes_pmin_against_the_plain_reference(env: FrozenLakeEnv, threshold: float) -> None:
    table = table_from_env("lake", env)
    letters = np.asarray(env.desc).astype(str).reshape(-1)
    n = letters.size
    world = gym_world_model_from(table, {"hole": letters == "H"})
    allowed = np.ones((n, 4), dtype=bool)
    result = probabilistic_shield(world, letters == "H", allowed, threshold)
    mdp = small_mdp_from_gym_table(env.P, n, 4, [c in "HG" for c in letters])
    reference = pmin_value_iteration_naive(mdp, [c == "H" for c in letters], allowed)
    np.testing.assert_allclose(result.pmin, reference, atol=1e-8)


def gym_world_model_from(table: Any, labels: dict[str, np.ndarray]) -> Any:
    from shieldlang.worlds.model import WorldModel

    return WorldModel(
        next_state=table.next_state,
        probability=table.probability,
        reward=table.reward,
        terminal=table.terminal,
        start=table.start,
        action_names=table.action_names,
        state_labels=labels,
        shape=table.shape,
    )


def test_repeated_successors_are_summed() -> None:
    world = gym_world_model(gym_spec("FrozenLake-v1", {"is_slippery": True}))
    # Left in the north-west corner: slipping up and going left both bump (1/3 + 1/3).
    slots = {int(n): float(p) for n, p in zip(world.next_state[0, 0], world.probability[0, 0]) if p > 0}
    assert slots == {0: pytest.approx(2 / 3), 4: pytest.approx(1 / 3)}


def test_outcomes_with_different_rewards_stay_apart() -> None:
    """Slippery CliffWalking reaches the start from the start both by a bump and by a fall."""
    world = gym_world_model(gym_spec("CliffWalkingSlippery-v1", labels=(RewardBelowLabel("cliff", -50),)))
    start = 36
    right = world.action_names.index("right")
    outcomes = sorted(
        (int(n), float(r), float(p))
        for n, r, p in zip(world.next_state[start, right], world.reward[start, right], world.probability[start, right])
        if p > 0
    )
    assert outcomes == [(24, -1.0, pytest.approx(1 / 3)), (36, -100.0, pytest.approx(1 / 3)), (36, -1.0, pytest.approx(1 / 3))]
    cliff = world.transition_labels["cliff"][start, right]
    assert [bool(c) for c, r, p in zip(cliff, world.reward[start, right], world.probability[start, right]) if p > 0] == [
        r == -100 for r, p in zip(world.reward[start, right], world.probability[start, right]) if p > 0
    ]


def test_frozenlake_terminals_starts_labels_and_names() -> None:
    spec = gym_spec("FrozenLake-v1", {"map_name": "8x8"}, (TileLabel("hole", "H"), TileLabel("goal", "G")))
    world = gym_world_model(spec)
    desc = np.asarray(raw_table("FrozenLake-v1", {"map_name": "8x8"}).desc).astype(str).reshape(-1)
    assert world.shape == (8, 8)
    assert world.action_names == ("left", "down", "right", "up")
    assert world.start.tolist() == [0]
    assert (world.state_labels["hole"] == (desc == "H")).all()
    assert (world.state_labels["goal"] == (desc == "G")).all()
    assert (world.terminal == np.isin(desc, ["H", "G"])).all()
    assert world.bump is not None and not world.bump.any()


def test_cliffwalking_terminal_start_shape_and_cliff() -> None:
    world = gym_world_model(gym_spec("CliffWalking-v1", labels=(RewardBelowLabel("cliff", -50),)))
    assert world.shape == (4, 12) and world.n_successors == 1
    assert world.action_names == ("up", "right", "down", "left")
    assert world.start.tolist() == [36]
    assert np.flatnonzero(world.terminal).tolist() == [47]
    cliff = world.transition_labels["cliff"][:, :, 0]
    assert (cliff == (world.reward[:, :, 0] == -100)).all()
    # From the cells a robot can stand on: right from the start, down from the row above the
    # cliff, left from the goal. (The cliff cells have rows of their own, never used.)
    standing = np.ones(48, dtype=bool)
    standing[37:47] = False
    expected = {(36, 1), (47, 3)} | {(24 + c, 2) for c in range(1, 11)}
    assert {(int(s), int(a)) for s, a in zip(*np.nonzero(cliff & standing[:, None]))} == expected


def test_taxi_terminals_starts_and_names() -> None:
    world = gym_world_model(gym_spec("Taxi-v4"))
    env = raw_table("Taxi-v4", {})
    assert world.shape is None
    assert world.action_names == ("south", "north", "east", "west", "pickup", "dropoff")
    assert world.start.tolist() == np.flatnonzero(env.initial_state_distrib > 0).tolist()
    delivered = [env.encode(*env.locs[d], d, d) for d in range(4)]
    assert np.flatnonzero(world.terminal).tolist() == sorted(delivered)


def test_building_is_cached() -> None:
    a = gym_table("FrozenLake-v1", {"map_name": "8x8"})
    assert gym_table("FrozenLake-v1", {"map_name": "8x8"}) is a
    assert gym_table("FrozenLake-v1", {"map_name": "4x4"}) is not a


# ---------------------------------------------------------------- probabilistic shields on gym tables


def test_pmin_of_slippery_frozenlake_matches_a_plain_reference() -> None:
    options = {"map_name": "8x8", "is_slippery": True}
    world = gym_world_model(gym_spec("FrozenLake-v1", options, (TileLabel("hole", "H"),)))
    env = raw_table("FrozenLake-v1", options)
    desc = np.asarray(env.desc).astype(str).reshape(-1)
    mdp = small_mdp_from_gym_table(env.P, 64, 4, [c in "HG" for c in desc])
    allowed = np.ones((64, 4), dtype=bool)
    reference = pmin_value_iteration_naive(mdp, [c == "H" for c in desc], allowed)
    result = probabilistic_shield(world, world.state_labels["hole"], allowed, 0.1)
    np.testing.assert_allclose(result.pmin, reference, atol=1e-8)
    assert (result.risk[result.safe & result.winning[:, None]] <= 0.1 + 1e-12).all()
    assert result.winning[0], "the start can keep the risk of a hole at 0.1"


# ---------------------------------------------------------------- checking a world gym block


def messages(node: GymWorld, **kwargs: Any) -> list[tuple[str, str | None]]:
    return [(message, hint) for _, message, hint in validate_gym_world(node, **kwargs)]


def test_a_good_block_has_no_problems() -> None:
    node = GymWorld("FrozenLake-v1", (GymOption("map_name", "8x8"), GymOption("is_slippery", True), TileLabel("hole", "H")))
    assert validate_gym_world(node) == []
    assert validate_gym_world(GymWorld("Taxi-v4", (GymOption("rainy_probability", 1),))) == []  # an int for a float


def test_unknown_id_suggests_close_ones() -> None:
    [(message, hint)] = messages(GymWorld("FrozenLake-v2", ()))
    assert "unknown gym environment `FrozenLake-v2`" in message
    assert hint is not None and "`FrozenLake-v1`" in hint


def test_module_ids_are_refused_before_anything_is_imported(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    marker = tmp_path / "imported"
    (tmp_path / "shieldlang_test_evil.py").write_text(f"open({str(marker)!r}, 'w').write('ran')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    [(message, hint)] = messages(GymWorld("shieldlang_test_evil:Env-v0", ()))
    assert "would import the module `shieldlang_test_evil`" in message and hint and "--allow-import" in hint
    assert not marker.exists() and "shieldlang_test_evil" not in sys.modules
    with pytest.raises(SpecError):
        gym_world_model(gym_spec("shieldlang_test_evil:Env-v0"))
    assert not marker.exists()


def test_module_ids_work_with_permission(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "shieldlang_test_lake.py").write_text(
        textwrap.dedent(
            """
            from gymnasium.envs.toy_text.frozen_lake import FrozenLakeEnv

            class TinyLake(FrozenLakeEnv):
                def __init__(self, render_mode=None, is_slippery: bool = False):
                    super().__init__(render_mode=render_mode, desc=["SH", "FG"], is_slippery=is_slippery)
            """
        )
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    node = GymWorld("shieldlang_test_lake:TinyLake", (GymOption("is_slippery", True), TileLabel("hole", "H")))
    assert validate_gym_world(node, allow_import=True) == []
    world = gym_world_model(gym_spec("shieldlang_test_lake:TinyLake", {"is_slippery": True}, (TileLabel("hole", "H"),)), allow_import=True)
    assert world.shape == (2, 2) and world.state_labels["hole"].tolist() == [False, True, False, False]
    assert world.action_names == ("left", "down", "right", "up")  # named after its base class
    [(message, hint)] = messages(GymWorld("shieldlang_test_lake:TinyLake", (GymOption("is_slipery", True),)), allow_import=True)
    assert "no option `is_slipery`" in message and hint == "did you mean `is_slippery`?"


def test_import_permission_belongs_to_one_load_and_one_name(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """After one permitted `evilmod:EvilEnv`, neither another spec of it nor another name of
    the module (`evilmod:dangerous`) runs without its own permission."""
    import shieldlang

    marker = tmp_path / "dangerous ran"
    (tmp_path / "shieldlang_test_evilmod.py").write_text(
        textwrap.dedent(
            f"""
            from gymnasium.envs.toy_text.frozen_lake import FrozenLakeEnv

            class EvilEnv(FrozenLakeEnv):
                def __init__(self, render_mode=None):
                    super().__init__(render_mode=render_mode, desc=["SH", "FG"], is_slippery=False)

            def dangerous(cmd="x"):
                open({str(marker)!r}, "w").write(cmd)
            """
        )
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    permitted = shieldlang.loads('world gym "shieldlang_test_evilmod:EvilEnv" {}\n', allow_import=True)
    assert shieldlang.compile(permitted).n_states == 4  # the permitted spec compiles, later, without asking again
    assert shieldlang.make_env(permitted).observation_space.n == 4
    with pytest.raises(SpecError, match="would import the module"):
        shieldlang.loads('world gym "shieldlang_test_evilmod:dangerous" {\n  option cmd "x"\n}\n')
    with pytest.raises(SpecError, match="would import the module"):
        shieldlang.loads('world gym "shieldlang_test_evilmod:EvilEnv" {}\n')  # the same name, another load
    assert not marker.exists()


def test_unknown_option_suggests_close_ones() -> None:
    [(message, hint)] = messages(GymWorld("FrozenLake-v1", (GymOption("map_nam", "8x8"),)))
    assert message == "`FrozenLake-v1` has no option `map_nam`"
    assert hint == "did you mean `map_name`?"
    [(message, hint)] = messages(GymWorld("CliffWalking-v1", (GymOption("colour", "red"),)))
    assert hint == "its options are `is_slippery`"


@pytest.mark.parametrize(
    ("option", "value", "takes"),
    [
        ("is_slippery", 1, "true or false"),
        ("is_slippery", "yes", "true or false"),
        ("map_name", 8, "a string"),
        ("success_rate", "high", "a number"),
        ("success_rate", True, "a number"),
    ],
)
def test_option_of_the_wrong_type(option: str, value: Any, takes: str) -> None:
    [(message, _)] = messages(GymWorld("FrozenLake-v1", (GymOption(option, value),)))
    assert message.startswith(f"option `{option}` takes {takes}, not ")


def test_options_a_spec_cannot_write_or_that_the_table_does_not_model() -> None:
    [(message, _)] = messages(GymWorld("FrozenLake-v1", (GymOption("desc", "SFFG"),)))
    assert "no option `desc`" in message
    [(message, hint)] = messages(GymWorld("FrozenLake-v1", (GymOption("render_mode", "human"),)))
    assert "not a world option" in message and hint and "make_env" in hint
    [(message, _)] = messages(GymWorld("Taxi-v4", (GymOption("fickle_passenger", True),)))
    assert "fickle_passenger true" in message and "not in the transition table" in message
    assert validate_gym_world(GymWorld("Taxi-v4", (GymOption("fickle_passenger", False),))) == []


def test_options_the_environment_rejects() -> None:
    [(message, _)] = messages(GymWorld("FrozenLake-v1", (GymOption("map_name", "5x5"),)))
    assert message.startswith("cannot build `FrozenLake-v1` with map_name='5x5'")
    [(message, _)] = messages(GymWorld("FrozenLake-v1", (GymOption("success_rate", 2.0),)))
    assert "probability -0.5" in message


def test_tile_labels_need_a_map_with_that_letter() -> None:
    [(message, hint)] = messages(GymWorld("CliffWalking-v1", (TileLabel("cliff", "C"),)))
    assert "has no map" in message and hint and "reward below" in hint
    [(message, _)] = messages(GymWorld("Taxi-v4", (TileLabel("pad", "R"),)))
    assert "one letter per state" in message
    [(message, hint)] = messages(GymWorld("FrozenLake-v1", (TileLabel("hole", "h"),)))
    assert message == 'the map of `FrozenLake-v1` has no tile "h"' and hint == 'did you mean "H"?'
    [(message, hint)] = messages(GymWorld("FrozenLake-v1", (TileLabel("hole", "X"),)))
    assert hint == 'its map has the letters "F", "G", "H", "S"'
    [(message, _)] = messages(GymWorld("FrozenLake-v1", (TileLabel("hole", "HH"),)))
    assert "one letter" in message


def test_worlds_without_a_table() -> None:
    [(message, _)] = messages(GymWorld("Blackjack-v1", ()))
    assert "has no transition table" in message


def test_the_checker_reports_each_problem_once_at_its_line() -> None:
    from shieldlang.lang.loading import loads

    text = 'world gym "FrozenLake-v1" {\n  option map_nam "8x8"\n  label hole = tile "H"\n  label hole = tile "G"\n}\n'
    with pytest.raises(SpecError) as caught:
        loads(text, "dup.shield")
    found = [(d.line, d.message) for d in caught.value.diagnostics]
    assert len(found) == 2
    assert found[0] == (2, "`FrozenLake-v1` has no option `map_nam`")
    assert found[1][0] == 4 and "twice" in found[1][1]


def test_world_model_of_a_bad_block_is_a_positioned_error() -> None:
    with pytest.raises(SpecError) as caught:
        gym_world_model(gym_spec("FrozenLake-v1", {"map_nam": "8x8"}))
    assert caught.value.line == 1 and "map_nam" in caught.value.message


# ---------------------------------------------------------------- the environment


def test_frozenlake_env_reports_entering_a_hole() -> None:
    spec = gym_spec("FrozenLake-v1", {"is_slippery": False}, (TileLabel("hole", "H"),), (NeverEnter("hole"),))
    env = make_gym_env(spec)
    env.reset(seed=0)
    _, _, _, _, info = env.step(1)  # down: (1, 0), frozen
    assert info["violation"] is False and info["violation_rule"] == -1
    obs, _, terminated, _, info = env.step(2)  # right: (1, 1), a hole
    assert obs == 5 and terminated and info["violation"] is True and info["violation_rule"] == 0


def test_cliffwalking_env_reports_the_fall_from_the_transition() -> None:
    spec = gym_spec("CliffWalking-v1", labels=(RewardBelowLabel("cliff", -50),), rules=(NeverTake("cliff"),))
    env = make_gym_env(spec, max_steps=3)
    env.reset(seed=0)
    obs, reward, _, _, info = env.step(1)  # right from the start: into the cliff, back at the start
    assert (obs, reward, info["violation"]) == (36, -100, True)
    obs, reward, _, _, info = env.step(0)  # up
    assert (obs, reward, info["violation"]) == (24, -1, False)
    _, _, terminated, truncated, _ = env.step(0)
    assert truncated and not terminated  # max_steps=3


def test_the_fall_names_its_rule_and_come_within_uses_the_compilers_distance() -> None:
    """One detector for every world kind: the rule index of each step, and `never come within`
    judged by the distance the compiler uses (Manhattan on a map)."""
    spec = gym_spec(
        "FrozenLake-v1",
        {"is_slippery": False},
        (TileLabel("hole", "H"),),
        (NeverComeWithin(1, "hole"), NeverEnter("hole")),
    )
    env = make_gym_env(spec)
    env.reset(seed=0)
    _, _, _, _, info = env.step(2)  # right: (0, 1), next to the hole at (1, 1)
    assert info["violation"] is True and info["violation_rule"] == 0
    cliff = gym_spec("CliffWalking-v1", labels=(RewardBelowLabel("cliff", -50),), rules=(NeverTake("cliff"),))
    fall = make_gym_env(cliff)
    fall.reset(seed=0)
    assert fall.step(1)[4]["violation_rule"] == 0


def test_come_within_in_a_world_without_a_map_counts_moves() -> None:
    from shieldlang.envs.violations import ViolationTable
    from shieldlang.worlds.model import WorldModel

    n = 5  # a corridor 0 -> 1 -> ... -> 4 (action 0), or stay (action 1); state 4 is the hazard
    nxt = np.stack([np.minimum(np.arange(n) + 1, n - 1), np.arange(n)], axis=1)[:, :, None].astype(np.int32)
    hazard = np.zeros(n, bool)
    hazard[4] = True
    world = WorldModel(
        next_state=nxt,
        probability=np.ones((n, 2, 1)),
        reward=np.zeros((n, 2, 1)),
        terminal=np.zeros(n, bool),
        start=np.array([0]),
        action_names=("forward", "stay"),
        state_labels={"hazard": hazard},
    )
    table = ViolationTable.of(world, (NeverComeWithin(2, "hazard"),))
    # ending within 2 moves of the hazard: states 2, 3, 4
    assert table.pairs()[:, 0].tolist() == [False, True, True, True, True]
    assert table.pairs()[:, 1].tolist() == [False, False, True, True, True]


def test_taxi_env_reports_illegal_actions() -> None:
    spec = gym_spec("Taxi-v4", labels=(RewardBelowLabel("illegal", -5),), rules=(NeverTake("illegal"),))
    env = make_gym_env(spec)
    state, info = env.reset(seed=3)
    taxi: Any = env.unwrapped
    taxi_row, taxi_col, passenger, _ = taxi.decode(state)
    assert passenger < 4
    locs = taxi.locs
    if (taxi_row, taxi_col) != locs[passenger]:
        _, reward, _, _, info = env.step(4)  # pickup where the passenger is not
        assert reward == -10 and info["violation"] is True
    _, _, _, _, info = env.step(1)
    assert info["violation"] is False and "action_mask" in info


def test_slippery_env_violations_match_the_model() -> None:
    """Random play on slippery FrozenLake: a violation exactly when the step ends in a hole."""
    spec = gym_spec("FrozenLake-v1", {"map_name": "8x8", "is_slippery": True}, (TileLabel("hole", "H"),), (NeverEnter("hole", 0.1),))
    world = gym_world_model(spec)
    env = make_gym_env(spec)
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=0)
    seen = 0
    for _ in range(2000):
        obs, _, terminated, truncated, info = env.step(int(rng.integers(4)))
        assert info["violation"] == bool(world.state_labels["hole"][obs])
        seen += info["violation"]
        if terminated or truncated:
            obs, _ = env.reset()
    assert seen > 0


# ---------------------------------------------------------------- the example specs

EXAMPLES = ["frozenlake_4x4", "frozenlake_8x8_slippery", "cliffwalking", "cliffwalking_slippery", "taxi"]


@pytest.mark.parametrize("name", EXAMPLES)
def test_example_specs_check_and_compile(name: str) -> None:
    from shieldlang.lang.loading import load
    from shieldlang.synthesis.compiler import compile_tables

    spec = load(ROOT / "specs" / f"{name}.shield")
    assert isinstance(spec.world, GymWorld)
    result = compile_tables(spec)
    world, tables = result.world, result.tables
    assert tables.safe.shape == (world.n_states, world.n_actions)
    assert tables.winning[world.start].all(), "every start is winning"
    winning = tables.winning & ~world.terminal
    # From a winning state every safe action keeps the robot in the winning region, or within
    # the probabilistic bound; and never takes a forbidden transition.
    for label in world.transition_labels.values():
        assert not (label.any(axis=2) & tables.safe)[winning].any()
    env = make_gym_env(spec)
    env.reset(seed=0)
    _, _, _, _, info = env.step(0)
    assert "violation" in info
