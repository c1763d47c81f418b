"""What every tabular agent offers, and the pieces all of them share.

An agent is anything with these three methods (`TabularAgent`); the shield and the training
loop need nothing else. Optional extras the loop uses when present:

    greedy(state) -> int      the greedy action (default: argmax of q_values, ties at random)
    end_episode() -> None     called after every episode (the agents decay epsilon there)
    on_policy: bool           True for SARSA: the loop then picks the next action before the
                              update and passes it as `next_action`
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any, Protocol, runtime_checkable

import numpy as np

from agents.schedules import Schedule, make_schedule


@runtime_checkable
class TabularAgent(Protocol):
    """A learner over integer states and actions with a Q-value per pair."""

    def q_values(self, state: int) -> np.ndarray:
        """Q(state, a) for every action a (a view or a fresh array; do not modify it)."""
        ...

    def act(self, state: int) -> int:
        """The action the agent proposes in `state` (exploring as it sees fit)."""
        ...

    def update(
        self,
        state: int,
        action: int,
        reward: float,
        next_state: int,
        terminated: bool,
        next_action: int | None = None,
    ) -> None:
        """Learn from one transition; `action` is the action that was executed."""
        ...


@dataclass
class TabularParams:
    """Hyper-parameters shared by the tabular agents (defaults suit the paper's 5 by 6 grid)."""

    learning_rate: float = 0.2
    """alpha: how far one update moves Q(s, a) towards its target"""
    gamma: float = 0.95
    """discount of future rewards"""
    epsilon_start: float = 1.0
    """exploration rate in the first episode"""
    epsilon_end: float = 0.05
    """exploration rate once the decay is over"""
    epsilon_decay_episodes: int = 100
    """episodes over which epsilon falls from epsilon_start to epsilon_end"""
    epsilon_schedule: str = "linear"
    """shape of that fall: linear, exponential or constant (epsilon_start throughout)"""
    initial_q: float = 0.0
    """the value every Q(s, a) starts from"""

    def schedule(self) -> Schedule:
        return make_schedule(self.epsilon_schedule, self.epsilon_start, self.epsilon_end, self.epsilon_decay_episodes)

    @classmethod
    def names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))

    def check(self) -> None:
        """Refuse values no run could want, with the field named."""
        from shieldlang.errors import DataError

        if not 0.0 < self.learning_rate <= 1.0:
            raise DataError(f"learning_rate must be in (0, 1], got {self.learning_rate}")
        if not 0.0 <= self.gamma <= 1.0:
            raise DataError(f"gamma must be in [0, 1], got {self.gamma}")
        for name in ("epsilon_start", "epsilon_end"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise DataError(f"{name} must be in [0, 1], got {value}")
        if self.epsilon_decay_episodes < 0:
            raise DataError(f"epsilon_decay_episodes must be >= 0, got {self.epsilon_decay_episodes}")
        if self.epsilon_schedule not in ("linear", "exponential", "constant"):
            raise DataError(f"unknown epsilon_schedule {self.epsilon_schedule!r}", hint="linear, exponential or constant")


def greedy_action(q: np.ndarray, rng: np.random.Generator) -> int:
    """argmax of `q`, ties broken at random (a fresh Q-table would otherwise always pick 0).

    Plain Python over the few values of one state: for a handful of actions that is several
    times faster than numpy's per-call overhead.
    """
    values = q.tolist()
    best = max(values)
    ties = [a for a, value in enumerate(values) if value == best]
    if len(ties) == 1:
        return ties[0]
    return ties[int(rng.random() * len(ties))]


def epsilon_greedy(q: np.ndarray, epsilon: float, rng: np.random.Generator) -> int:
    """A uniformly random action with probability epsilon, else the greedy one."""
    if rng.random() < epsilon:
        return int(rng.random() * q.shape[0])
    return greedy_action(q, rng)


def epsilon_greedy_probabilities(q: np.ndarray, epsilon: float) -> np.ndarray:
    """pi(a | s) of `epsilon_greedy` for one state: ties share the greedy mass."""
    n = q.shape[0]
    best = q == q.max()
    return np.full(n, epsilon / n) + best * ((1.0 - epsilon) / best.sum())


def check_sizes(n_states: Any, n_actions: Any) -> tuple[int, int]:
    from shieldlang.errors import DataError

    for value, what in ((n_states, "n_states"), (n_actions, "n_actions")):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise DataError(f"{what} must be a positive integer, got {value!r}")
    return int(n_states), int(n_actions)


class EpsilonGreedyAgent:
    """What the four algorithms share: a seeded generator, a Q-table, a decaying epsilon and
    epsilon-greedy acting. Each algorithm adds only its `update` (Double Q-learning its two
    tables). Read a subclass top to bottom; this is the rest of it."""

    name = "tabular"
    on_policy = False

    def __init__(
        self,
        n_states: int,
        n_actions: int,
        *,
        seed: int | None = None,
        params: TabularParams | None = None,
    ) -> None:
        self.n_states, self.n_actions = check_sizes(n_states, n_actions)
        self.params = params or TabularParams()
        self.params.check()
        self.rng = np.random.default_rng(seed)
        self.reset_tables()
        self.schedule = self.params.schedule()
        self.episode = 0
        self.epsilon = self.schedule(0)

    q: np.ndarray

    def new_table(self) -> np.ndarray:
        return np.full((self.n_states, self.n_actions), self.params.initial_q, dtype=np.float64)

    def reset_tables(self) -> None:
        self.q = self.new_table()

    def q_values(self, state: int) -> np.ndarray:
        return self.q[state]

    def act(self, state: int) -> int:
        return epsilon_greedy(self.q[state], self.epsilon, self.rng)

    def greedy(self, state: int) -> int:
        return greedy_action(self.q[state], self.rng)

    def end_episode(self) -> None:
        self.episode += 1
        self.epsilon = self.schedule(self.episode)
