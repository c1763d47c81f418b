"""The gymnasium world of a grid spec: dynamics, rewards, the violation flag, registration."""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from hypothesis import given, settings

from shieldlang.envs.grid_env import ENV_ID, GridWorldEnv, make_env  # noqa: E402
from shieldlang.envs.violations import violation_table  # noqa: E402
from shieldlang.errors import DataError  # noqa: E402
from shieldlang.lang import loading as frontend
from tests.strategies import grid_specs

MOVES = ((-1, 0), (0, 1), (1, 0), (0, -1))
DIRECTIONS = ("up", "right", "down", "left")

PAPER = """\
shield "paper"
world grid {
  map \"\"\"
    . . . . . G
    . . # # . .
    . . # . . .
    . . . . # .
    S . . . . .
  \"\"\"
  reward step -1
  reward goal 10
  reward obstacle -10
}
safety {
  never enter obstacle
  never leave grid
}
"""

# ---------------------------------------------------------------- random grid specs


def reference_violations(cells: list[list[str]], rules: list[str], zone: tuple[int, int, int, int]) -> np.ndarray:
    """Plain loops over cells and moves: does the move crash or break one of `rules`?"""
    return reference_rules(cells, rules, zone) != -1


def reference_rules(cells: list[list[str]], rules: list[str], zone: tuple[int, int, int, int]) -> np.ndarray:
    """Plain loops over cells and moves: the first of `rules` the move breaks, -2 for a crash
    no rule names, -1 for none."""
    rows, cols = len(cells), len(cells[0])
    r0, r1, c0, c1 = zone

    def has(label: str, r: int, c: int) -> bool:
        if label == "obstacle":
            return cells[r][c] == "#"
        if label == "human":
            return cells[r][c] == "H"
        if label == "goal":
            return cells[r][c] == "G"
        return r0 <= r <= r1 and c0 <= c <= c1  # zone

    def distance(label: str, r: int, c: int) -> int:
        found = [abs(r - rr) + abs(c - cc) for rr in range(rows) for cc in range(cols) if has(label, rr, cc)]
        return min(found) if found else 10**9

    out = np.full((rows * cols, 4), -1, dtype=np.int64)
    for r in range(rows):
        for c in range(cols):
            if cells[r][c] in "#G":
                continue  # terminal: no moves
            for a, (dr, dc) in enumerate(MOVES):
                nr, nc = r + dr, c + dc
                bump = not (0 <= nr < rows and 0 <= nc < cols)
                if bump:
                    nr, nc = r, c
                first = -2 if cells[nr][nc] == "#" else -1
                for index, rule in reversed(list(enumerate(rules))):
                    words = rule.split()
                    if words[1] == "enter":
                        broken = has(words[2], nr, nc)
                    elif words[1] == "leave":
                        broken = bump
                    elif words[1] == "come":
                        broken = distance(words[-1], nr, nc) <= int(words[3])
                    else:  # go
                        broken = DIRECTIONS[a] == words[2] and has(words[-1], r, c)
                    if broken:
                        first = index
                out[r * cols + c, a] = first
    return out


@settings(max_examples=60)
@given(grid_specs())
def test_violation_flag_matches_a_plain_reference(case: tuple[str, list[list[str]], list[str], Any]) -> None:
    text, cells, rules, zone = case
    spec = frontend.loads(text)
    expected = reference_violations(cells, rules, zone)
    assert np.array_equal(violation_table(spec), expected)
    env = make_env(spec)
    assert np.array_equal(env.violations, expected)  # type: ignore[attr-defined]


@settings(max_examples=60)
@given(grid_specs())
def test_every_step_reports_the_first_rule_it_breaks(case: tuple[str, list[list[str]], list[str], Any]) -> None:
    """`info["violation_rule"]`: the first broken rule in spec order, -1 for none and for a crash
    no rule names (which still is a violation)."""
    text, cells, rules, zone = case
    spec = frontend.loads(text)
    expected = reference_rules(cells, rules, zone)
    env = make_env(spec)
    n_states = expected.shape[0]
    for state in range(n_states):
        for action in range(4):
            if cells[state // len(cells[0])][state % len(cells[0])] in "#G":
                continue  # terminal: not a start, and no moves
            env.reset(options={"start": state})
            info = env.step(action)[4]
            assert info["violation"] == (expected[state, action] != -1)
            assert info["violation_rule"] == max(int(expected[state, action]), -1)


@settings(max_examples=40)
@given(grid_specs())
def test_violation_flag_agrees_with_the_compiled_shield(case: tuple[str, list[list[str]], list[str], Any]) -> None:
    from shieldlang.runtime.build import compile as compile_spec

    text, cells, rules, _ = case
    spec = frontend.loads(text)
    shield = compile_spec(spec)
    flags = violation_table(spec)
    free = ~np.asarray(shield.terminal)
    compiled_breaks = np.asarray(shield.tables.violation) >= 0  # -2 (leaves winning) is no violation
    crash = np.array([[cell == "#" for cell in row] for row in cells]).reshape(-1)
    if "never enter obstacle" in rules:
        assert np.array_equal(flags[free], compiled_breaks[free])
    # a crash always counts, even without a rule against it
    successor = make_env(spec).world.next_state[:, :, 0]  # type: ignore[attr-defined]
    assert np.all(flags[free] >= crash[successor][free])
    # where the shield says safe from a winning state, the move breaks no rule it knows
    winning = np.asarray(shield.winning) & free
    assert not np.any(np.asarray(shield.safe)[winning] & compiled_breaks[winning])


# ---------------------------------------------------------------- dynamics


def paper_env(**options: Any) -> GridWorldEnv:
    env = make_env(frontend.loads(PAPER), **options)
    assert isinstance(env, GridWorldEnv)
    return env


def test_passes_the_gymnasium_checker() -> None:
    for mode in (None, "ansi", "rgb_array"):
        env = gymnasium.make(f"shieldlang.envs.grid_env:{ENV_ID}", spec=frontend.loads(PAPER), render_mode=mode)
        check_env(env.unwrapped, skip_render_check=mode is None)


def test_moves_rewards_and_ends() -> None:
    env = paper_env()
    state, info = env.reset(seed=0)
    assert state == 24 and info["cell"] == (4, 0)
    state, reward, terminated, truncated, info = env.step(3)  # left: bump
    assert (state, reward, terminated, truncated) == (24, -1.0, False, False)
    assert info["violation"] is True and info["bump"] is True
    state, reward, terminated, truncated, info = env.step(1)  # right
    assert (state, reward, info["violation"]) == (25, -1.0, False)
    # walk into the obstacle at (3, 4) from (4, 4): a crash ends the episode
    env.reset(options={"start": (4, 4)})
    state, reward, terminated, truncated, info = env.step(0)
    assert (state, reward, terminated, info["violation"]) == (22, -11.0, True, True)
    # from (0, 4) right reaches the goal
    env.reset(options={"start": 4})
    state, reward, terminated, truncated, info = env.step(1)
    assert (state, reward, terminated, info["violation"]) == (5, 9.0, True, False)
    # a terminal state is absorbing, with no reward
    assert env.step(2)[:3] == (5, 0.0, True)


def test_truncation_at_the_step_limit() -> None:
    env = paper_env()
    assert env.max_steps == 4 * 30
    env = paper_env(max_steps=3)
    env.reset(seed=1)
    results = [env.step(3) for _ in range(3)]
    assert [r[3] for r in results] == [False, False, True]
    assert not any(r[2] for r in results)


def test_seeded_resets_are_reproducible() -> None:
    env = paper_env()
    assert env.reset(seed=5) == env.reset(seed=5)
    env.reset(seed=5)
    first = env.np_random.random()
    env.reset(seed=5)
    assert env.np_random.random() == first


def test_rendering() -> None:
    env = paper_env(render_mode="ansi")
    env.reset()
    text = env.render()
    assert text.splitlines()[4] == "R . . . . ."
    assert text.splitlines()[1] == ". . # # . ."
    image = paper_env(render_mode="rgb_array")
    image.reset()
    pixels = image.render()
    assert pixels.dtype == np.uint8 and pixels.shape == (5 * 32, 6 * 32, 3)
    assert tuple(pixels[4 * 32 + 16, 16]) == (220, 60, 50)  # the robot
    assert tuple(pixels[1 * 32 + 16, 2 * 32 + 16]) == (60, 60, 66)  # an obstacle
    assert paper_env().render() is None


def test_registered_id() -> None:
    env = gymnasium.make(f"shieldlang.envs.grid_env:{ENV_ID}", path="shieldlang/scenarios/paper.shield", max_steps=7)
    state, _ = env.reset(seed=0)
    assert state == 24 and env.unwrapped.max_steps == 7  # type: ignore[attr-defined]
    with pytest.raises(DataError, match="exactly one of spec= or path="):
        gymnasium.make(ENV_ID)


def test_bad_input() -> None:
    env = paper_env()
    env.reset()
    for action in (4, -1, "up"):
        with pytest.raises(DataError, match="is not an action of this world"):
            env.step(action)  # type: ignore[arg-type]
    with pytest.raises(DataError, match="checked Spec"):
        make_env(PAPER)  # type: ignore[arg-type]
    with pytest.raises(DataError, match="render_mode 'human' is not supported"):
        paper_env(render_mode="human")
    with pytest.raises(DataError, match="max_steps must be a positive integer"):
        paper_env(max_steps=0)
    with pytest.raises(DataError, match="outside the 5 by 6 grid"):
        env.reset(options={"start": (5, 0)})
    with pytest.raises(DataError, match="out of range"):
        env.reset(options={"start": 30})


def test_gym_worlds_are_delegated() -> None:
    spec = frontend.loads('world gym "FrozenLake-v1" {\n  label hole = tile "H"\n}\nsafety {\n  never enter hole\n}\n')
    try:
        import shieldlang.envs.gym_env  # noqa: F401
    except ModuleNotFoundError:
        with pytest.raises(DataError, match="not available"):
            make_env(spec)
        return
    env = make_env(spec)
    assert isinstance(env.observation_space, gymnasium.spaces.Discrete)


def test_importing_shieldlang_does_not_import_gymnasium() -> None:
    import subprocess
    import sys

    code = "import sys, shieldlang, shieldlang.runtime.shield, shieldlang.runtime.conditions; print('gymnasium' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
