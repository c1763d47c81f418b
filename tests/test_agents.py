"""The tabular agents, the shielded agent and the training loop."""

from __future__ import annotations

import subprocess
import sys
from typing import Any

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

import agents
from agents.base import UNSAFE_Q, TabularAgent, TabularParams, epsilon_greedy_probabilities, greedy_action
from agents.schedules import Constant, ExponentialSchedule, LinearSchedule, make_schedule
from shieldlang.envs.grid_env import make_env  # noqa: E402
from shieldlang.errors import DataError
from shieldlang.lang import loading as frontend
from shieldlang.runtime import build
from shieldlang.runtime.shield import Shield
from shieldlang.tables.compiled import CompiledTables
from tests.conftest import ROOT

SCENARIO = ROOT / "shieldlang" / "scenarios" / "paper.shield"


def paper() -> tuple[Any, Any]:
    spec = frontend.load(SCENARIO)
    return spec, make_env(spec)


@pytest.mark.parametrize("name", sorted(agents.AGENTS))
def test_every_agent_learns_the_paper_grid_shielded(name: str) -> None:
    spec, env = paper()
    agent = agents.make_agent(name, 30, 4, seed=0, epsilon_decay_episodes=60)
    assert isinstance(agent, TabularAgent)
    shield = build.compile(spec, seed=0)
    result = agents.train(env, agent, shield, 100, seed=0)
    assert len(result.episodes) == 100 and result.violations == 0
    assert result.overrides["unsafe"] > 0
    final = agents.evaluate(env, agent, shield)
    assert final.terminated and final.violations == 0
    assert agent.q_values(24).shape == (4,)


@pytest.mark.parametrize("name", sorted(agents.AGENTS))
def test_an_unsafe_penalty_teaches_the_agent_to_stop_proposing_unsafe_moves(name: str) -> None:
    spec, env = paper()
    agent = agents.make_agent(name, 30, 4, seed=0, epsilon_decay_episodes=60)
    shield = build.compile(spec, seed=0)
    agents.train(env, agent, shield, 100, seed=0, unsafe_penalty=-10.0)
    final = agents.evaluate(env, agent, shield)
    assert final.terminated and final.overrides["unsafe"] == 0
    assert final.reward >= -1  # the optimum is 1 (9 moves); one detour is fine


@pytest.mark.parametrize("name", sorted(agents.AGENTS))
def test_every_agent_runs_unshielded(name: str) -> None:
    _, env = paper()
    agent = agents.make_agent(name, 30, 4, seed=1)
    result = agents.train(env, agent, None, 20, seed=1)
    assert result.overrides == {} and result.explanations == 0
    assert result.violations > 0  # exploring without a shield crashes and bumps


def test_agents_in_a_fresh_interpreter() -> None:
    code = (
        "import agents, shieldlang\n"
        "spec = shieldlang.load('shieldlang/scenarios/paper.shield')\n"
        "env = shieldlang.make_env(spec)\n"
        "for name in agents.AGENTS:\n"
        "    agent = agents.make_agent(name, 30, 4, seed=0)\n"
        "    r = agents.train(env, agent, shieldlang.compile(spec, seed=0), 5, seed=0)\n"
        "    print(name, r.steps, r.violations)\n"
    )
    env = {"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"}
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.split("\n")
    assert [line.split()[0] for line in lines if line] == list(agents.AGENTS)
    assert all(line.split()[2] == "0" for line in lines if line)


def test_same_seed_same_run() -> None:
    spec, env = paper()
    runs = []
    for _ in range(2):
        agent = agents.QLearning(30, 4, seed=3)
        result = agents.train(env, agent, build.compile(spec, seed=3), 15, seed=3)
        runs.append((result.rewards.tolist(), agent.q.copy()))
    assert runs[0][0] == runs[1][0] and np.array_equal(runs[0][1], runs[1][1])


# ---------------------------------------------------------------- the update rules by hand


def test_q_learning_update() -> None:
    agent = agents.QLearning(3, 2, seed=0, params=TabularParams(learning_rate=0.5, gamma=0.9))
    agent.q[1] = [2.0, 4.0]
    agent.update(0, 1, -1.0, 1, False)
    assert agent.q[0, 1] == pytest.approx(0.5 * (-1.0 + 0.9 * 4.0))
    agent.update(0, 0, 5.0, 1, True)
    assert agent.q[0, 0] == pytest.approx(2.5)


def test_sarsa_update_uses_the_next_action() -> None:
    agent = agents.SARSA(3, 2, seed=0, params=TabularParams(learning_rate=0.5, gamma=0.9))
    agent.q[1] = [2.0, 4.0]
    agent.update(0, 1, -1.0, 1, False, next_action=0)
    assert agent.q[0, 1] == pytest.approx(0.5 * (-1.0 + 0.9 * 2.0))
    assert agents.SARSA.on_policy and not agents.QLearning.on_policy


def test_expected_sarsa_update() -> None:
    params = TabularParams(learning_rate=1.0, gamma=1.0, epsilon_start=0.2, epsilon_schedule="constant")
    agent = agents.ExpectedSARSA(2, 4, seed=0, params=params)
    agent.q[1] = [1.0, 3.0, 3.0, 0.0]
    agent.update(0, 0, 0.0, 1, False)
    expected = 0.05 * (1 + 3 + 3 + 0) + 0.4 * 3 + 0.4 * 3
    assert agent.q[0, 0] == pytest.approx(expected)


@given(st.lists(st.integers(-3, 3).map(float), min_size=1, max_size=6), st.floats(0, 1))
def test_epsilon_greedy_probabilities(q: list[float], epsilon: float) -> None:
    probabilities = epsilon_greedy_probabilities(np.array(q), epsilon)
    assert probabilities.sum() == pytest.approx(1.0)
    assert probabilities.min() >= 0
    best = [a for a, v in enumerate(q) if v == max(q)]
    assert all(probabilities[a] == pytest.approx(probabilities[best[0]]) for a in best)


def test_double_q_updates_one_table() -> None:
    agent = agents.DoubleQLearning(2, 2, seed=0, params=TabularParams(learning_rate=1.0, gamma=1.0))
    agent.qa[1] = [1.0, 5.0]
    agent.qb[1] = [7.0, 2.0]
    agent.update(0, 0, 0.0, 1, False)
    changed = (agent.qa[0, 0], agent.qb[0, 0])
    assert changed in ((2.0, 0.0), (0.0, 1.0))  # A picks action 1, B values it at 2; or B picks 0, A says 1
    assert agent.q_values(1).tolist() == [4.0, 3.5]


def test_greedy_ties_are_broken_at_random() -> None:
    rng = np.random.default_rng(0)
    picks = {greedy_action(np.array([1.0, 0.0, 1.0, 1.0]), rng) for _ in range(100)}
    assert picks == {0, 2, 3}


def test_schedules() -> None:
    linear = LinearSchedule(1.0, 0.1, 10)
    assert linear(0) == 1.0 and linear(5) == pytest.approx(0.55) and linear(10) == linear(99) == 0.1
    exponential = make_schedule("exponential", 1.0, 0.01, 100)
    assert isinstance(exponential, ExponentialSchedule)
    assert exponential(0) == 1.0 and exponential(100) == pytest.approx(0.01) and exponential(1000) == 0.01
    assert Constant(0.3)(7) == 0.3
    agent = agents.QLearning(2, 2, params=TabularParams(epsilon_decay_episodes=4, epsilon_end=0.2))
    values = []
    for _ in range(6):
        values.append(agent.epsilon)
        agent.end_episode()
    assert values == pytest.approx([1.0, 0.8, 0.6, 0.4, 0.2, 0.2])


# ---------------------------------------------------------------- the shielded agent


def everything_goes_to_zero() -> Shield:
    """2 states, 3 actions: only action 0 is safe anywhere."""
    safe = np.array([[1, 0, 0], [1, 0, 0]], dtype=bool)
    return Shield(
        CompiledTables(
            safe=safe,
            winning=np.ones(2, dtype=bool),
            preferred=np.full(2, -1, dtype=np.int16),
            preference_rule=np.full(2, -1, dtype=np.int16),
            violation=np.where(safe, -1, 0).astype(np.int16),
            violation_state=np.full((2, 3), -1, dtype=np.int32),
            terminal=np.zeros(2, dtype=bool),
            meta={"safety_rules": ["never do it"]},
        )
    )


class TwoStates:
    """A tiny env: state 0 -> 1 -> done, reward 1 each step; info flags every non-zero action."""

    def reset(self, seed: int | None = None) -> tuple[int, dict[str, Any]]:
        self.state = 0
        return 0, {}

    def step(self, action: int) -> tuple[int, float, bool, bool, dict[str, Any]]:
        self.state += 1
        return self.state % 2, 1.0, self.state >= 2, False, {"violation": action != 0}


def test_the_shielded_agent_learns_the_executed_action() -> None:
    inner = agents.QLearning(2, 3, seed=0, params=TabularParams(learning_rate=1.0, epsilon_start=1.0, epsilon_schedule="constant"))
    result = agents.train(TwoStates(), inner, everything_goes_to_zero(), 30)
    assert np.all(inner.q[:, 1:] == UNSAFE_Q)  # proposals 1 and 2 were never executed: the floor stays
    assert np.all(inner.q[:, 0] != 0.0)
    paper = agents.QLearning(2, 3, seed=0, params=TabularParams(learning_rate=1.0, epsilon_schedule="constant", learning="paper"))
    agents.train(TwoStates(), paper, everything_goes_to_zero(), 30)
    assert np.all(paper.q[:, 1:] == 0.0)  # the paper's mode: never learned, still initial_q
    assert result.violations == 0
    by_rule = result.overrides_by_rule
    assert set(by_rule) == {"never do it"} and by_rule["never do it"] == result.overrides["unsafe"]
    assert result.explanations == result.overrides["unsafe"]


def test_sarsa_gets_the_executed_next_action() -> None:
    seen: list[int | None] = []

    class Recorder(agents.SARSA):
        def update(self, state: int, action: int, reward: float, next_state: int, terminated: bool, next_action: int | None = None) -> None:
            seen.append(next_action)
            super().update(state, action, reward, next_state, terminated, next_action)

    agent = Recorder(2, 3, seed=0)
    agents.train(TwoStates(), agent, everything_goes_to_zero(), 10)
    assert all(a in (0, None) for a in seen) and 0 in seen


def test_shielded_agent_object() -> None:
    inner = agents.QLearning(2, 3, seed=0)
    shielded = agents.ShieldedAgent(inner, everything_goes_to_zero())
    assert isinstance(shielded, TabularAgent)
    assert shielded.act(1) == 0 and shielded.last_decision is not None
    assert shielded.epsilon == inner.epsilon  # attributes pass through
    shielded.update(0, 0, 1.0, 1, True)
    assert inner.q[0, 0] != 0.0


def test_the_loop_uses_a_subclass_decide_and_a_shield_like_object() -> None:
    """`agents.train` goes through `Shield.decider`, which must not bypass an overridden
    `decide`; an object with only `decide` shields a run too."""
    calls: list[tuple[int, int]] = []

    class Counting(Shield):
        def decide(self, state: int, proposed: int, q_values: Any = None) -> Any:
            calls.append((state, proposed))
            return super().decide(state, proposed, q_values)

    tables = everything_goes_to_zero().tables
    result = agents.train(TwoStates(), agents.QLearning(2, 3, seed=0), Counting(tables), 5)
    assert len(calls) == result.steps == 10

    class OnlyDecide:
        def __init__(self) -> None:
            self.inner = Shield(tables)

        def decide(self, state: int, proposed: int, q_values: Any = None) -> Any:
            assert q_values is not None and len(q_values) == 3
            return self.inner.decide(state, proposed, q_values)

    result = agents.train(TwoStates(), agents.QLearning(2, 3, seed=0), OnlyDecide(), 5)  # type: ignore[arg-type]
    assert result.violations == 0 and result.steps == 10


# ---------------------------------------------------------------- the loop


def test_the_loop_counts_violations_and_calls_its_hooks() -> None:
    spec, env = paper()
    flagged = [0]
    original_step = env.step

    def counting_step(action: int) -> Any:
        out = original_step(action)
        flagged[0] += bool(out[4]["violation"])
        return out

    env.step = counting_step  # type: ignore[method-assign]
    episodes: list[int] = []
    explained: list[tuple[int, int, str | None]] = []
    agent = agents.QLearning(30, 4, seed=2)
    result = agents.train(env, agent, None, 12, seed=2, on_episode=lambda s: episodes.append(s.episode))
    assert result.violations == flagged[0] > 0 and episodes == list(range(12))
    shield = build.compile(spec, seed=2)
    result = agents.train(env, agent, shield, 5, on_explanation=lambda d, e, s: explained.append((e, s, d.explanation)))
    assert len(explained) == result.explanations > 0
    assert all(text and "{" not in text for _, _, text in explained)
    texts = [t for e in result.episodes for t in e.explanation_texts]
    assert texts == [t for _, _, t in explained]
    summary = result.summary()
    assert set(summary) >= {"episodes", "steps", "total_reward", "violations", "overrides", "explanations"}
    assert summary["overrides"]["total"] == sum(summary["overrides"]["by_rule"].values())


def test_make_agent_errors() -> None:
    with pytest.raises(DataError, match="unknown agent 'sarsaa'") as error:
        agents.make_agent("sarsaa", 3, 2)
    assert "did you mean `sarsa`" in str(error.value)
    with pytest.raises(DataError, match="unknown agent parameter 'learning_rat'") as error:
        agents.make_agent("q-learning", 3, 2, learning_rat=0.1)
    assert "learning_rate" in str(error.value)
    with pytest.raises(DataError, match="learning_rate must be in"):
        agents.make_agent("q-learning", 3, 2, learning_rate=0.0)
    with pytest.raises(DataError, match="n_states must be a positive integer"):
        agents.QLearning(0, 2)
    with pytest.raises(DataError, match="episodes must be a non-negative integer"):
        agents.train(TwoStates(), agents.QLearning(2, 3), None, -1)
    assert isinstance(agents.make_agent("Double_Q", 3, 2), agents.DoubleQLearning)
    assert isinstance(agents.make_agent("expected sarsa", 3, 2), agents.ExpectedSARSA)


def test_public_names() -> None:
    assert agents.AGENTS == {
        "q-learning": agents.QLearning,
        "sarsa": agents.SARSA,
        "expected-sarsa": agents.ExpectedSARSA,
        "double-q": agents.DoubleQLearning,
    }
    from shieldlang.cli.arguments import AGENT_NAMES

    assert AGENT_NAMES == tuple(agents.AGENTS)


# ---------------------------------------------------------------- learning under a shield (issue 11)


class _SafeTable:
    """A shield-like object with only the public `safe` table."""

    def __init__(self, safe: list[list[int]]) -> None:
        self.safe = np.array(safe, dtype=bool)


def _restricted(name: str, learning: str, row: list[float]) -> Any:
    """An agent of 2 states and 3 actions, Q(1, .) = `row`, whose shield allows only action 0
    in state 1 (as training would: values first learned, the shield handed over at the start)."""
    agent = agents.make_agent(name, 2, 3, seed=0, learning_rate=1.0, gamma=1.0, learning=learning, epsilon_start=0.0, epsilon_end=0.0)
    for table in agent.tables():
        table[1] = row
    agent.use_shield(_SafeTable([[1, 1, 1], [1, 0, 0]]))
    return agent


@pytest.mark.parametrize("name", ["q-learning", "double-q"])
def test_safe_learning_bootstraps_from_the_safe_actions_only(name: str) -> None:
    for learning, expected in (("safe", -1.0 + -5.0), ("paper", -1.0 + 9.0)):
        agent = _restricted(name, learning, [-5.0, 9.0, 9.0])  # the unsafe actions 1 and 2 look best
        agent.update(0, 0, -1.0, 1, False)
        learned = agent.q_values(0)[0] * (2 if name == "double-q" else 1)  # one of two tables moved
        assert learned == pytest.approx(expected), learning


def test_safe_expected_sarsa_takes_the_expectation_over_the_executed_policy() -> None:
    agent = agents.make_agent("expected-sarsa", 2, 3, seed=0, learning_rate=1.0, gamma=1.0, epsilon_start=0.3, epsilon_schedule="constant")
    agent.q[1] = [1.0, 2.0, 50.0]
    agent.use_shield(_SafeTable([[1, 1, 1], [1, 1, 0]]))
    agent.update(0, 0, 0.0, 1, False)
    # random part spread over the two safe actions, greedy part on action 1; action 2 never runs
    assert agent.q[0, 0] == pytest.approx(0.15 * 1.0 + (0.15 + 0.7) * 2.0)


@pytest.mark.parametrize("name", sorted(agents.AGENTS))
def test_the_greedy_choice_ranges_over_the_safe_actions(name: str) -> None:
    safe_agent, paper_agent = _restricted(name, "safe", [-5.0, 9.0, 9.0]), _restricted(name, "paper", [-5.0, 9.0, 9.0])
    assert {safe_agent.greedy(1) for _ in range(20)} == {0}
    assert {safe_agent.act(1) for _ in range(20)} == {0}  # epsilon 0
    assert {paper_agent.greedy(1) for _ in range(20)} == {1, 2}
    assert safe_agent.greedy(0, rng=np.random.default_rng(1)) in (1, 2)  # state 0: every action allowed


@pytest.mark.parametrize("name", sorted(agents.AGENTS))
def test_safe_learning_ends_without_unsafe_proposals_on_the_paper_grid(name: str) -> None:
    """The paper's mechanism leaves untouched unsafe values greedy: the final greedy episode
    still has unsafe overrides. Learning over the safe actions removes them, and the shield's
    decisions are unchanged (0 violations either way)."""
    spec, env = paper()
    shield = build.compile(spec, seed=0)
    agent = agents.make_agent(name, 30, 4, seed=0, epsilon_decay_episodes=60)
    result = agents.train(env, agent, shield, 100, seed=0)
    final = agents.evaluate(env, agent, shield)
    assert result.violations == 0 and final.terminated and final.overrides["unsafe"] == 0
    assert final.steps == 9


def test_the_paper_mode_keeps_the_papers_mechanism() -> None:
    """With learning="paper", unsafe values stay at initial_q and are proposed greedily."""
    spec, env = paper()
    shield = build.compile(spec, seed=0)
    agent = agents.make_agent("q-learning", 30, 4, seed=0, epsilon_decay_episodes=60, learning="paper")
    agents.train(env, agent, shield, 100, seed=0)
    safe = np.asarray(shield.safe)
    assert np.all(agent.q[~safe & ~np.asarray(shield.terminal)[:, None]] == 0.0)
    assert agent.allowed is None
    stuck = [s for s in range(30) if safe[s].any() and not safe[s].all() and not safe[s, int(np.argmax(agent.q[s]))]]
    assert stuck  # states where the greedy proposal is an unsafe, never-learned action


def test_unsafe_pairs_hold_the_floor_and_a_new_shield_gives_them_back() -> None:
    agent = agents.make_agent("double-q", 2, 3, seed=0, initial_q=0.5)
    agent.use_shield(_SafeTable([[1, 1, 1], [1, 0, 0]]))
    assert agent.qa[1].tolist() == agent.qb[1].tolist() == [0.5, UNSAFE_Q, UNSAFE_Q]
    assert agent.allowed == [None, (0,)] and agent.allowed_at(1) == (0,)
    agent.use_shield(_SafeTable([[1, 0, 1], [1, 1, 1]]))
    assert agent.qa[0].tolist() == [0.5, UNSAFE_Q, 0.5] and agent.qa[1].tolist() == [0.5, 0.5, 0.5]
    agent.use_shield(_SafeTable([[0, 0, 0], [1, 1, 1]]))  # no safe action: the shield lets anything through
    assert agent.allowed is None and np.all(agent.qa == 0.5)


def test_a_shield_for_another_world_is_refused_by_the_agent() -> None:
    spec, _ = paper()
    agent = agents.make_agent("q-learning", 12, 4, seed=0)
    with pytest.raises(DataError, match="the shield is for 30 states"):
        agent.use_shield(build.compile(spec, seed=0))


def test_evaluate_with_its_own_generator_leaves_the_agents_alone() -> None:
    spec, env = paper()
    shield = build.compile(spec, seed=0)
    agent = agents.make_agent("q-learning", 30, 4, seed=0)
    before = agent.rng.bit_generator.state
    final = agents.evaluate(env, agent, shield, rng=np.random.default_rng(5), max_steps=50)
    assert agent.rng.bit_generator.state == before
    assert final.final_state is not None and final.steps <= 50


# ---------------------------------------------------------------- bad parameters (issue 12)


@pytest.mark.parametrize(
    ("params", "words"),
    [
        ({"gamma": None}, "gamma must be a number, got None"),
        ({"learning_rate": "fast"}, "learning_rate must be a number, got 'fast'"),
        ({"initial_q": "x"}, "initial_q must be a number"),
        ({"initial_q": float("nan")}, "initial_q must be a finite number"),
        ({"initial_q": float("inf")}, "initial_q must be a finite number"),
        ({"epsilon_start": True}, "epsilon_start must be a number, got True"),
        ({"epsilon_decay_episodes": 1.5}, "epsilon_decay_episodes must be a whole number"),
        ({"epsilon_decay_episodes": -1}, "epsilon_decay_episodes must be >= 0"),
        ({"epsilon_schedule": "cosine"}, "unknown epsilon_schedule"),
        ({"learning": "greedy"}, "unknown learning 'greedy'"),
    ],
)
def test_bad_parameters_are_data_errors_naming_the_parameter(params: dict[str, Any], words: str) -> None:
    with pytest.raises(DataError, match=words.replace("(", r"\(").replace(")", r"\)")) as caught:
        agents.make_agent("q-learning", 4, 2, **params)
    assert caught.value.hint


def test_make_agent_is_typed_as_the_agents_base() -> None:
    import typing

    hints = typing.get_type_hints(agents.make_agent)
    assert hints["return"] is agents.EpsilonGreedyAgent
    assert isinstance(agents.make_agent("sarsa", 3, 2), agents.EpsilonGreedyAgent)


class _Rewarding:
    """A one-state env whose reward is `value` (an infinite or NaN reward from a spec)."""

    def __init__(self, value: float) -> None:
        self.value = value

    def reset(self, seed: int | None = None) -> tuple[int, dict[str, Any]]:
        return 0, {}

    def step(self, action: int) -> tuple[int, float, bool, bool, dict[str, Any]]:
        return 0, self.value, False, True, {}


@pytest.mark.parametrize("value", [float("inf"), float("-inf"), float("nan")])
@pytest.mark.parametrize("name", sorted(agents.AGENTS))
def test_non_finite_rewards_are_a_data_error_not_an_index_error(name: str, value: float) -> None:
    agent = agents.make_agent(name, 1, 2, seed=0)
    with pytest.raises(DataError, match="not a finite number"):
        agents.train(_Rewarding(value), agent, None, 3)


def test_a_nan_q_value_is_a_data_error_in_the_greedy_choice() -> None:
    with pytest.raises(DataError, match="not finite"):
        greedy_action(np.array([float("nan"), float("nan")]), np.random.default_rng(0))


@pytest.mark.parametrize("penalty", [float("nan"), float("inf"), "x", None])
def test_a_non_finite_unsafe_penalty_is_refused(penalty: Any) -> None:
    spec, env = paper()
    agent = agents.make_agent("q-learning", 30, 4, seed=0)
    if penalty is None:
        agents.train(env, agent, build.compile(spec, seed=0), 1, unsafe_penalty=penalty)
        return
    with pytest.raises(DataError, match="unsafe_penalty must be a"):
        agents.train(env, agent, build.compile(spec, seed=0), 1, unsafe_penalty=penalty)


# ---------------------------------------------------------------- the plain-float step


@given(seed=st.integers(0, 2**32 - 1), count=st.integers(0, 3000))
@settings(max_examples=25, deadline=None)
def test_the_uniform_stream_gives_the_generators_numbers_in_order(seed: int, count: int) -> None:
    from agents.base import UniformStream

    reference = np.random.default_rng(seed)
    stream = UniformStream(np.random.default_rng(seed))
    assert [stream.random() for _ in range(count)] == [reference.random() for _ in range(count)]


@given(seed=st.integers(0, 2**32 - 1), before=st.integers(0, 2100), after=st.integers(0, 2100))
@settings(max_examples=25, deadline=None)
def test_a_copied_uniform_stream_goes_on_where_the_original_stood(seed: int, before: int, after: int) -> None:
    """Pickled or copied mid-block, a stream continues with the original's next numbers, and
    drawing from the copy does not move the original (no itertools pickling: gone in 3.14)."""
    import copy
    import pickle

    from agents.base import UniformStream

    stream = UniformStream(np.random.default_rng(seed))
    for _ in range(before):
        stream.random()
    copies = [pickle.loads(pickle.dumps(stream)), copy.deepcopy(stream)]
    expected = [stream.random() for _ in range(after)]
    for twin in copies:
        assert [twin.random() for _ in range(after)] == expected


@pytest.mark.parametrize("name", ["q-learning", "sarsa", "expected-sarsa", "double-q"])
def test_an_index_outside_the_table_is_refused_not_read_from_a_neighbouring_row(name: str) -> None:
    agent = agents.make_agent(name, 3, 2, seed=0)
    for state, action, next_state in [(0, 2, 1), (3, 0, 1), (0, 0, 3), (-1, 0, 0), (0, -1, 0)]:
        with pytest.raises(DataError, match="out of range"):
            agent.update(state, action, -1.0, next_state, False, 0)
    for call in (agent.act, agent.greedy):  # exploring (epsilon 1) or not
        with pytest.raises(DataError, match="out of range"):
            call(3)
    assert np.all(agent.q == 0.0)  # nothing was written anywhere


@pytest.mark.parametrize("name", ["q-learning", "double-q"])
def test_a_table_of_another_shape_is_refused(name: str) -> None:
    agent = agents.make_agent(name, 3, 2, seed=0)
    for shape in [(2, 3), (6,), (3, 2, 1)]:
        with pytest.raises(DataError, match="shape"):
            if name == "double-q":
                agent.qa = np.zeros(shape)  # type: ignore[attr-defined]
            else:
                agent.q = np.zeros(shape)


def test_a_table_assigned_whole_is_the_one_the_agent_learns_in() -> None:
    agent = agents.QLearning(2, 2, seed=0, params=agents.TabularParams(learning_rate=0.5, gamma=0.9))
    agent.q = np.array([[0.0, 0.0], [2.0, 4.0]])
    agent.update(0, 1, -1.0, 1, False)
    assert agent.q[0, 1] == pytest.approx(0.5 * (-1.0 + 0.9 * 4.0))
    agent.q[1, 1] = 10.0  # a write into the array is seen by the next step
    assert agent.greedy(1) == 1 and agent.row(1) == [2.0, 10.0]


class _NumpyReference:
    """The four update rules written plainly with numpy rows and one `rng.random()` per draw
    (how the agents were written before their plain-float step): an independent reference."""

    def __init__(self, name: str, n_states: int, n_actions: int, seed: int, params: TabularParams) -> None:
        self.name, self.p = name, params
        self.rng = np.random.default_rng(seed)
        self.qa = np.full((n_states, n_actions), params.initial_q)
        self.qb = self.qa.copy()
        self.epsilon = params.schedule()(0)

    def values(self, s: int) -> np.ndarray:
        return (self.qa[s] + self.qb[s]) / 2.0 if self.name == "double-q" else self.qa[s]

    def act(self, s: int) -> int:
        if self.rng.random() < self.epsilon:
            return int(self.rng.random() * self.qa.shape[1])
        return greedy_action(self.values(s), self.rng)

    def update(self, s: int, a: int, r: float, s2: int, done: bool, a2: int) -> None:
        g, lr = self.p.gamma, self.p.learning_rate
        if self.name == "double-q":
            learner, critic = (self.qa, self.qb) if self.rng.random() < 0.5 else (self.qb, self.qa)
            target = r if done else r + g * critic[s2, greedy_action(learner[s2], self.rng)]
            learner[s, a] += lr * (target - learner[s, a])
            return
        if done:
            target = r
        elif self.name == "q-learning":
            target = r + g * self.qa[s2].max()
        elif self.name == "sarsa":
            target = r + g * self.qa[s2, a2]
        else:
            target = r + g * float(epsilon_greedy_probabilities(self.qa[s2], self.epsilon) @ self.qa[s2])
        self.qa[s, a] += lr * (target - self.qa[s, a])


@pytest.mark.parametrize("name", ["q-learning", "sarsa", "expected-sarsa", "double-q"])
@given(seed=st.integers(0, 1000), steps=st.lists(st.tuples(st.integers(0, 5), st.floats(-5, 5), st.booleans()), max_size=60))
@settings(max_examples=30, deadline=None)
def test_the_plain_float_step_learns_what_the_numpy_reference_learns(name: str, seed: int, steps: list[tuple[int, float, bool]]) -> None:
    params = TabularParams(learning_rate=0.3, gamma=0.9, epsilon_start=0.4, epsilon_end=0.4)
    agent = agents.AGENTS[name](6, 3, seed=seed, params=params)
    reference = _NumpyReference(name, 6, 3, seed, params)
    state = 0
    for next_state, reward, done in steps:
        action = agent.act(state)
        assert action == reference.act(state)
        next_action = agent.act(next_state)
        assert next_action == reference.act(next_state)
        agent.update(state, action, reward, next_state, done, next_action)
        reference.update(state, action, reward, next_state, done, next_action)
        state = 0 if done else next_state
    if name == "double-q":
        assert agent.qa.tolist() == reference.qa.tolist() and agent.qb.tolist() == reference.qb.tolist()
    else:  # Expected SARSA's sum may differ from numpy's dot product in the last bit
        np.testing.assert_allclose(agent.q, reference.qa, rtol=0, atol=1e-12 if name == "expected-sarsa" else 0)


def test_the_training_loop_reads_plain_rows_only_where_they_are_the_q_values() -> None:
    from agents.base import float_rows

    class Tempered(agents.QLearning):  # its own q_values, no row of its own: rows are not its values
        def q_values(self, state: int) -> np.ndarray:
            return self.q[state] * 2.0

    plain = agents.QLearning(3, 2, seed=0)
    assert float_rows(plain) is not None and list(float_rows(plain)(1)) == plain.q_values(1).tolist()
    assert float_rows(agents.DoubleQLearning(3, 2, seed=0)) is not None
    assert float_rows(Tempered(3, 2, seed=0)) is None
    assert float_rows(object()) is None


# ---------------------------------------------------------------- the shield's quiet proposals


@given(seed=st.integers(0, 2**16), explanations=st.booleans(), preferences=st.booleans())
@settings(max_examples=20, deadline=None)
def test_the_quiet_proposals_are_exactly_those_kept_silently_whatever_the_q_values(
    seed: int, explanations: bool, preferences: bool
) -> None:
    spec, _ = paper()
    rng = np.random.default_rng(seed)
    shield = build.compile(spec, preferences=preferences, explanations=explanations, seed=seed)
    for state in range(30):
        shield.decide(state, 0, np.zeros(4))  # plan every state
    quiet = shield.quiet_proposals()
    assert set(quiet) == set(range(30))
    for state in range(30):
        for proposed in range(4):
            if proposed in quiet[state]:
                for q in (rng.normal(size=4), np.zeros(4), rng.integers(-2, 2, size=4).astype(float)):
                    decision = shield.decide(state, proposed, q)
                    assert (decision.action, decision.kind, decision.explanation_kind) == (proposed, "kept", None)
            else:  # an override, an explanation, or (equal Q-values) a preferred swap
                decision = shield.decide(state, proposed, np.zeros(4))
                assert (decision.action, decision.kind, decision.explanation_kind) != (proposed, "kept", None)


@given(seed=st.integers(0, 2**16), pairs=st.lists(st.tuples(st.integers(0, 29), st.integers(0, 3)), max_size=300))
@settings(max_examples=20, deadline=None)
def test_skipping_the_quiet_proposals_leaves_every_other_decision_as_it_was(seed: int, pairs: list[tuple[int, int]]) -> None:
    spec, _ = paper()
    asked, skipping = (build.compile(spec, seed=seed) for _ in range(2))
    q = np.random.default_rng(seed).normal(size=(30, 4))
    for state in range(30):  # plan every state in both, with the same draws
        asked.decide(state, 1, q[state]), skipping.decide(state, 1, q[state])
    quiet = skipping.quiet_proposals()
    for state, proposed in pairs:
        decision = asked.decide(state, proposed, q[state])
        if proposed not in quiet[state]:
            other = skipping.decide(state, proposed, q[state])  # another shield: an equal decision, not the same object
            assert (other.action, other.kind, other.rule, other.explanation_kind) == (
                decision.action,
                decision.kind,
                decision.rule,
                decision.explanation_kind,
            )


def test_a_shield_that_decides_its_own_way_has_no_quiet_proposals_and_is_asked_every_step() -> None:
    spec, env = paper()
    calls = []

    class Counting(Shield):
        def decide(self, state: int, proposed: int, q_values: Any = None) -> Any:
            calls.append(state)
            return super().decide(state, proposed, q_values)

    shield = Counting(build.compile(spec, seed=0).tables, seed=0)
    assert shield.quiet_proposals() == {}
    result = agents.train(env, agents.make_agent("sarsa", 30, 4, seed=0), shield, 5, seed=0)
    truncated = sum(e.truncated for e in result.episodes)
    assert len(calls) == result.steps + truncated  # every step's choice, and SARSA's next action at truncation


_tiny_or_not = st.one_of(
    st.floats(-1e-306, 1e-306, allow_subnormal=True),
    st.sampled_from([0.0, -0.0, 2.0**-1021, -(2.0**-1021), 2.0**-1022, 5e-324, -5e-324]),
    st.floats(-1e6, 1e6),
)


@given(
    rows=st.lists(
        st.tuples(st.lists(_tiny_or_not, min_size=3, max_size=3), st.lists(_tiny_or_not, min_size=3, max_size=3)), min_size=1, max_size=20
    ),
    seed=st.integers(0, 1000),
)
@example(rows=[([5e-324, 0.0, 0.0], [0.0, 0.0, 0.0])], seed=0)  # the sums differ, the means tie
@example(rows=[([2.0**-1021, 0.0, 0.0], [0.0, 2.0**-1021 - 5e-324, 0.0])], seed=0)  # both halves round to 2^-1022
@settings(max_examples=200, deadline=None)
def test_double_q_picks_the_greedy_action_of_the_mean_even_where_halving_rounds(
    rows: list[tuple[list[float], list[float]]], seed: int
) -> None:
    from agents.base import greedy_index

    agent = agents.DoubleQLearning(len(rows), 3, seed=seed)
    reference = agents.DoubleQLearning(len(rows), 3, seed=seed)
    agent.qa = reference.qa = np.array([a for a, _ in rows])
    agent.qb = reference.qb = np.array([b for _, b in rows])
    agent.epsilon = reference.epsilon = 0.0
    for state in range(len(rows)):
        reference.draws.random()  # act's exploration draw
        mean = [(x + y) / 2.0 for x, y in zip(reference.qa[state].tolist(), reference.qb[state].tolist())]
        assert agent.act(state) == greedy_index(mean, reference.draws)


@pytest.mark.parametrize("name", ["q-learning", "sarsa", "expected-sarsa", "double-q"])
def test_an_agent_pickles_and_copies_and_goes_on_as_the_original(name: str) -> None:
    import copy
    import pickle

    _, env = paper()
    agent = agents.make_agent(name, 30, 4, seed=3)
    agents.train(env, agent, None, 20, seed=0)
    twins = (pickle.loads(pickle.dumps(agent)), copy.deepcopy(agent))
    tables = [t.tolist() for t in agent.tables()]
    acts = [agent.act(s) for s in range(30)]  # the same random numbers, in the same order
    for twin in twins:
        assert [t.tolist() for t in twin.tables()] == tables
        assert [twin.act(s) for s in range(30)] == acts
        twin.update(1, 1, -1.0, 2, False, 0)  # learns in its own table, through its own view
        assert twin.tables()[0][1, 1] != agent.tables()[0][1, 1] or name == "double-q"


@pytest.mark.parametrize("name", ["q-learning", "sarsa", "double-q"])
def test_the_shielded_agent_decides_as_shield_decide_with_the_q_values_of_every_step(name: str) -> None:
    spec, env = paper()
    wrapped = agents.ShieldedAgent(agents.make_agent(name, 30, 4, seed=2), build.compile(spec, seed=4))
    plain, shield = agents.make_agent(name, 30, 4, seed=2), build.compile(spec, seed=4)
    plain.use_shield(shield)
    state, _ = env.reset(seed=0)
    for _ in range(400):
        action = wrapped.act(state)
        expected = shield.decide(state, plain.act(state), plain.q_values(state))
        assert wrapped.last_decision is not None and (action, wrapped.last_decision.kind) == (expected.action, expected.kind)
        next_state, reward, terminated, truncated, _ = env.step(action)
        wrapped.update(state, action, float(reward), next_state, terminated, action)
        plain.update(state, action, float(reward), next_state, terminated, action)
        state = env.reset()[0] if terminated or truncated else next_state
    assert [t.tolist() for t in wrapped.tables()] == [t.tolist() for t in plain.tables()]


# ---------------------------------------------------------------- the loop settles decide's plans


class _AlwaysAsked(Shield):
    """The same decisions, but the loop cannot read its plans (`step_plans` is empty for a
    subclass with a `decide` of its own), so it calls `decide` every step."""

    def decide(self, state: int, proposed: int, q_values: Any = None) -> Any:
        return super().decide(state, proposed, q_values)


@given(
    name=st.sampled_from(sorted(agents.AGENTS)),
    seed=st.integers(0, 2**16),
    preferences=st.booleans(),
    explanations=st.booleans(),
    penalty=st.sampled_from([None, -5.0]),
)
@settings(max_examples=24, deadline=None)
def test_the_loop_settling_plans_itself_is_calling_decide_every_step(
    name: str, seed: int, preferences: bool, explanations: bool, penalty: float | None
) -> None:
    """`agents.train` settles most steps from `Shield.step_plans` (quiet proposals, the
    Q-value comparison, random replacements with the shield's draw); a run that asks `decide`
    every step must record the same decisions, learn the same values and leave the shield's
    generator where the fast run left it."""
    spec, env = paper()
    fast = build.compile(spec, preferences=preferences, explanations=explanations, seed=seed)
    asked = _AlwaysAsked(fast.tables, preferences=preferences, explanations=explanations, seed=seed)
    assert asked.step_plans() == {}
    runs = []
    for shield in (fast, asked):
        agent = agents.make_agent(name, 30, 4, seed=seed, epsilon_decay_episodes=20)
        result = agents.train(env, agent, shield, 40, seed=seed, unsafe_penalty=penalty)
        records = [
            [(d.state, d.proposed, d.action, d.kind, d.explanation_kind) for d in e.overridden + e.explanations] for e in result.episodes
        ]
        learned = np.array([agent.q_values(state) for state in range(30)]).tobytes()
        runs.append((records, learned, shield.draw()))
    assert runs[0] == runs[1]
    assert fast.step_plans(), "the fast run settled plans"


def test_the_loop_compares_q_values_only_through_the_agents_own_reading() -> None:
    """`float_pairs` hands the loop two Q-values only where they are the values `decide` would
    read (`float_rows`): None for an agent whose q_values, row or row values are its own."""
    from agents.base import float_pairs

    class Tempered(agents.QLearning):  # its own q_values
        def q_values(self, state: int) -> np.ndarray:
            return self.q[state] * 2.0

    class OwnRow(agents.QLearning):  # its own row (and so its own values for the shield)
        def row(self, state: int) -> list[float]:
            return [2.0 * v for v in super().row(state)]

    class OwnValues(agents.QLearning):  # its own _row_values, but the pair read of its parent
        def _row_values(self, state: int) -> tuple[float, ...]:
            return tuple(2.0 * v for v in super()._row_values(state))

    plain = agents.QLearning(3, 4, seed=0)
    plain.q[1] = [0.5, -1.0, 2.0, 0.25]
    pair = float_pairs(plain)
    assert pair is not None and pair(1, 2, 1) == (2.0, -1.0)
    double = agents.DoubleQLearning(3, 4, seed=0)
    double.qa[1], double.qb[1] = [1.0, 2.0, 3.0, 4.0], [0.5, 0.25, 0.0, -1.0]
    pair = float_pairs(double)
    row = double.row(1)
    assert pair is not None and pair(1, 0, 3) == (row[0], row[3])
    for cls in (Tempered, OwnRow, OwnValues):
        assert float_pairs(cls(3, 4, seed=0)) is None, cls.__name__
    assert float_pairs(object()) is None
