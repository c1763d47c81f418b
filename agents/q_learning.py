"""Q-learning (Watkins 1989): off-policy temporal-difference control over a Q-table.

    Q(s, a) <- Q(s, a) + alpha * (r + gamma * max_a' Q(s', a') - Q(s, a))

The target ignores which action comes next, so the agent learns the greedy policy's values
while it explores epsilon-greedily. This is the learner of the paper.
"""

from __future__ import annotations

import numpy as np

from agents.base import TabularParams, check_sizes, epsilon_greedy, greedy_action


class QLearning:
    """Tabular Q-learning with epsilon-greedy exploration and a decaying epsilon."""

    name = "q-learning"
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
        self.q = np.full((self.n_states, self.n_actions), self.params.initial_q, dtype=np.float64)
        self.schedule = self.params.schedule()
        self.episode = 0
        self.epsilon = self.schedule(0)

    def q_values(self, state: int) -> np.ndarray:
        return self.q[state]

    def act(self, state: int) -> int:
        return epsilon_greedy(self.q[state], self.epsilon, self.rng)

    def greedy(self, state: int) -> int:
        return greedy_action(self.q[state], self.rng)

    def update(
        self,
        state: int,
        action: int,
        reward: float,
        next_state: int,
        terminated: bool,
        next_action: int | None = None,
    ) -> None:
        target = reward if terminated else reward + self.params.gamma * self.q[next_state].max()
        self.q[state, action] += self.params.learning_rate * (target - self.q[state, action])

    def end_episode(self) -> None:
        self.episode += 1
        self.epsilon = self.schedule(self.episode)
