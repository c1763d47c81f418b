"""Double Q-learning (van Hasselt 2010): two Q-tables, so the max does not overestimate.

    with probability 1/2:  a* = argmax_a QA(s', a);  QA(s, a) += alpha * (r + gamma * QB(s', a*) - QA(s, a))
    otherwise the same with A and B swapped

One table picks the next action, the other values it. The agent acts (and the shield compares
preferred actions) on the mean of the two tables. Under a shield with `learning="safe"` (the
default) the argmax and the greedy choice range over the safe actions.
"""

from __future__ import annotations

import numpy as np

from agents.base import EpsilonGreedyAgent, epsilon_greedy, greedy_action


class DoubleQLearning(EpsilonGreedyAgent):
    """Tabular Double Q-learning with epsilon-greedy exploration on (QA + QB) / 2."""

    name = "double-q"
    on_policy = False

    def reset_tables(self) -> None:
        self.qa = self.new_table()
        self.qb = self.new_table()

    def tables(self) -> tuple[np.ndarray, ...]:
        return (self.qa, self.qb)

    @property
    def q(self) -> np.ndarray:  # type: ignore[override]
        """The Q-table the agent acts on: the mean of the two."""
        return (self.qa + self.qb) / 2.0

    def q_values(self, state: int) -> np.ndarray:
        return (self.qa[state] + self.qb[state]) / 2.0

    def act(self, state: int) -> int:
        return epsilon_greedy(self.q_values(state), self.epsilon, self.rng)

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
