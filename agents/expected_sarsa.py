"""Expected SARSA (van Seijen et al. 2009): SARSA with the expectation over the next action.

    Q(s, a) <- Q(s, a) + alpha * (r + gamma * sum_a' pi(a' | s') Q(s', a') - Q(s, a))

`pi` is the agent's own epsilon-greedy policy (greedy mass shared among tied actions). Taking
the expectation removes the variance of sampling `a'`. Under a shield the executed actions
differ from `pi`'s, so this learns the values of the agent's unshielded policy, as Q-learning
learns the greedy one's.
"""

from __future__ import annotations

import numpy as np

from agents.base import TabularParams, check_sizes, epsilon_greedy, epsilon_greedy_probabilities, greedy_action


class ExpectedSARSA:
    """Tabular Expected SARSA with epsilon-greedy exploration and a decaying epsilon."""

    name = "expected-sarsa"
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
        if terminated:
            target = reward
        else:
            q_next = self.q[next_state]
            expected = float(epsilon_greedy_probabilities(q_next, self.epsilon) @ q_next)
            target = reward + self.params.gamma * expected
        self.q[state, action] += self.params.learning_rate * (target - self.q[state, action])

    def end_episode(self) -> None:
        self.episode += 1
        self.epsilon = self.schedule(self.episode)
