"""Double Q-learning (van Hasselt 2010): two Q-tables, so the max does not overestimate.

    with probability 1/2:  a* = argmax_a QA(s', a);  QA(s, a) += alpha * (r + gamma * QB(s', a*) - QA(s, a))
    otherwise the same with A and B swapped

One table picks the next action, the other values it. The agent acts (and the shield compares
preferred actions) on the mean of the two tables.
"""

from __future__ import annotations

import numpy as np

from agents.base import TabularParams, check_sizes, epsilon_greedy, greedy_action


class DoubleQLearning:
    """Tabular Double Q-learning with epsilon-greedy exploration on (QA + QB) / 2."""

    name = "double-q"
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
        self.qa = np.full((self.n_states, self.n_actions), self.params.initial_q, dtype=np.float64)
        self.qb = self.qa.copy()
        self.schedule = self.params.schedule()
        self.episode = 0
        self.epsilon = self.schedule(0)

    @property
    def q(self) -> np.ndarray:
        """The Q-table the agent acts on: the mean of the two."""
        return (self.qa + self.qb) / 2.0

    def q_values(self, state: int) -> np.ndarray:
        return (self.qa[state] + self.qb[state]) / 2.0

    def act(self, state: int) -> int:
        return epsilon_greedy(self.q_values(state), self.epsilon, self.rng)

    def greedy(self, state: int) -> int:
        return greedy_action(self.q_values(state), self.rng)

    def update(
        self,
        state: int,
        action: int,
        reward: float,
        next_state: int,
        terminated: bool,
        next_action: int | None = None,
    ) -> None:
        learner, critic = (self.qa, self.qb) if self.rng.random() < 0.5 else (self.qb, self.qa)
        if terminated:
            target = reward
        else:
            best = greedy_action(learner[next_state], self.rng)
            target = reward + self.params.gamma * critic[next_state, best]
        learner[state, action] += self.params.learning_rate * (target - learner[state, action])

    def end_episode(self) -> None:
        self.episode += 1
        self.epsilon = self.schedule(self.episode)
