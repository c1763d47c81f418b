"""Q-learning (Watkins 1989): off-policy temporal-difference control over a Q-table.

    Q(s, a) <- Q(s, a) + alpha * (r + gamma * max_a' Q(s', a') - Q(s, a))

The target ignores which action comes next, so the agent learns the greedy policy's values
while it explores epsilon-greedily. This is the learner of the paper. Under a shield with
`learning="safe"` (the default) the max ranges over the safe actions of s' (`agents.base`).
"""

from __future__ import annotations

from agents.base import EpsilonGreedyAgent


class QLearning(EpsilonGreedyAgent):
    """Tabular Q-learning with epsilon-greedy exploration and a decaying epsilon."""

    name = "q-learning"
    on_policy = False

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
