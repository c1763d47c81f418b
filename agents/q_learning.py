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
        q, n, n_states = self._flat, self.n_actions, self.n_states  # Q(s, a) is q[s * n + a]: agents.base, "Speed"
        if not (0 <= state < n_states and 0 <= action < n and 0 <= next_state < n_states):
            raise self.pair_error(state, action, next_state)
        if terminated:
            target = reward
        else:
            best_next = max(self._read_row(q, next_state * self._row_bytes))
            target = reward + self.params.gamma * best_next
        here = state * n + action
        q[here] += self.params.learning_rate * (target - q[here])
