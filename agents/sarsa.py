"""SARSA (Rummery and Niranjan 1994): on-policy temporal-difference control.

    Q(s, a) <- Q(s, a) + alpha * (r + gamma * Q(s', a') - Q(s, a))

`a'` is the action actually taken next, so the values are those of the exploring policy
itself. Under a shield `a'` is the shield's executed action, which the training loop passes
as `next_action`: SARSA then learns the value of the shielded behaviour (and with
`learning="safe"`, the default, its greedy proposals are safe ones, so that behaviour improves).
"""

from __future__ import annotations

from agents.base import EpsilonGreedyAgent


class SARSA(EpsilonGreedyAgent):
    """Tabular SARSA with epsilon-greedy exploration and a decaying epsilon."""

    name = "sarsa"
    on_policy = True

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
            if next_action is None:
                # Not given the next action (a caller outside the loop): use the one we would pick.
                next_action = self.act(next_state)
            elif not 0 <= next_action < n:
                raise self.pair_error(state, next_action, next_state)
            target = reward + self.params.gamma * q[next_state * n + next_action]
        here = state * n + action
        q[here] += self.params.learning_rate * (target - q[here])
