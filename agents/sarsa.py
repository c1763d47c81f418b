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
        if terminated:
            target = reward
        else:
            if next_action is None:
                # Not given the next action (a caller outside the loop): use the one we would pick.
                next_action = self.act(next_state)
            target = reward + self.params.gamma * self.q[next_state, next_action]
        self.q[state, action] += self.params.learning_rate * (target - self.q[state, action])
