"""Tabular agents for shieldlang, each readable top to bottom in its own file.

    agent = agents.make_agent("q-learning", n_states, n_actions, seed=0, learning_rate=0.2)
    result = agents.train(env, agent, shield, episodes=200, seed=0)

Any object with `q_values(state)`, `act(state)` and `update(...)` (`agents.TabularAgent`) can be
trained and shielded; these four are ready-made.
"""

from __future__ import annotations

from dataclasses import fields
from typing import Any

from agents.base import EpsilonGreedyAgent, TabularAgent, TabularParams, epsilon_greedy, greedy_action
from agents.double_q import DoubleQLearning
from agents.expected_sarsa import ExpectedSARSA
from agents.loop import EpisodeStats, TrainResult, evaluate, run_episode, train
from agents.q_learning import QLearning
from agents.sarsa import SARSA
from agents.schedules import ExponentialSchedule, LinearSchedule
from agents.shielded import ShieldedAgent

AGENTS: dict[str, type[EpsilonGreedyAgent]] = {
    "q-learning": QLearning,
    "sarsa": SARSA,
    "expected-sarsa": ExpectedSARSA,
    "double-q": DoubleQLearning,
}

__all__ = [
    "AGENTS",
    "DoubleQLearning",
    "EpisodeStats",
    "EpsilonGreedyAgent",
    "ExpectedSARSA",
    "ExponentialSchedule",
    "LinearSchedule",
    "QLearning",
    "SARSA",
    "ShieldedAgent",
    "TabularAgent",
    "TabularParams",
    "TrainResult",
    "epsilon_greedy",
    "evaluate",
    "greedy_action",
    "make_agent",
    "run_episode",
    "train",
]

_ALIASES: dict[str, str] = {
    "q": "q-learning",
    "qlearning": "q-learning",
    "double-q-learning": "double-q",
    "expectedsarsa": "expected-sarsa",
}


def make_agent(name: str, n_states: int, n_actions: int, seed: int | None = None, **params: Any) -> EpsilonGreedyAgent:
    """The agent called `name` (q-learning, sarsa, expected-sarsa, double-q) with `params` as
    `TabularParams` fields. Unknown names and parameters, and values of the wrong type or out
    of range, are DataErrors naming the parameter, with a hint."""
    from shieldlang.errors import DataError, did_you_mean

    key = str(name).strip().lower().replace("_", "-").replace(" ", "-")
    key = _ALIASES.get(key, key)
    cls = AGENTS.get(key)
    if cls is None:
        guess = did_you_mean(key, AGENTS)
        raise DataError(f"unknown agent {name!r}", hint=(f"{guess} " if guess else "") + "agents: " + ", ".join(AGENTS))
    known = {f.name for f in fields(TabularParams)}
    unknown = sorted(set(params) - known)
    if unknown:
        guess = did_you_mean(unknown[0], known)
        raise DataError(
            f"unknown agent parameter {unknown[0]!r}",
            hint=(f"{guess} " if guess else "") + "parameters: " + ", ".join(sorted(known)),
        )
    return cls(n_states, n_actions, seed=seed, params=TabularParams(**params))
