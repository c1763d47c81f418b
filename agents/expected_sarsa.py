"""Expected SARSA (van Seijen et al. 2009): SARSA with the expectation over the next action.

    Q(s, a) <- Q(s, a) + alpha * (r + gamma * sum_a' pi(a' | s') Q(s', a') - Q(s, a))

`pi` is the agent's own epsilon-greedy policy (greedy mass shared among tied actions). Taking
the expectation removes the variance of sampling `a'`. Under a shield the executed actions
differ from `pi`'s: with `learning="paper"` this learns the values of the agent's unshielded
policy, as Q-learning learns the greedy one's; with `learning="safe"` (the default) `pi` is the
policy the shield executes (its greedy part over the safe actions, its random part spread over
them too).
"""

from __future__ import annotations

from agents.base import EpsilonGreedyAgent


class ExpectedSARSA(EpsilonGreedyAgent):
    """Tabular Expected SARSA with epsilon-greedy exploration and a decaying epsilon."""

    name = "expected-sarsa"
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
        if terminated:
            target = reward
        else:
            target = reward + self.params.gamma * self.expected_value(next_state)
        self.learn_towards(state, action, target)

    def expected_value(self, state: int) -> float:
        """sum_a pi(a | state) Q(state, a) for the epsilon-greedy pi (`epsilon_greedy_probabilities`,
        written out over plain floats): epsilon spread evenly over the actions pi ranges over,
        the rest shared by the greedy ones."""
        values = self.row(state)
        allowed = self.allowed_at(state)
        actions = range(len(values)) if allowed is None else allowed
        inside = [values[a] for a in actions]
        best = max(inside)
        greedy_share = (1.0 - self.epsilon) / inside.count(best) if best == best else 0.0
        spread = self.epsilon / len(inside)
        return sum((spread + greedy_share if value == best else spread) * value for value in inside)
