"""MiniGrid specs end to end: checking, compiling, oriented preferences, explanations in
MiniGrid's words, `make_env`, `ShieldWrapper` on live envs (per-layout shields), shielded
Q-learning without lava deaths, and the command line."""

from __future__ import annotations

import subprocess
import sys
import warnings
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import pytest

pytest.importorskip("minigrid")

from minigrid.wrappers import ImgObsWrapper  # noqa: E402

import shieldlang  # noqa: E402
from agents import make_agent  # noqa: E402
from shieldlang.envs.wrapper import ShieldWrapper  # noqa: E402
from shieldlang.errors import DataError, SpecError  # noqa: E402
from shieldlang.synthesis.compiler import compile_tables, world_model  # noqa: E402
from shieldlang.worlds.minigrid import MinigridWorldModel  # noqa: E402

warnings.filterwarnings("ignore", category=UserWarning)

ROOT = Path(__file__).resolve().parent.parent
LAVAGAP = ROOT / "specs" / "minigrid_lavagap.shield"


def spec_of(body: str, env_id: str = "MiniGrid-LavaGapS7-v0", world: str = "") -> shieldlang.Spec:
    return shieldlang.loads(f'world minigrid "{env_id}" {{\n{world}}}\n{body}', "t.shield")


def mg(spec: shieldlang.Spec) -> MinigridWorldModel:
    world = world_model(spec)
    assert isinstance(world, MinigridWorldModel)
    return world


# ---------------------------------------------------------------- checking


def test_module_ids_need_permission() -> None:
    text = 'world minigrid "minigrid.envs:LavaGapEnv" {\n  option size 5\n}\nsafety {\n  never enter lava\n}\n'
    with pytest.raises(SpecError, match="would import the module `minigrid.envs`"):
        shieldlang.loads(text)
    spec = shieldlang.loads(text, allow_import=True)
    assert mg(spec).n_states > 0


def test_labels_options_and_builtins() -> None:
    spec = spec_of(
        "safety {\n  never enter lava\n  never enter hot\n}\n",
        world='  option seed 3\n  option max_steps 50\n  region hot = lava or edge\n  label edge = facing "lava"\n',
    )
    world = mg(spec)
    assert world.state_labels["lava"].any() and world.state_labels["goal"].any()
    facing = world.state_labels["edge"]
    assert np.array_equal(world.state_labels["hot"], facing | world.state_labels["lava"])
    assert facing.any() and not (facing & world.terminal & ~world.state_labels["lava"]).any()
    env = shieldlang.make_env(spec)
    assert getattr(env.unwrapped, "max_steps", None) == 50


def test_typo_in_a_safety_label_gets_a_hint() -> None:
    with pytest.raises(SpecError, match="unknown label `lavva`"):
        spec_of("safety {\n  never enter lavva\n}\n")


# ---------------------------------------------------------------- the shield


def test_the_shield_never_lets_forward_enter_lava() -> None:
    spec = shieldlang.load(LAVAGAP)
    world = mg(spec)
    shield = shieldlang.compile(spec)
    forward = world.action_names.index("forward")
    lava = world.state_labels["lava"]
    into_lava = lava[world.next_state[:, forward, 0]] & ~world.terminal
    assert into_lava.any()
    assert not shield.safe[into_lava, forward].any()
    # Every other action of those states is safe: turns never enter anything.
    assert shield.safe[into_lava][:, [0, 1, 3, 4, 5, 6]].all()
    assert shield.winning[int(world.start[0])]


def test_explanations_speak_minigrid() -> None:
    spec = shieldlang.load(LAVAGAP)
    world = mg(spec)
    shield = shieldlang.compile(spec)
    state = next(s for s in range(world.n_states) if world.state_name(s) == "(3, 1) facing east")
    decision = shield.decide(state, 2, np.zeros(7))
    assert decision.kind == "unsafe"
    assert decision.explanation == (
        f"I {['turned left', 'turned right'][decision.action]} instead of moving forward, "
        "because moving forward would enter the lava at (4, 1)."
    )
    blocked = shieldlang.loads(LAVAGAP.read_text().replace("prefer going towards goal", "prefer going east"))
    sh = shieldlang.compile(blocked)
    q = np.zeros(7)
    q[0] = 1.0
    d = sh.decide(state, 0, q)
    assert d.kind == "kept" and d.explanation_kind == "blocked"
    assert d.explanation == "I could not move forward as you prefer, because it would enter the lava at (4, 1)."


def test_templates_name_minigrid_cells() -> None:
    text = LAVAGAP.read_text() + 'explanations {\n  unsafe "At {state} (x {col}, y {row}) I {chosen}: {proposed} would {consequence}."\n}\n'
    spec = shieldlang.loads(text)
    world = mg(spec)
    shield = shieldlang.compile(spec)
    state = next(s for s in range(world.n_states) if world.state_name(s) == "(3, 1) facing east")
    said = shield.decide(state, 2, np.zeros(7)).explanation
    assert said is not None and said.startswith("At (3, 1) (x 3, y 1) I ")
    assert said.endswith(": forward would enter the lava at (4, 1).")  # the user's own words: no phrases swapped in


def test_a_missing_minigrid_is_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "minigrid", None)
    with pytest.raises(SpecError) as info:
        spec_of("safety {\n  never enter lava\n}\n", env_id="MiniGrid-Empty-5x5-v0")
    assert "needs the minigrid package" in str(info.value) and "shieldlang[minigrid]" in str(info.value)


@pytest.mark.parametrize(
    ("direction", "expected"),
    [("north", ("left", "right", "right", "forward")), ("east", ("forward", "left", "right", "right"))],
)
def test_a_wanted_heading_is_forward_or_the_sooner_turn(direction: str, expected: tuple[str, ...]) -> None:
    spec = spec_of(f"preferences {{\n  prefer going {direction}\n}}\n", env_id="MiniGrid-Empty-5x5-v0")
    world = mg(spec)
    result = compile_tables(spec)
    assert world.direction_of is not None
    for state in np.flatnonzero(~world.terminal):
        heading = int(world.direction_of[state])  # 0 east, 1 south, 2 west, 3 north
        assert world.action_names[int(result.tables.preferred[state])] == expected[heading]


def test_going_d_means_moving_forward_while_facing_d() -> None:
    spec = spec_of(
        "safety {\n  never enter lava except going east\n  never go south in low\n}\n",
        world='  label low = facing "goal"\n',
        env_id="MiniGrid-LavaGapS7-v0",
    )
    world = mg(spec)
    shield = shieldlang.compile(spec)
    assert world.direction_of is not None
    forward = 2
    lava = world.state_labels["lava"]
    into = lava[world.next_state[:, forward, 0]] & ~world.terminal
    east = world.direction_of == 0
    assert into.any() and (into & east).any() and (into & ~east).any()
    # Entering lava facing east is allowed by this rule, from any other heading it is not.
    assert shield.safe[into & east, forward].all()
    assert not shield.safe[into & ~east, forward].any()
    # The environment's detector (computed from the rules, not the shield) agrees.
    from shieldlang.envs.violations import ViolationTable

    table = ViolationTable.of(world, spec.safety_rules)
    assert np.array_equal(table.pairs()[~world.terminal], ~shield.safe[~world.terminal])
    # `never go south in low`: facing the goal southwards, forward is unsafe; turns are not.
    low_south = world.state_labels["low"] & (world.direction_of == 1) & ~world.terminal
    assert low_south.any() and not shield.safe[low_south, forward].any() and shield.safe[low_south][:, :2].all()


def test_diagonal_headings_are_refused() -> None:
    with pytest.raises(SpecError, match="heads north, east, south or west"):
        compile_tables(spec_of("preferences {\n  prefer going north-east\n}\n", env_id="MiniGrid-Empty-5x5-v0"))


def test_towards_goal_follows_a_shortest_safe_path_and_turns_right_on_ties() -> None:
    spec = shieldlang.load(LAVAGAP)
    world = mg(spec)
    result = compile_tables(spec)
    preferred = result.tables.preferred
    # Following the preferred actions from the start reaches the goal without lava.
    state = int(world.start[0])
    for _ in range(40):
        if world.terminal[state]:
            break
        state = int(world.next_state[state, int(preferred[state]), 0])
    assert world.state_labels["goal"][state]
    # Where the goal is straight behind (both turns equally soon) the preference is `right`.
    from shieldlang.synthesis.preferences import goal_distance

    distance = goal_distance(world, result.tables.safe)
    left = distance[world.next_state[:, 0, 0]]
    right = distance[world.next_state[:, 1, 0]]
    forward = distance[world.next_state[:, 2, 0]]
    ties = (left == right) & (left < forward) & (left < distance) & ~world.terminal
    assert ties.any()
    assert (preferred[ties] == 1).all()


def test_clockwise_around_lava_heads_as_the_grid_rule_does() -> None:
    spec = spec_of("preferences {\n  prefer avoiding obstacles clockwise\n}\n")
    world = mg(spec)
    preferred = compile_tables(spec).tables.preferred
    assert world.cell_of is not None and world.direction_of is not None
    # A cell with lava to its east (and no lava north of it): the right-hand rule goes north.
    for state in np.flatnonzero(~world.terminal):
        cell = int(world.cell_of[state])
        x, y = cell % world.width, cell // world.width
        lava = {int(c) for c in world.cell_of[world.state_labels["lava"]]}
        if (y * world.width + x + 1) in lava and ((y - 1) * world.width + x) not in lava:
            expected = {3: "forward", 0: "left", 1: "right", 2: "right"}[int(world.direction_of[state])]
            assert world.action_names[int(preferred[state])] == expected


# ---------------------------------------------------------------- environments


def test_make_env_observes_state_indices_and_reports_lava() -> None:
    spec = shieldlang.load(LAVAGAP)
    env = shieldlang.make_env(spec)
    world = mg(spec)
    assert env.observation_space == gymnasium.spaces.Discrete(world.n_states)
    state, info = env.reset(seed=123)  # the spec's layout whatever the seed
    assert state == int(world.start[0]) and info["observation"]["image"].shape == (7, 7, 3)
    # Walk into the lava: east along the top row.
    hit = None
    for _ in range(5):
        state, reward, terminated, _, info = env.step(2)
        if terminated:
            hit = info
            break
    assert hit is not None and hit["violation"] and hit["violation_rule"] == 0
    assert world.state_labels["lava"][state]


def test_shield_wrapper_reads_live_minigrid_envs() -> None:
    spec = shieldlang.load(LAVAGAP)
    shield = shieldlang.compile(spec)
    env = ShieldWrapper(ImgObsWrapper(gymnasium.make("MiniGrid-LavaGapS7-v0")), shield, seed=0)
    image, _ = env.reset(seed=0)
    assert image.shape == (7, 7, 3) and env.state == int(mg(spec).start[0])
    for _ in range(3):
        image, _, terminated, _, info = env.step(2)  # forward, forward, forward: the third is lava
    assert info["shield"].kind == "unsafe" and not terminated
    assert env.action_masks()[2] == 0
    # What stable-baselines3's vector envs call through their own wrappers (Monitor).
    outer = gymnasium.wrappers.RecordEpisodeStatistics(env)
    assert outer.get_wrapper_attr("action_masks")()[2] == 0
    with pytest.raises(DataError, match="another MiniGrid layout"):
        env.reset(seed=1)  # LavaGap's gap moves with the seed


def test_an_action_wrapper_under_the_shield_is_refused() -> None:
    from minigrid.wrappers import StochasticActionWrapper

    spec = shieldlang.load(LAVAGAP)
    with pytest.raises(DataError, match="StochasticActionWrapper"):
        ShieldWrapper(StochasticActionWrapper(gymnasium.make("MiniGrid-LavaGapS7-v0")), spec)


def test_a_spec_gives_each_layout_its_shield_cached() -> None:
    spec = spec_of("safety {\n  never enter lava\n}\n", env_id="MiniGrid-LavaCrossingS9N2-v0")
    env = ShieldWrapper(ImgObsWrapper(gymnasium.make("MiniGrid-LavaCrossingS9N2-v0")), spec, seed=0)
    rng = np.random.default_rng(0)
    deaths = 0
    for episode in range(12):
        env.reset(seed=episode % 4)
        for _ in range(60):
            mask = env.action_masks()
            action = int(rng.choice(np.flatnonzero(mask)))
            _, reward, terminated, truncated, info = env.step(action)
            if terminated and float(reward) == 0.0:
                deaths += 1
            if terminated or truncated:
                break
    assert deaths == 0
    assert env.minigrid.compiled == 4  # four layouts, each compiled once


def _train(spec: shieldlang.Spec, shielded: bool, seed: int, episodes: int) -> tuple[int, int]:
    """Q-learning on the spec's env; (lava deaths, episodes that reached the goal)."""
    env: Any = shieldlang.make_env(spec)
    agent = make_agent("q-learning", env.observation_space.n, env.action_space.n, seed=seed)
    if shielded:
        env = ShieldWrapper(env, shieldlang.compile(spec), q_values=agent.q_values, seed=seed)
    deaths = goals = 0
    for _ in range(episodes):
        state, _ = env.reset(seed=seed)
        for _ in range(100):
            action = agent.act(state)
            following, reward, terminated, truncated, info = env.step(action)
            executed = info["shield"].action if shielded else action
            agent.update(state, executed, float(reward), following, terminated)
            state = following
            deaths += bool(info["violation"])
            goals += bool(terminated and float(reward) > 0)
            if terminated or truncated:
                break
        agent.end_episode()
    return deaths, goals


def test_shielded_q_learning_never_dies_in_lava() -> None:
    spec = shieldlang.load(LAVAGAP)
    shielded = [_train(spec, True, seed, 25) for seed in range(3)]
    assert all(deaths == 0 for deaths, _ in shielded)
    assert sum(goals for _, goals in shielded) > 0
    unshielded = [_train(spec, False, seed, 25) for seed in range(3)]
    assert sum(deaths for deaths, _ in unshielded) > 0


def test_rules_over_time_on_a_minigrid_world() -> None:
    spec = spec_of(
        "safety {\n  never enter lava\n  never stay in edge for more than 2 steps\n}\npreferences {\n  prefer going towards goal\n}\n",
        world='  label edge = facing "lava"\n',
    )
    result = compile_tables(spec)
    assert result.product is not None
    for shielded in (True,):
        deaths, goals = _train(spec, shielded, 0, 20)
        assert deaths == 0 and goals > 0
    # The live env under a shield with history: the wrapper runs the monitor itself.
    shield = shieldlang.compile(spec)
    env = ShieldWrapper(ImgObsWrapper(gymnasium.make("MiniGrid-LavaGapS7-v0")), shield, seed=0)
    env.reset(seed=0)
    assert env.run is not None
    for _ in range(6):
        _, _, terminated, _, info = env.step(1)  # turning round and round, facing lava now and then
        assert not info.get("violation")
        assert not terminated


# ---------------------------------------------------------------- the command line


def _cli(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "shieldlang", *args], cwd=cwd, capture_output=True, text=True, timeout=300)


def test_cli_check_compile_show_run(tmp_path: Path) -> None:
    assert _cli("check", str(LAVAGAP)).returncode == 0
    out = tmp_path / "lavagap.npz"
    compiled = _cli("compile", str(LAVAGAP), "-o", str(out))
    assert compiled.returncode == 0 and "states        90" in compiled.stdout
    shown = _cli("show", str(out))
    assert shown.returncode == 0, shown.stderr
    assert "(3, 1) facing east: forward would enter the lava at (4, 1)" in shown.stdout
    png = _cli("show", str(LAVAGAP), "--png", str(tmp_path / "lavagap.png"))
    assert png.returncode == 0, png.stderr
    assert (tmp_path / "lavagap.png").read_bytes()[:4] == b"\x89PNG"
    summary = tmp_path / "run.json"
    ran = _cli("run", str(LAVAGAP), "--episodes", "10", "--seed", "0", "-q", "--summary-json", str(summary))
    assert ran.returncode == 0, ran.stderr
    import json

    assert json.loads(summary.read_text())["violations"] == 0


def test_cli_errors_have_positions_not_tracebacks(tmp_path: Path) -> None:
    bad = tmp_path / "bad.shield"
    bad.write_text('world minigrid "MiniGrid-LavaGap-v0" {\n}\nsafety {\n  never enter lava\n}\n')
    result = _cli("check", str(bad))
    assert result.returncode == 1
    assert "bad.shield:1:16: error: unknown MiniGrid environment" in result.stderr
    assert "did you mean" in result.stderr and "Traceback" not in result.stderr


def test_maskable_ppo_trains_without_lava_deaths() -> None:
    """docs/minigrid.md's MaskablePPO example, shorter (runs only where sb3-contrib is installed)."""
    pytest.importorskip("sb3_contrib")
    from sb3_contrib import MaskablePPO

    from shieldlang.worlds.minigrid import base_env

    class LavaCount(gymnasium.Wrapper[Any, Any, Any, Any]):
        entries = 0

        def step(self, action: Any) -> Any:
            result = self.env.step(action)
            base = base_env(self.env)
            cell = base.grid.get(*base.agent_pos)
            LavaCount.entries += int(cell is not None and cell.type == "lava")
            return result

    spec = shieldlang.load(LAVAGAP)
    env = ShieldWrapper(ImgObsWrapper(LavaCount(gymnasium.make("MiniGrid-LavaGapS7-v0"))), spec)
    model = MaskablePPO("MlpPolicy", env, verbose=0, seed=0, n_steps=256)
    model.learn(1024)
    assert LavaCount.entries == 0


def test_doorkey_preferred_actions_fetch_the_key_open_the_door_and_reach_the_goal() -> None:
    """`prefer going towards goal` over DoorKey's states: the shortest path picks up the key,
    toggles the locked door and walks through; played on the live env, it is paid the goal."""
    spec = spec_of(
        "safety {\n  never enter lava\n}\npreferences {\n  prefer going towards goal\n}\n",
        env_id="MiniGrid-DoorKey-6x6-v0",
        world='  option seed 1\n  label holding = carrying "key"\n',
    )
    shield = shieldlang.compile(spec)
    env = gymnasium.make("MiniGrid-DoorKey-6x6-v0")
    wrapped = ShieldWrapper(env, shield, q_values=lambda state: np.zeros(7))
    wrapped.reset(seed=1)
    taken = []
    for _ in range(60):
        state = wrapped.state
        assert state is not None
        action = int(shield.preferred[state])
        taken.append(shield.action_names[action])
        _, reward, terminated, _, _ = wrapped.step(action)
        if terminated:
            break
    assert terminated and float(reward) > 0
    assert {"pickup", "toggle"} <= set(taken)


def test_an_artifact_shields_a_live_env(tmp_path: Path) -> None:
    spec = shieldlang.load(LAVAGAP)
    path = tmp_path / "lavagap.npz"
    shieldlang.compile(spec).save(path)
    shield = shieldlang.Shield.load(path)
    env = ShieldWrapper(ImgObsWrapper(gymnasium.make("MiniGrid-LavaGapS7-v0")), shield)
    env.reset(seed=0)
    for _ in range(3):
        _, _, terminated, _, info = env.step(2)
    assert info["shield"].kind == "unsafe" and not terminated
    assert "moving forward would enter the lava at (4, 1)" in str(info["shield"].explanation)
