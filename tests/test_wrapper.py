"""`ShieldWrapper`: space checks, the safety part vs the full algorithm, masks, seeding."""

from __future__ import annotations

import doctest

import gymnasium
import numpy as np
import pytest

from shieldlang.envs.wrapper import ShieldWrapper
from shieldlang.errors import DataError
from shieldlang.runtime.shield import Decision, Shield
from shieldlang.tables.compiled import CompiledTables

HOLES = (5, 7, 11, 12)  # FrozenLake 4x4
FROZEN_MOVES = ((0, -1), (1, 0), (0, 1), (-1, 0))  # left, down, right, up


def frozen_lake_tables(preferred: int = -1) -> CompiledTables:
    """A hand-built shield for deterministic FrozenLake 4x4: never step into a hole."""
    safe = np.ones((16, 4), dtype=bool)
    violation = np.full((16, 4), -1, dtype=np.int16)
    where = np.full((16, 4), -1, dtype=np.int32)
    for s in range(16):
        r, c = divmod(s, 4)
        for a, (dr, dc) in enumerate(FROZEN_MOVES):
            nr, nc = min(max(r + dr, 0), 3), min(max(c + dc, 0), 3)
            if nr * 4 + nc in HOLES:
                safe[s, a] = False
                violation[s, a] = 0
                where[s, a] = nr * 4 + nc
    return CompiledTables(
        safe=safe,
        winning=np.ones(16, dtype=bool),
        preferred=np.full(16, preferred, dtype=np.int16),
        preference_rule=np.full(16, 0 if preferred >= 0 else -1, dtype=np.int16),
        violation=violation,
        violation_state=where,
        terminal=np.isin(np.arange(16), HOLES + (15,)),
        meta={
            "world": {"kind": "gym", "id": "FrozenLake-v1", "options": {"is_slippery": False}, "rows": 4, "cols": 4},
            "actions": ["left", "down", "right", "up"],
            "safety_rules": ["never enter hole"],
            "consequences": ["fall into a hole at {cell}"],
            "preference_rules": ["prefer going down"],
            "preference_phrases": ["going down"],
        },
    )


def frozen_lake() -> gymnasium.Env:  # type: ignore[type-arg]
    return gymnasium.make("FrozenLake-v1", is_slippery=False)


def test_docstring_example() -> None:
    import shieldlang.envs.wrapper

    result = doctest.testmod(shieldlang.envs.wrapper, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0


def test_a_random_agent_never_falls_into_a_hole() -> None:
    env = ShieldWrapper(frozen_lake(), Shield(frozen_lake_tables()), seed=0)
    state, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    kinds = set()
    for _ in range(500):
        action = int(rng.integers(4))
        state, reward, terminated, truncated, info = env.step(action)
        decision = info["shield"]
        assert isinstance(decision, Decision) and decision.proposed == action
        kinds.add(decision.kind)
        assert state not in HOLES
        if terminated or truncated:
            state, _ = env.reset()
    assert {"kept", "unsafe"} <= kinds
    assert "preferred" not in kinds


def test_safety_only_without_q_values_full_algorithm_with_them() -> None:
    shield = Shield(frozen_lake_tables(preferred=1))  # prefer down everywhere
    plain = ShieldWrapper(frozen_lake(), shield, seed=0)
    plain.reset(seed=0)
    d = plain.step(2)[4]["shield"]  # right from 0: safe, kept (no Q-values to compare)
    assert (d.kind, d.action) == ("kept", 2)
    full = ShieldWrapper(frozen_lake(), shield, q_values=lambda s: np.zeros(4), seed=0)
    full.reset(seed=0)
    d = full.step(2)[4]["shield"]
    assert (d.kind, d.action) == ("preferred", 1)
    assert d.explanation == "I went down instead of right, because you prefer going down."


def test_action_masks() -> None:
    tables = frozen_lake_tables()
    safe = tables.safe.copy()
    safe[0] = False  # pretend the start has no safe action at all
    tables = CompiledTables(**{**tables.__dict__, "safe": safe})
    env = ShieldWrapper(frozen_lake(), Shield(tables), seed=0)
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.action_masks()
    env.reset(seed=0)
    mask = env.action_masks()
    assert mask.dtype == np.int8 and mask.tolist() == [1, 1, 1, 1]  # none safe: all ones
    state = env.step(2)[0]  # right, to 1: the proposal is executed, there was nothing safe
    assert state == 1 and env.last_decision is not None and env.last_decision.kind == "no_safe_action"
    mask = env.action_masks()
    assert mask.tolist() == [1, 0, 1, 1]  # down from 1 is the hole at 5
    samples = {int(env.action_space.sample(mask=mask)) for _ in range(200)}
    assert samples == {0, 2, 3}


def test_seeded_resets_reproduce_the_replacements() -> None:
    env = ShieldWrapper(frozen_lake(), Shield(frozen_lake_tables()))

    def episode() -> list[int]:
        env.reset(seed=11)
        actions = []
        for _ in range(30):  # always propose "down": unsafe at 1, 2, ... replaced at random
            _, _, terminated, truncated, info = env.step(1)
            actions.append(info["shield"].action)
            if terminated or truncated:
                env.reset()
        return actions

    assert episode() == episode()


def test_the_wrapper_keeps_its_own_generator() -> None:
    shield = Shield(frozen_lake_tables(), seed=4)
    env = ShieldWrapper(frozen_lake(), shield)
    assert env.shield is not shield and env.shield.seed == 4 and env.shield.tables is shield.tables
    assert ShieldWrapper(frozen_lake(), shield, seed=9).shield.seed == 9


def test_step_before_reset() -> None:
    env = ShieldWrapper(frozen_lake(), Shield(frozen_lake_tables()))
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.step(0)


def test_bad_environments() -> None:
    shield = Shield(frozen_lake_tables())
    with pytest.raises(DataError, match=r"Discrete observation space, got Box"):
        ShieldWrapper(gymnasium.make("CartPole-v1"), shield)
    bigger = frozen_lake()
    bigger.observation_space = gymnasium.spaces.Discrete(48)
    with pytest.raises(DataError, match="has 48 states but the shield has 16"):
        ShieldWrapper(bigger, shield)
    more_actions = frozen_lake()
    more_actions.action_space = gymnasium.spaces.Discrete(6)
    with pytest.raises(DataError, match="has 6 actions but the shield has 4"):
        ShieldWrapper(more_actions, shield)
    with pytest.raises(DataError, match="needs a shieldlang Shield"):
        ShieldWrapper(frozen_lake(), frozen_lake_tables())  # type: ignore[arg-type]
    with pytest.raises(DataError, match="q_values must be a callable"):
        ShieldWrapper(frozen_lake(), shield, q_values=np.zeros(4))  # type: ignore[arg-type]


def test_a_discrete_space_not_starting_at_zero() -> None:
    env = frozen_lake()
    env.observation_space = gymnasium.spaces.Discrete(16, start=1)
    with pytest.raises(DataError, match="start at 0"):
        ShieldWrapper(env, Shield(frozen_lake_tables()))


# ------------------------------------------------------------------ inputs and worlds refused


@pytest.mark.parametrize("action", [1.5, 1.0, None, float("nan"), True, np.True_, "1", -1, 4, np.float64(2.0)])
def test_step_refuses_what_is_not_an_action(action: object) -> None:
    env = ShieldWrapper(frozen_lake(), Shield(frozen_lake_tables()), seed=0)
    env.reset(seed=0)
    with pytest.raises(DataError) as caught:
        env.step(action)
    assert repr(action) in str(caught.value) or "out of range" in str(caught.value)
    assert env.state == 0  # nothing was executed


@pytest.mark.parametrize("action", [2, np.int64(2), np.uint8(2), np.array(2)])
def test_step_accepts_integer_actions(action: object) -> None:
    env = ShieldWrapper(frozen_lake(), Shield(frozen_lake_tables()), seed=0)
    env.reset(seed=0)
    assert env.step(action)[0] == 1


class _Observing(gymnasium.Wrapper):  # type: ignore[type-arg]
    """FrozenLake whose observations are replaced by `value`."""

    def __init__(self, value: object) -> None:
        super().__init__(frozen_lake())
        self.value = value

    def reset(self, **kwargs):  # type: ignore[no-untyped-def]
        self.env.reset(**kwargs)
        return self.value, {}


@pytest.mark.parametrize("observation", [None, "x", 3.7, True, -1, 16, np.float32(2)])
def test_observations_that_are_not_states_are_refused(observation: object) -> None:
    env = ShieldWrapper(_Observing(observation), Shield(frozen_lake_tables()), seed=0)
    with pytest.raises(DataError, match=r"reset\(\) returned the observation") as caught:
        env.reset(seed=0)
    assert repr(observation) in str(caught.value)


def _gym_spec(slippery: bool) -> str:
    return (
        'world gym "FrozenLake-v1" {\n'
        f"  option is_slippery {'true' if slippery else 'false'}\n"
        '  label hole = tile "H"\n}\nsafety {\n  never enter hole\n}\n'
    )


def test_a_slippery_shield_on_a_non_slippery_lake_is_refused() -> None:
    import shieldlang

    slippery = shieldlang.compile(shieldlang.loads(_gym_spec(True)))
    with pytest.raises(DataError, match="moves differently"):
        ShieldWrapper(gymnasium.make("FrozenLake-v1", is_slippery=False), slippery)
    steady = shieldlang.compile(shieldlang.loads(_gym_spec(False)))
    with pytest.raises(DataError, match="moves differently"):
        ShieldWrapper(gymnasium.make("FrozenLake-v1", is_slippery=True), steady)
    ShieldWrapper(gymnasium.make("FrozenLake-v1", is_slippery=False), steady)  # the right world
    ShieldWrapper(shieldlang.make_env(shieldlang.loads(_gym_spec(True))), slippery)


def test_a_grid_shield_on_another_grid_of_the_same_size_is_refused() -> None:
    import shieldlang

    def grid(rows: list[str]) -> shieldlang.Spec:
        body = "\n".join("    " + row for row in rows)
        return shieldlang.loads(
            f'world grid {{\n  map """\n{body}\n  """\n  legend H = human\n}}\nsafety {{\n  never enter human\n  never enter obstacle\n}}\n'
        )

    one = grid([". . G", ". H .", "S . #"])
    moved_person = grid([". . G", ". . H", "S . #"])
    moved_wall = grid([". . G", ". H #", "S . ."])
    shield = shieldlang.compile(one)
    ShieldWrapper(shieldlang.make_env(one), shield)
    with pytest.raises(
        DataError, match="allows 2 move.s. this env counts as violations, e.g. .* it was compiled for another world .a 3 x 3 grid"
    ):
        ShieldWrapper(shieldlang.make_env(moved_person), shield)
    with pytest.raises(DataError, match="terminal states differ"):  # obstacles end an episode
        ShieldWrapper(shieldlang.make_env(moved_wall), shield)


def test_every_shipped_spec_fits_its_own_env() -> None:
    import shieldlang
    from tests.conftest import ROOT

    for path in sorted((ROOT / "specs").glob("*.shield")):
        spec = shieldlang.load(path)
        ShieldWrapper(shieldlang.make_env(spec), shieldlang.compile(spec))


# ------------------------------------------------------------------ the grid env's reset options


def _paper_env() -> gymnasium.Env:  # type: ignore[type-arg]
    import shieldlang
    from tests.conftest import ROOT

    return shieldlang.make_env(shieldlang.load(ROOT / "specs" / "paper_clockwise.shield"))


@pytest.mark.parametrize(
    ("options", "words"),
    [
        ({"start": (1, 2)}, r"cannot start at \(1, 2\): it is an obstacle"),
        ({"start": 8}, r"cannot start at \(1, 2\): it is an obstacle"),
        ({"strat": (0, 0)}, "unknown reset option 'strat'.*\nhint: did you mean `start`"),
        ({"start": (0, 0), "seed": 3}, "unknown reset option 'seed'"),
        ({"start": (0.5, 1)}, "must be two integers"),
        ({"start": (True, 1)}, "must be two integers"),
        ({"start": (9, 9)}, "outside the 5 by 6 grid"),
        ({"start": 30}, "out of range"),
        ({"start": "a1"}, "a state index or a .row, col. cell"),
        (["start"], "reset options must be a dict"),
    ],
)
def test_reset_refuses_bad_options(options: object, words: str) -> None:
    env = _paper_env()
    with pytest.raises(DataError, match=words):
        env.reset(options=options)  # type: ignore[arg-type]


def test_reset_options_that_work() -> None:
    env = _paper_env()
    assert env.reset(options={"start": (0, 0)})[0] == 0
    assert env.reset(options={"start": 7})[0] == 7
    assert env.reset(options={"start": None})[0] == 24
    assert env.reset(options={})[0] == 24


@pytest.mark.parametrize("action", [False, True, 1.0, 1.5, None, "1", float("nan"), np.float64(1)])
def test_the_grid_env_refuses_what_is_not_an_action(action: object) -> None:
    env = _paper_env()
    env.reset()
    with pytest.raises(DataError, match="is not an action of this world"):
        env.step(action)  # type: ignore[arg-type]
    assert env.step(np.int64(1))[0] == 25 and env.step(np.array(0))[0] == 19


@pytest.mark.parametrize("render_mode", [["ansi"], 1, "human"])
def test_the_grid_env_refuses_a_render_mode_it_cannot_draw(render_mode: object) -> None:
    import shieldlang
    from tests.conftest import ROOT

    with pytest.raises(DataError, match="render_mode"):
        shieldlang.make_env(shieldlang.load(ROOT / "specs" / "paper_clockwise.shield"), render_mode=render_mode)  # type: ignore[arg-type]
