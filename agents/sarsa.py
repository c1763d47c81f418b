"""SARSA (Rummery and Niranjan 1994): on-policy temporal-difference control.

    Q(s, a) <- Q(s, a) + alpha * (r + gamma * Q(s', a') - Q(s, a))

`a'` is the action actually taken next, so the values are those of the exploring policy
itself. Under a shield `a'` is the shield's executed action, which the training loop passes
as `next_action`: SARSA then learns the value of the shielded behaviour.
"""

from __future__ import annotations

import numpy as np

from agents.base import TabularParams, check_sizes, epsilon_greedy, greedy_action


class SARSA:
    """Tabular SARSA with epsilon-greedy exploration and a decaying epsilon."""

    name = "sarsa"
    on_policy = True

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
        if terminated:
            target = reward
        else:
            if next_action is None:
                # Not given the next action (a caller outside the loop): use the one we would pick.
                next_action = self.act(next_state)
            target = reward + self.params.gamma * self.q[next_state, next_action]
        self.q[state, action] += self.params.learning_rate * (target - self.q[state, action])

    def end_episode(self) -> None:
        self.episode += 1
        self.epsilon = self.schedule(self.episode)
